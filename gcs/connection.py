"""One MAVLink connection to one vehicle for the `gcs` commands, on pymavlink.

Every vehicle command shares this: `--connect URL` (pymavlink style: `tcp:HOST:PORT`,
`udpin:0.0.0.0:PORT`, `udpout:HOST:PORT`, a serial device), `--sysid` (which vehicle; default
the first autopilot heard), `--timeout` (wall seconds each wait may take: the stack may run at
`--speed 1` or `max`, so waits are wall-clock bounded but succeed on the vehicle's own state).

The default URL is the fcu's TCP server (`tcp:127.0.0.1:5760`), which coexists with a ground
station on UDP 14550. While waiting, the link sends a GCS HEARTBEAT once a second, as MAVProxy
does, so the vehicle sees a ground station.

Errors a user can cause end as `GcsError` (exit code 1: failure, refusal, no answer) or
`UsageError` (exit code 2: bad input); `run_guarded` turns them into one line on stderr.
"""

from __future__ import annotations

import argparse
import math
import os
import secrets
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

DEFAULT_URL = "tcp:127.0.0.1:5760"
DEFAULT_TIMEOUT_S = 30.0
GCS_SOURCE_SYSTEM = 255
GCS_SOURCE_COMPONENT = mavlink2.MAV_COMP_ID_MISSIONPLANNER  # 190, as MAVProxy uses
EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2
COMMAND_RETRY_S = 1.0  # resend an unanswered command after this long (wall)
COMMAND_ATTEMPTS = 5

#: ArduCopter custom-mode numbers by name (pymavlink's table, the wire numbers ArduCopter uses).
COPTER_MODES: dict[str, int] = {name: num for num, name in mavutil.mode_mapping_acm.items()}


class GcsError(Exception):
    """A failure the user should read as one line: refused, no answer, bad file. Exit code 1."""

    exit_code = EXIT_FAILURE


class UsageError(GcsError):
    """Bad input on the command line (unknown mode, value out of range). Exit code 2."""

    exit_code = EXIT_USAGE


