"""MAVLink 2 message signing of the GCS links: key, timestamp and the gate on incoming frames.

Behaviour follows ArduPilot's `GCS_Signing.cpp` and the MAVLink signing spec:

- `SETUP_SIGNING` addressed to this vehicle (target_system exactly ours, target_component ours or
  0) installs the 32-byte key and the initial timestamp on every GCS link at once; an all-zero
  key with a zero timestamp disables signing. The HIL link to the sim is never signed.
- Once enabled, every outgoing frame on a GCS link is signed (pymavlink's `MAVLink.signing` on
  the link's encoder; link_id = the link's index) and every incoming frame must carry a valid
  signature, except RADIO_STATUS and RADIO, which radios inject unsigned (ArduPilot's
  accept list). Refused frames never reach a handler; each link counts them as unsigned, bad
  signature or replay (`LinkCounters`, reported by `link_health`).
- Replay protection: a signed timestamp (10 us units since 2015-01-01) must grow per stream
  (link_id, sysid, compid of the signature), over all links together (ArduPilot shares one
  stream table); a stream not seen before is accepted only if its timestamp is at most one
  minute behind ours. The signature is checked *before* the stream table is touched (as the
  C library does): pymavlink's own `check_signature` records the timestamp first, so a forged
  frame with a future timestamp would lock the real ground station out; that is why the check
  here is ours (20 lines of hashlib) and pymavlink signs only the outgoing side.
- SETUP_SIGNING itself passes the same gate: while signing is off it is accepted unsigned from
  any link (first provisioning, like ArduPilot on any link but USB); once on, changing or
  removing the key needs a SETUP_SIGNING signed with the current key. ArduPilot also accepts
  everything unsigned on channel 0 (USB, "assumed secure"); SITL links are all sockets, so no
  link is exempt here.
- The key and the latest timestamp live in a file beside the parameters (`<params>.signing`,
  mode 0600, atomic write + fsync), loaded at start and at each reboot; the timestamp is saved
  every 30 s of sim time and the loaded one is advanced by one minute, so it never goes back
  (ArduPilot's scheme). Where ArduPilot raises the timestamp to GPS time, the fcu raises it to
  the host clock (SITL's GPS time is the host clock too): signing time is link behaviour, it
  never feeds the flight. The key is never logged: STATUSTEXT says "signing enabled/disabled",
  and the recorder gets SETUP_SIGNING frames with the key bytes zeroed (`redact_setup_signing`).
"""

from __future__ import annotations

import contextlib
import enum
import hashlib
import hmac
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.params import fsync_dir, write_atomically

if TYPE_CHECKING:
    from fcu.core.sensors import SensorFrame
    from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
KEY_LEN = 32
SIGNATURE_BLOCK_LEN = 13  # link_id (1) + timestamp (6) + signature (6)
IFLAG_SIGNED = 0x01
EPOCH_2015_S = 1_420_070_400  # 2015-01-01 00:00 UTC: zero of the signing timestamp
TICKS_PER_S = 100_000  # the signing timestamp counts 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may be at most one minute behind us
BOOT_ADVANCE = 60 * TICKS_PER_S  # at load: stored timestamp + one minute (saved every 30 s)
SAVE_PERIOD_US = 30_000_000  # timestamp to the file every 30 s of sim time
CLOCK_PERIOD_US = 1_000_000  # timestamp raised to the host clock every second of sim time
MAX_STREAMS = 64  # streams remembered; a new one beyond this is refused (C library: 16)
TIMESTAMP_MAX = (1 << 48) - 1
#: Accepted without a (valid) signature, as ArduPilot does: what SiK radios inject.
ALLOWED_UNSIGNED = frozenset({_M.MAVLINK_MSG_ID_RADIO_STATUS, _M.MAVLINK_MSG_ID_RADIO})
SETUP_SIGNING_ID = _M.MAVLINK_MSG_ID_SETUP_SIGNING


