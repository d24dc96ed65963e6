"""MAVLink 2 signing on the ground: the key store and `gcs signing setup | disable | show`.

`gcs signing setup` makes a 32-byte key (`secrets`, or `--key HEX`, or `--passphrase TEXT`
hashed with SHA-256 exactly as MAVProxy's `signing setup PASSPHRASE` does, so both tools share
keys), sends SETUP_SIGNING to the vehicle, checks that the vehicle now talks signed (a HEARTBEAT
whose signature verifies with the new key) and only then stores the key, one file per vehicle:
`<config>/signing/<sysid>.key` (hex, mode 0600, written atomically), where `<config>` is
$QUADSITL_CONFIG_DIR, else $XDG_CONFIG_HOME/quadsitl, else ~/.config/quadsitl.

Every other `gcs` command that opens a link (`gcs.connection.open_mavlink2`) signs with the
stored key of its vehicle when there is one: at once with `--sysid`, else from the first
autopilot HEARTBEAT heard (its system id picks the key). With a key in use, unsigned frames
from the vehicle are refused except RADIO_STATUS and RADIO (what radios inject), as the fcu
and ArduPilot do.

The key is never printed (`show` prints a fingerprint, `--reveal` the hex on request).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import secrets
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import (
    EXIT_OK,
    GcsError,
    UsageError,
    VehicleLink,
    add_connection_arguments,
    is_vehicle_heartbeat,
    run_guarded,
)

_M = mavlink2
KEY_LEN = 32
CONFIG_ENV = "QUADSITL_CONFIG_DIR"
EPOCH_2015_S = 1_420_070_400  # zero of the MAVLink signing timestamp
SETUP_RETRY_S = 1.0  # resend SETUP_SIGNING this often until the vehicle answers signed
ALLOWED_UNSIGNED = frozenset({_M.MAVLINK_MSG_ID_RADIO_STATUS, _M.MAVLINK_MSG_ID_RADIO})


# -- keys ----------------------------------------------------------------------------------------
def passphrase_key(passphrase: str) -> bytes:
    """MAVProxy's key from a passphrase: SHA-256 of its ASCII bytes."""
    try:
        data = passphrase.encode("ascii")
    except UnicodeEncodeError:
        raise UsageError("--passphrase must be ASCII (MAVProxy hashes its ASCII bytes)") from None
    if not data:
        raise UsageError("--passphrase must not be empty")
    return hashlib.sha256(data).digest()


def parse_key_hex(text: str) -> bytes:
    """64 hex digits -> 32-byte key; UsageError otherwise (an all-zero key would disable)."""
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise UsageError("--key must be 64 hex digits (32 bytes)") from None
    if len(key) != KEY_LEN:
        raise UsageError(f"--key must be 64 hex digits (32 bytes), got {len(key)} bytes")
    if not any(key):
        raise UsageError("--key must not be all zero (that disables signing)")
    return key


def key_fingerprint(key: bytes) -> str:
    """A short, non-secret name for a key: first 8 hex digits of SHA-256(key)."""
    return hashlib.sha256(key).hexdigest()[:8]


def signing_timestamp_now() -> int:
    """Now as a MAVLink signing timestamp (10 us ticks since 2015-01-01)."""
    return max(0, int((time.time() - EPOCH_2015_S) * 100_000))