def result_name(result: int) -> str:
    """MAV_RESULT number -> its name without the prefix (e.g. 'DENIED'), or the number."""
    entry = mavlink2.enums["MAV_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


def command_name(command: int) -> str:
    """MAV_CMD number -> its name without the prefix (e.g. 'NAV_TAKEOFF')."""
    entry = mavlink2.enums["MAV_CMD"].get(int(command))
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def mode_number(name: str) -> int:
    """ArduCopter mode name (any case) -> custom_mode; UsageError listing the valid names."""
    key = name.strip().upper()
    if key in COPTER_MODES:
        return COPTER_MODES[key]
    valid = ", ".join(sorted(COPTER_MODES, key=COPTER_MODES.__getitem__))
    raise UsageError(f"unknown mode {name!r}; valid modes: {valid}")


def mode_name(number: int) -> str:
    """ArduCopter custom_mode -> name (or 'MODE<n>' for numbers ArduCopter does not define)."""
    for name, value in COPTER_MODES.items():
        if value == number:
            return name
    return f"MODE{number}"


def positive_seconds(text: str) -> float:
    """argparse type: a positive, finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    """`--connect`, `--sysid`, `--timeout` on a vehicle command's parser."""
    g = parser.add_argument_group("connection")
    g.add_argument(
        "--connect",
        default=DEFAULT_URL,
        metavar="URL",
        help="pymavlink URL: tcp:HOST:PORT, udpin:0.0.0.0:PORT, udpout:HOST:PORT "
        "(default %(default)s: the fcu's TCP server, beside a GCS on 14550)",
    )
    g.add_argument(
        "--sysid", type=int, default=None, help="target system id (default: first vehicle heard)"
    )
    g.add_argument(
        "--timeout",
        type=positive_seconds,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help="wall seconds any one wait may take (default %(default)s)",
    )


def run_guarded(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Wrap a command: GcsError -> one line on stderr + its exit code; never a traceback."""

    def wrapper(args: argparse.Namespace) -> int:
        try:
            return int(func(args) or 0)
        except GcsError as exc:
            print(f"gcs: {exc}", file=sys.stderr)
            return exc.exit_code
        except (OSError, EOFError) as exc:  # the link died under us
            print(f"gcs: connection lost: {exc}", file=sys.stderr)
            return EXIT_FAILURE

    wrapper.__name__ = getattr(func, "__name__", "command")
    wrapper.__doc__ = func.__doc__
    return wrapper


@dataclass
class VehicleState:
    """What the link has heard from the vehicle (latest message of each type, texts)."""

    last: dict[str, Any] = field(default_factory=dict)
    texts: list[tuple[int, str]] = field(default_factory=list)  # (severity, text)

    _chunk_id: int = 0  # MAVLink 2 long STATUSTEXT: id of the text being assembled
    text_complete: bool = True  # False while a long STATUSTEXT still has chunks to come

    def add_text(self, msg: Any) -> None:
        """Append a STATUSTEXT, joining the chunks of a long one (same nonzero `id`)."""
        text = str(msg.text).split("\x00", 1)[0]
        chunk_id = int(getattr(msg, "id", 0) or 0)
        if chunk_id and chunk_id == self._chunk_id and self.texts:
            severity, head = self.texts[-1]
            self.texts[-1] = (severity, head + text)
        else:
            self.texts.append((int(msg.severity), text))
        self._chunk_id = chunk_id
        self.text_complete = chunk_id == 0 or len(text.encode()) < 50

    @property
    def heartbeat(self) -> Any:
        return self.last.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return bool(hb is not None and hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode(self) -> int | None:
        hb = self.heartbeat
        return None if hb is None else int(hb.custom_mode)

    @property
    def rel_alt_m(self) -> float:
        pos = self.last.get("GLOBAL_POSITION_INT")
        return math.nan if pos is None else pos.relative_alt / 1000.0


def open_mavlink2(
    url: str, *, signing_sysid: int | None = None, use_stored_key: bool = True, **kwargs: Any
) -> Any:
    """`mavutil.mavlink_connection(url, ...)` speaking MAVLink 2 from its first packet.

    pymavlink picks the wire version from the MAVLINK20 environment variable (as MAVProxy does,
    this sets it). Without it the link would send MAVLink 1 until it first hears a MAVLink 2
    packet, and MAVLink 1 silently drops extension fields: `mission_type` (a fence or rally
    upload would land in the mission) and COMMAND_ACK's extras. The late switch also replaces
    `conn.mav`, resetting its sequence number.

    With a signing key stored for the vehicle (`gcs signing setup`), the link signs with it: for
    `signing_sysid` at once, else from the first autopilot HEARTBEAT heard (`gcs.signing`).
    """
    os.environ["MAVLINK20"] = "1"
    conn = mavutil.mavlink_connection(url, **kwargs)
    conn.quadsitl_signing_sysid = None
    if use_stored_key:
        from gcs.signing import attach_stored_keys  # gcs.signing imports this module

        try:
            attach_stored_keys(conn, signing_sysid)
        except BaseException:
            conn.close()
            raise
    return conn


def is_vehicle_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from an autopilot (not a GCS, not a camera or gimbal)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type != mavlink2.MAV_TYPE_GCS
        and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
    )


class VehicleLink:
    """A pymavlink connection to one vehicle with waits, heartbeats and command ACKs."""

    def __init__(
        self,
        conn: Any,
        *,
        url: str,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        target_system: int | None = None,
        send_heartbeats: bool = True,
    ) -> None:
        self.conn = conn
        self.url = url
        self.timeout_s = timeout_s
        self.target_system = target_system or 0
        self.target_component = mavlink2.MAV_COMP_ID_AUTOPILOT1
        self.state = VehicleState()
        self.send_heartbeats = send_heartbeats
        self._last_hb_sent = -math.inf
        self.listeners: list[Callable[[Any], None]] = []

    # -- opening -------------------------------------------------------------------------------
    @classmethod
    def open(
        cls,
        url: str = DEFAULT_URL,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        sysid: int | None = None,
        send_heartbeats: bool = True,
        use_stored_key: bool = True,
    ) -> VehicleLink:
        """Open `url` (does not wait for the vehicle; call `wait_heartbeat`).

        Signs with the vehicle's stored signing key when there is one (`use_stored_key`).
        """
        if not url or (":" not in url and not url.startswith("/dev/")):
            raise UsageError(f"--connect needs a pymavlink URL like {DEFAULT_URL}, got {url!r}")
        if sysid is not None and not 1 <= sysid <= 255:
            raise UsageError(f"--sysid must be 1..255, got {sysid}")
        try:
            conn = open_mavlink2(
                url,
                source_system=GCS_SOURCE_SYSTEM,
                source_component=GCS_SOURCE_COMPONENT,
                autoreconnect=False,
                retries=1,
                dialect="ardupilotmega",
                signing_sysid=sysid,
                use_stored_key=use_stored_key,
            )
        except (OSError, ValueError) as exc:
            raise GcsError(
                f"cannot connect to {url}: {_reason(exc)} (is the stack running?)"
            ) from None
        # Start the MAVLink sequence at a random number: two runs of a command would otherwise
        # send byte-identical first packets, which a receiver that drops duplicated packets
        # (quadsitl's fcu does, by exact bytes) would answer without acting.
        conn.mav.seq = secrets.randbelow(256)
        return cls(
            conn, url=url, timeout_s=timeout_s, target_system=sysid, send_heartbeats=send_heartbeats
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace, *, send_heartbeats: bool = True) -> VehicleLink:
        """Open and wait for the vehicle, from `add_connection_arguments` options."""
        link = cls.open(
            args.connect, timeout_s=args.timeout, sysid=args.sysid, send_heartbeats=send_heartbeats
        )
        try:
            link.wait_heartbeat()
        except BaseException:
            link.close()
            raise
        return link

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiving -------------------------------------------------------------------------------
    def _from_vehicle(self, msg: Any) -> bool:
        return self.target_system == 0 or msg.get_srcSystem() == self.target_system

    def recv(self, timeout_s: float = 0.5) -> Any:
        """Next message from the target vehicle (None on timeout); keeps `state` current."""
        self.tick()
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return None
        kind = msg.get_type()
        if kind == "BAD_DATA" or not self._from_vehicle(msg):
            return None
        if kind == "HEARTBEAT" and not is_vehicle_heartbeat(msg):
            return None
        if kind == "HEARTBEAT" and msg.get_srcComponent() != self.target_component:
            return None
        self.state.last[kind] = msg
        if kind == "STATUSTEXT":
            self.state.add_text(msg)
        for listener in self.listeners:
            listener(msg)
        return msg

    def tick(self) -> None:
        """Send the 1 Hz GCS heartbeat when due."""
        now = time.monotonic()
        if self.send_heartbeats and now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self.conn.mav.heartbeat_send(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def wait_heartbeat(self) -> Any:
        """Until a vehicle HEARTBEAT arrives; learns the system id. GcsError on timeout."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            self.tick()
            if msg is None or msg.get_type() != "HEARTBEAT" or not is_vehicle_heartbeat(msg):
                continue
            if self.target_system and msg.get_srcSystem() != self.target_system:
                continue
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
            self.state.last["HEARTBEAT"] = msg
            self._check_signing(msg)
            return msg
        who = f"system {self.target_system}" if self.target_system else "a vehicle"
        raise GcsError(f"no heartbeat from {who} on {self.url} within {self.timeout_s:g} s")

    def _check_signing(self, msg: Any) -> None:
        """A vehicle we hold a key for must talk signed: say so instead of timing out later."""
        if getattr(self.conn, "quadsitl_signing_sysid", None) != msg.get_srcSystem():
            return
        buf = msg.get_msgbuf()
        if not (buf[0] == 0xFD and buf[2] & 0x01):
            from gcs.signing import key_path

            path = key_path(msg.get_srcSystem())
            raise GcsError(
                f"vehicle {msg.get_srcSystem()} talks unsigned but a signing key is stored for "
                f"it ({path}): run `gcs signing setup` again, or delete that file"
            )

    def wait_for(
        self,
        kind: str | tuple[str, ...],
        condition: Callable[[Any], bool] | None = None,
        *,
        timeout_s: float | None = None,
        what: str | None = None,
    ) -> Any:
        """Next message of `kind` satisfying `condition`; GcsError naming `what` on timeout."""
        kinds = (kind,) if isinstance(kind, str) else kind
        limit = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise GcsError(f"timed out after {limit:g} s waiting for {what or kinds[0]}")
            msg = self.recv(min(0.5, left))
            if (
                msg is not None
                and msg.get_type() in kinds
                and (condition is None or condition(msg))
            ):
                return msg

    def wait_until(
        self,
        predicate: Callable[[VehicleState], bool],
        *,
        what: str,
        timeout_s: float | None = None,
    ) -> None:
        """Read telemetry until `predicate(state)` holds; GcsError naming `what` on timeout."""
        limit = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while not predicate(self.state):
            if time.monotonic() > deadline:
                raise GcsError(f"timed out after {limit:g} s waiting for {what}")
            self.recv(0.5)

    # -- commands --------------------------------------------------------------------------------
    def command(self, command: int, *params: float, use_int: bool = False, frame: int = 0) -> int:
        """Send COMMAND_LONG (or COMMAND_INT) and return the MAV_RESULT of its COMMAND_ACK.

        Resends every second with `confirmation` counting up (MAVLink's command protocol) until
        an ACK arrives; IN_PROGRESS keeps waiting. GcsError if nothing answers in time.
        """
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        deadline = time.monotonic() + self.timeout_s
        for attempt in range(COMMAND_ATTEMPTS):
            self._send_command(command, p, attempt, use_int, frame)
            resend_at = time.monotonic() + COMMAND_RETRY_S
            while time.monotonic() < min(deadline, resend_at):
                msg = self.recv(0.2)
                if msg is None or msg.get_type() != "COMMAND_ACK" or msg.command != command:
                    continue
                if msg.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    resend_at = deadline  # answered: stop resending, keep waiting
                    continue
                return int(msg.result)
            if time.monotonic() >= deadline:
                break
        raise GcsError(
            f"no COMMAND_ACK for {command_name(command)} within {self.timeout_s:g} s "
            f"(vehicle not answering on {self.url})"
        )

    def _send_command(
        self, command: int, p: list[float], attempt: int, use_int: bool, frame: int
    ) -> None:
        if use_int:
            self.conn.mav.command_int_send(
                self.target_system, self.target_component, frame, command, 0, 0,
                p[0], p[1], p[2], p[3], int(round(p[4] * 1e7)), int(round(p[5] * 1e7)), p[6],
            )  # fmt: skip
        else:
            self.conn.mav.command_long_send(
                self.target_system, self.target_component, command, min(attempt, 255), *p
            )

    def require(self, command: int, *params: float, use_int: bool = False, frame: int = 0) -> None:
        """`command` and GcsError naming the MAV_RESULT unless it is ACCEPTED."""
        result = self.command(command, *params, use_int=use_int, frame=frame)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            hint = self.recent_text()
            raise GcsError(
                f"{command_name(command)} refused: {result_name(result)}"
                + (f" ({hint})" if hint else "")
            )

    def recent_text(self) -> str:
        """The last STATUSTEXT heard in this session (often the reason for a refusal)."""
        return self.state.texts[-1][1] if self.state.texts else ""

    def set_mode(self, number: int) -> None:
        """MAV_CMD_DO_SET_MODE with an ArduCopter custom mode; waits for the HEARTBEAT."""
        self.require(
            mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number
        )
        self.wait_until(
            lambda s: s.custom_mode == number,
            what=f"the vehicle to report mode {mode_name(number)}",
        )


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