def signing_time_now(wall_s: float) -> int:
    """Unix time in seconds -> signing timestamp (10 us ticks since 2015-01-01)."""
    return max(0, int((wall_s - EPOCH_2015_S) * TICKS_PER_S))


class Verdict(enum.IntEnum):
    """What the gate decided about one incoming frame."""

    ACCEPTED = 0  # valid signature, fresh timestamp
    ALLOWED_UNSIGNED = 1  # RADIO_STATUS / RADIO without a valid signature
    UNSIGNED = 2  # no signature (or a MAVLink 1 frame)
    BAD_SIGNATURE = 3  # signed with another key, or altered
    REPLAY = 4  # valid signature but a timestamp already seen on its stream, or too old


@dataclass(frozen=True, slots=True)
class SigningKey:
    """A 32-byte secret key and a signing timestamp (10 us ticks since 2015-01-01)."""

    secret_key: bytes
    timestamp: int

    def __post_init__(self) -> None:
        if len(self.secret_key) != KEY_LEN:
            raise ValueError(f"signing key must be {KEY_LEN} bytes, got {len(self.secret_key)}")
        if not 0 <= self.timestamp <= TIMESTAMP_MAX:
            raise ValueError(f"signing timestamp {self.timestamp} out of the 48-bit range")

    @property
    def disables(self) -> bool:
        """All-zero key and zero timestamp: the MAVLink way to switch signing off."""
        return self.timestamp == 0 and not any(self.secret_key)