def config_dir() -> Path:
    """$QUADSITL_CONFIG_DIR, else $XDG_CONFIG_HOME/quadsitl, else ~/.config/quadsitl."""
    explicit = os.environ.get(CONFIG_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CONFIG_HOME")
    base = Path(xdg) if xdg else Path.home() / ".config"
    return base / "quadsitl"


def key_path(sysid: int) -> Path:
    return config_dir() / "signing" / f"{int(sysid)}.key"


def load_key(sysid: int) -> bytes | None:
    """The stored key of vehicle `sysid`, or None. GcsError for a corrupt file."""
    path = key_path(sysid)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise GcsError(f"cannot read signing key {path}: {exc}") from None
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        key = b""
    if len(key) != KEY_LEN:
        raise GcsError(f"corrupt signing key file {path} (expected 64 hex digits)")
    return key


def store_key(sysid: int, key: bytes) -> Path:
    """Write the key of vehicle `sysid` (tmp 0600 + fsync + rename). Returns the path."""
    path = key_path(sysid)
    path.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        os.chmod(path.parent, 0o700)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as fh:
            os.fchmod(fh.fileno(), 0o600)
            fh.write(key.hex() + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise GcsError(f"cannot store signing key {path}: {exc}") from None
    return path


def remove_key(sysid: int) -> bool:
    try:
        key_path(sysid).unlink()
    except FileNotFoundError:
        return False
    return True


def stored_sysids() -> list[int]:
    folder = config_dir() / "signing"
    if not folder.is_dir():
        return []
    out = []
    for p in folder.glob("*.key"):
        if p.stem.isdigit() and 1 <= int(p.stem) <= 255:
            out.append(int(p.stem))
    return sorted(out)


# -- links -----------------------------------------------------------------------------------------
def _allow_unsigned(_mav: Any, msg_id: int) -> bool:
    return msg_id in ALLOWED_UNSIGNED


def sign_connection(conn: Any, key: bytes) -> None:
    """Sign everything `conn` sends with `key`; refuse unsigned frames but RADIO_STATUS/RADIO."""
    conn.setup_signing(
        key,
        sign_outgoing=True,
        allow_unsigned_callback=_allow_unsigned,
        initial_timestamp=signing_timestamp_now(),
    )


def frame_is_signed(msg: Any) -> bool:
    """The frame carried a signature (whether or not anyone checked it)."""
    buf = msg.get_msgbuf()
    return len(buf) > 2 and buf[0] == 0xFD and bool(buf[2] & 0x01)


def attach_stored_keys(conn: Any, sysid: int | None = None) -> None:
    """Sign `conn` with the stored key of `sysid`, or of the first autopilot heard if None.

    Sets `conn.quadsitl_signing_sysid` to the vehicle whose key is in use (None while none).
    """
    conn.quadsitl_signing_sysid = None
    if sysid is not None:
        key = load_key(sysid)
        if key is not None:
            sign_connection(conn, key)
            conn.quadsitl_signing_sysid = sysid
        return
    if not stored_sysids():
        return

    def hook(c: Any, msg: Any) -> None:
        if msg.get_type() != "HEARTBEAT" or not is_vehicle_heartbeat(msg):
            return
        with contextlib.suppress(ValueError):
            c.message_hooks.remove(hook)
        heard = msg.get_srcSystem()
        key = load_key(heard)
        if key is not None:
            sign_connection(c, key)
            c.quadsitl_signing_sysid = heard

    conn.message_hooks.append(hook)


# -- commands --------------------------------------------------------------------------------------
def _new_key(args: argparse.Namespace) -> bytes:
    if args.key is not None and args.passphrase is not None:
        raise UsageError("give --key or --passphrase, not both")
    if args.key is not None:
        return parse_key_hex(args.key)
    if args.passphrase is not None:
        return passphrase_key(args.passphrase)
    return secrets.token_bytes(KEY_LEN)


def _wait_signed_heartbeat(link: VehicleLink, *, resend: Any, what: str) -> None:
    """Until a vehicle HEARTBEAT arrives whose signature pymavlink verified; `resend()` each s."""
    deadline = time.monotonic() + link.timeout_s
    next_send = time.monotonic() + SETUP_RETRY_S
    while time.monotonic() < deadline:
        msg = link.recv(0.2)
        if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_signed():
            return
        if time.monotonic() >= next_send:
            next_send = time.monotonic() + SETUP_RETRY_S
            resend()
    raise GcsError(f"timed out after {link.timeout_s:g} s waiting for {what}")


def _setup(args: argparse.Namespace) -> int:
    key = _new_key(args)
    link = VehicleLink.open(
        args.connect, timeout_s=args.timeout, sysid=args.sysid, use_stored_key=False
    )
    with link:
        first = link.wait_heartbeat()
        sysid = link.target_system
        if frame_is_signed(first):
            old = load_key(sysid)
            if old is None:
                raise GcsError(
                    f"vehicle {sysid} already signs with a key not stored here "
                    f"({key_path(sysid)}); change it from the ground station that set it up"
                )
            sign_connection(link.conn, old)  # the change itself must be signed with the old key

        def send_setup() -> None:
            link.conn.mav.setup_signing_send(
                sysid, link.target_component, list(key), signing_timestamp_now()
            )

        send_setup()
        sign_connection(link.conn, key)
        _wait_signed_heartbeat(
            link, resend=send_setup, what=f"vehicle {sysid} to send frames signed with the new key"
        )
        path = store_key(sysid, key)
    print(f"signing enabled on vehicle {sysid}: key {key_fingerprint(key)} stored in {path}")
    return EXIT_OK


def _disable(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        sysid = link.target_system
        if getattr(link.conn, "quadsitl_signing_sysid", None) != sysid:
            raise GcsError(f"no signing key stored for vehicle {sysid} ({key_path(sysid)})")

        def send_off() -> None:
            link.conn.mav.setup_signing_send(sysid, link.target_component, [0] * KEY_LEN, 0)

        send_off()  # signed with the stored key: the vehicle only takes it signed
        deadline = time.monotonic() + link.timeout_s
        next_send = time.monotonic() + SETUP_RETRY_S
        # From now on the vehicle's frames are unsigned: stop checking, keep signing ours so
        # a lost SETUP_SIGNING can be sent again.
        link.conn.mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
        while True:
            if time.monotonic() >= deadline:
                raise GcsError(f"vehicle {sysid} still signs after {link.timeout_s:g} s")
            msg = link.recv(0.2)
            if msg is not None and msg.get_type() == "HEARTBEAT" and not frame_is_signed(msg):
                break
            if time.monotonic() >= next_send:
                next_send = time.monotonic() + SETUP_RETRY_S
                send_off()
        link.conn.disable_signing()
        remove_key(sysid)
    print(f"signing disabled on vehicle {sysid}; its key removed from {key_path(sysid).parent}")
    return EXIT_OK


def _show(args: argparse.Namespace) -> int:
    sysids = [args.sysid] if args.sysid is not None else stored_sysids()
    folder = config_dir() / "signing"
    if not sysids or all(load_key(s) is None for s in sysids):
        print(f"no signing keys stored in {folder}")
        return EXIT_OK
    for sysid in sysids:
        key = load_key(sysid)
        if key is None:
            print(f"vehicle {sysid}: no key")
            continue
        shown = key.hex() if args.reveal else f"fingerprint {key_fingerprint(key)}"
        print(f"vehicle {sysid}: {shown}  ({key_path(sysid)})")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add `gcs signing setup | disable | show`."""
    p = subparsers.add_parser(
        "signing",
        help="MAVLink 2 message signing: set up, disable, show stored keys",
        description="MAVLink 2 message signing of the link to a vehicle.",
    )
    sub = p.add_subparsers(dest="signing_command", metavar="ACTION")
    sub.required = True
    s = sub.add_parser(
        "setup",
        help="send a new key to the vehicle, check it signs, store the key",
        description="Send SETUP_SIGNING with a new key (random unless --key/--passphrase), "
        "wait until the vehicle talks signed, then store the key for the other gcs commands.",
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument("--key", metavar="HEX", help="the key: 64 hex digits")
    g.add_argument(
        "--passphrase", metavar="TEXT", help="key = SHA-256(TEXT), as MAVProxy's signing setup"
    )
    add_connection_arguments(s)
    s.set_defaults(func=run_guarded(_setup))
    d = sub.add_parser(
        "disable",
        help="switch signing off on the vehicle (signed) and forget the key",
        description="Send the all-zero SETUP_SIGNING (signed with the stored key), wait until "
        "the vehicle talks unsigned, then remove the stored key.",
    )
    add_connection_arguments(d)
    d.set_defaults(func=run_guarded(_disable))
    w = sub.add_parser("show", help="list stored keys (fingerprints)")
    w.add_argument("--sysid", type=int, default=None, help="only this vehicle")
    w.add_argument("--reveal", action="store_true", help="print the key itself (hex)")
    w.set_defaults(func=run_guarded(_show))