def frame_signature(secret_key: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature: sha256(key + header..timestamp)[:6]."""
    return hashlib.sha256(secret_key + frame_without_signature).digest()[:6]


class SigningState:
    """The key, our timestamp and the per-stream timestamps of one vehicle. No I/O, no clock.

    `check` is the gate on every incoming frame; `sign` packs an outgoing one. Timestamps are
    10 us ticks since 2015-01-01 (MAVLink's signing time).
    """

    def __init__(self, key: SigningKey) -> None:
        if key.disables:
            raise ValueError("an all-zero key disables signing; it cannot sign")
        self.secret_key = bytes(key.secret_key)
        self.timestamp = key.timestamp
        self._streams: dict[tuple[int, int, int], int] = {}

    def raise_timestamp(self, timestamp: int) -> None:
        """Our timestamp never goes back: max(ours, `timestamp`)."""
        if timestamp > self.timestamp:
            self.timestamp = min(timestamp, TIMESTAMP_MAX)

    def check(self, raw: bytes, msg_id: int, src_system: int, src_component: int) -> Verdict:
        """Decide about one complete frame (exact wire bytes, CRC already checked)."""
        signed = len(raw) > 12 + SIGNATURE_BLOCK_LEN and raw[0] == 0xFD and raw[2] & IFLAG_SIGNED
        if not signed:
            return Verdict.ALLOWED_UNSIGNED if msg_id in ALLOWED_UNSIGNED else Verdict.UNSIGNED
        expected = frame_signature(self.secret_key, raw[:-6])
        if not hmac.compare_digest(expected, raw[-6:]):
            bad = Verdict.BAD_SIGNATURE
            return Verdict.ALLOWED_UNSIGNED if msg_id in ALLOWED_UNSIGNED else bad
        link_id = raw[-SIGNATURE_BLOCK_LEN]
        timestamp = int.from_bytes(raw[-12:-6], "little")
        stream = (link_id, src_system, src_component)
        last = self._streams.get(stream)
        if last is None:
            too_old = timestamp + NEW_STREAM_WINDOW < self.timestamp
            if too_old or len(self._streams) >= MAX_STREAMS:
                return Verdict.ALLOWED_UNSIGNED if msg_id in ALLOWED_UNSIGNED else Verdict.REPLAY
        elif timestamp <= last:
            return Verdict.ALLOWED_UNSIGNED if msg_id in ALLOWED_UNSIGNED else Verdict.REPLAY
        self._streams[stream] = timestamp
        self.raise_timestamp(timestamp)
        return Verdict.ACCEPTED

    def sign(self, msg: mavlink2.MAVLink_message, encoder: mavlink2.MAVLink, link_id: int) -> bytes:
        """Pack `msg` signed with our key and the next timestamp (pymavlink signs)."""
        s = encoder.signing
        s.secret_key = self.secret_key
        s.link_id = link_id
        s.sign_outgoing = True
        s.timestamp = self.timestamp
        raw = msg.pack(encoder)
        self.timestamp = s.timestamp  # pymavlink counted one tick per frame
        return raw


def unsign_encoder(encoder: mavlink2.MAVLink) -> None:
    """Back to unsigned packing (signing disabled)."""
    s = encoder.signing
    s.secret_key = None
    s.sign_outgoing = False
    s.timestamp = 0
    s.link_id = 0


def redact_setup_signing(raw: bytes) -> bytes:
    """A SETUP_SIGNING frame with the secret key bytes zeroed and the CRC made valid again.

    What the recorder gets instead of the real frame: same length, header, target and initial
    timestamp, so logs stay decodable, but the key is never written to disk. A signature, if
    any, is left as it was (it no longer verifies). Other frames are returned unchanged.
    """
    if len(raw) < 8:
        return raw
    if raw[0] == 0xFD and len(raw) >= 12:
        header_len, msg_id = 10, raw[7] | raw[8] << 8 | raw[9] << 16
    elif raw[0] == 0xFE:
        header_len, msg_id = 6, raw[5]
    else:
        return raw
    if msg_id != SETUP_SIGNING_ID:
        return raw
    mlen = raw[1]
    out = bytearray(raw)
    key_start = header_len + 10  # payload: initial_timestamp u64, target sys, target comp, key
    key_end = header_len + min(mlen, 10 + KEY_LEN)
    for i in range(key_start, key_end):
        out[i] = 0
    crc = _M.x25crc(bytes(out[1 : header_len + mlen]))
    crc.accumulate(bytes([_M.MAVLink_setup_signing_message.crc_extra]))
    out[header_len + mlen] = crc.crc & 0xFF
    out[header_len + mlen + 1] = crc.crc >> 8
    return bytes(out)


def key_file_for(params_path: str | os.PathLike[str] | None) -> Path | None:
    """Where the signing key of a vehicle lives: beside its parameter file (`<params>.signing`)."""
    if params_path is None:
        return None
    p = Path(params_path)
    return p.with_name(p.name + ".signing")


class SigningKeyFile:
    """The key and the latest timestamp in one small JSON file, mode 0600, written atomically.

    A missing file means signing is off. A corrupt or unreadable one also leaves signing off
    (ArduPilot does the same with a bad magic) and keeps the reason in `load_error`.
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.load_error = ""

    def load(self) -> SigningKey | None:
        self.load_error = ""
        if self.path is None or not self.path.exists():
            return None
        try:
            data = json.loads(self.path.read_text(encoding="ascii"))
            key = SigningKey(bytes.fromhex(data["secret_key"]), int(data["timestamp"]))
        except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            self.load_error = f"signing key file {self.path} unreadable, signing off: {exc}"
            return None
        return None if key.disables else key

    def save(self, key: SigningKey) -> None:
        """Write key + timestamp (tmp file 0600 + fsync + os.replace). OSError on failure."""
        if self.path is None:
            return
        text = json.dumps({"secret_key": key.secret_key.hex(), "timestamp": key.timestamp})
        write_atomically(self.path, text + "\n", mode=0o600)

    def remove(self) -> None:
        if self.path is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        fsync_dir(self.path.parent)


class SigningProtocol:
    """SETUP_SIGNING, the key file and the periodic timestamp work of one vehicle's GCS links.

    Made by `fcu.app.assemble` (at boot and at each reboot): loads the key file and installs the
    signing state on every GCS link (or removes it). `state` is None while signing is off.
    """

    def __init__(
        self,
        gcs: GcsEndpoint,
        key_file: SigningKeyFile,
        *,
        send_text: Callable[[int, str], None] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.gcs = gcs
        self.key_file = key_file
        self._send_text = send_text
        self._wall_clock = wall_clock
        self.state: SigningState | None = None
        self._wake: Callable[[int], None] | None = None
        self.save_errors = 0
        self.last_error = ""
        self._saved_timestamp = 0
        self._next_save_us = SAVE_PERIOD_US
        self._next_clock_us = 0
        # At a reboot the links still hold the previous state: its timestamp is kept, so ours
        # never goes back even if the last save is older (streams start afresh, as on a boot).
        previous = max((ln.signing.timestamp for ln in gcs.links if ln.signing), default=0)
        key = key_file.load()
        if key_file.load_error:
            self.last_error = key_file.load_error
        if key is not None:
            boot = min(max(key.timestamp + BOOT_ADVANCE, previous), TIMESTAMP_MAX)
            self._saved_timestamp = key.timestamp
            self._install(SigningKey(key.secret_key, boot))
        else:
            self._install(None)
        gcs.on("SETUP_SIGNING", self._on_setup_signing)
        self._wake = gcs.on_due(self._on_cycle)
        gcs.on_idle(self._on_idle)

    @property
    def enabled(self) -> bool:
        return self.state is not None

    # -- links -----------------------------------------------------------------------------
    def _install(self, key: SigningKey | None) -> None:
        """Signing on (a fresh state for `key`) or off, on every GCS link at once."""
        if key is None:
            self.state = None
        else:
            self.state = SigningState(key)
            self.state.raise_timestamp(signing_time_now(self._wall_clock()))
        for link_id, link in enumerate(self.gcs.links):
            link.set_signing(self.state, link_id)
        if self._wake is not None:
            self._wake(0)  # the timestamp upkeep runs (or sleeps) from the next cycle

    # -- SETUP_SIGNING -----------------------------------------------------------------------
    def _on_setup_signing(self, req: Request) -> None:
        m = req.msg
        # Not the broadcast address: a key is set up for one vehicle at a time.
        if m.target_system != self.gcs.sysid or m.target_component not in (0, self.gcs.compid):
            return
        try:
            key = SigningKey(bytes(m.secret_key), int(m.initial_timestamp))
        except (ValueError, TypeError):
            self._text(_M.MAV_SEVERITY_WARNING, "signing: bad SETUP_SIGNING refused")
            return
        if key.disables:
            self._install(None)
            try:
                self.key_file.remove()
            except OSError as exc:
                self._failed(exc)
            self._text(_M.MAV_SEVERITY_NOTICE, "signing disabled")
            return
        self._install(key)
        self._save()
        self._text(_M.MAV_SEVERITY_NOTICE, "signing enabled")  # goes out signed

    # -- timestamp upkeep --------------------------------------------------------------------
    def _on_cycle(self, frame: SensorFrame) -> int | None:
        """Timestamp upkeep on its sim-time periods; the next time it is due (None: off)."""
        state = self.state
        if state is None:
            return None
        t = frame.time_us
        if t >= self._next_clock_us:
            self._next_clock_us = t + CLOCK_PERIOD_US
            state.raise_timestamp(signing_time_now(self._wall_clock()))
        if t >= self._next_save_us:
            self._next_save_us = t + SAVE_PERIOD_US
            if state.timestamp > self._saved_timestamp:
                self._save()
        return min(self._next_clock_us, self._next_save_us)

    def _on_idle(self, _wall_s: float) -> None:
        if self.state is not None:
            self.state.raise_timestamp(signing_time_now(self._wall_clock()))

    def _save(self) -> None:
        state = self.state
        if state is None:
            return
        try:
            self.key_file.save(SigningKey(state.secret_key, state.timestamp))
        except OSError as exc:
            self._failed(exc)
            return
        self._saved_timestamp = state.timestamp

    def _failed(self, exc: OSError) -> None:
        self.save_errors += 1
        self.last_error = f"signing key file: {exc}"
        self._text(_M.MAV_SEVERITY_ERROR, "signing: cannot save the key file")

    def _text(self, severity: int, text: str) -> None:
        if self._send_text is not None:
            self._send_text(severity, text)
