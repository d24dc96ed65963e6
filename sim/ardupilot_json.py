"""ArduPilot's JSON SITL interface, sans I/O: servo packets in, JSON state lines out.

The format is ArduPilot's (`libraries/SITL/SIM_JSON.cpp`, `libraries/SITL/examples/JSON`):

- servo packet (ArduPilot -> physics, UDP, little-endian, no padding):
  `uint16 magic, uint16 frame_rate, uint32 frame_count, uint16 pwm[16]` with magic 18458
  (40 bytes), or `pwm[32]` with magic 29569 (72 bytes, `SERVO_32_ENABLE = 1`). `frame_rate`
  is the time step ArduPilot asks for (Hz, `SIM_RATE_HZ`); `frame_count` increments once per
  frame and restarts when SITL restarts; PWM in microseconds, typically 1000..2000.
- state line (physics -> ArduPilot): one JSON object framed by newlines,
  `"\\n{...}\\n"`, with `timestamp` (s, absolute physics time), `imu.gyro` (rad/s, body),
  `imu.accel_body` (m/s^2, body, specific force), `position` (m, NED from home),
  `velocity` (m/s, NED), `quaternion` (w, x, y, z; body -> NED) and optional
  `velocity_wind` (m/s, NED), `battery.voltage` (V) / `battery.current` (A), `rng_1` (m),
  `airspeed` (m/s).

ArduPilot's parser is not a JSON parser: it finds each key with `strstr`, skips the key and
`":`, then `sscanf`s `[%f, %f, %f]`. So the line is written compactly (no space after a
colon), vectors as plain arrays, and `velocity` before `velocity_wind` (the first match of
"velocity" must be the velocity key). Body frame FRD = ArduPilot's body frame.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAGIC_16 = 18458
MAGIC_32 = 29569
SERVO_16 = struct.Struct("<HHI16H")
SERVO_32 = struct.Struct("<HHI32H")
PWM_MIN_US = 1000
PWM_MAX_US = 2000
N_MOTORS = 4


class JsonSitlError(ValueError):
    """A servo packet or a state that cannot be coded (the reason says why)."""


@dataclass(frozen=True, slots=True)
class ServoPacket:
    """One decoded ArduPilot servo packet."""

    magic: int  # MAGIC_16 or MAGIC_32
    frame_rate_hz: int  # time step ArduPilot asks for: 1 / frame_rate_hz seconds
    frame_count: int  # increments per frame; restarts with SITL
    pwm_us: tuple[int, ...]  # 16 or 32 channels, microseconds (0 = channel not output)

    @property
    def channels(self) -> int:
        """16 or 32."""
        return len(self.pwm_us)


def parse_servo_packet(data: bytes) -> ServoPacket:
    """Decode one UDP payload from ArduPilot; JsonSitlError for a wrong size, magic or rate."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise JsonSitlError(f"servo packet must be bytes, got {type(data).__name__}")
    n = len(data)
    if n == SERVO_16.size:
        fields = SERVO_16.unpack(data)
        expected = MAGIC_16
    elif n == SERVO_32.size:
        fields = SERVO_32.unpack(data)
        expected = MAGIC_32
    else:
        raise JsonSitlError(
            f"servo packet of {n} bytes (expected {SERVO_16.size} or {SERVO_32.size})"
        )
    magic, rate, count = fields[0], fields[1], fields[2]
    if magic != expected:
        raise JsonSitlError(f"servo packet magic {magic} (expected {expected} for {n} bytes)")
    if rate == 0:
        raise JsonSitlError("servo packet frame_rate is 0 Hz")
    return ServoPacket(magic, rate, count, tuple(fields[3:]))


def encode_servo_packet(
    frame_rate_hz: int, frame_count: int, pwm_us: Sequence[int], *, channels: int = 16
) -> bytes:
    """Encode a servo packet as ArduPilot sends it (for clients and tests); pads with 0."""
    if channels not in (16, 32):
        raise JsonSitlError(f"channels must be 16 or 32, got {channels}")
    pwm = [int(v) for v in pwm_us]
    if len(pwm) > channels or any(not 0 <= v <= 0xFFFF for v in pwm):
        raise JsonSitlError(f"pwm_us must be up to {channels} values in 0..65535")
    if not (0 < frame_rate_hz <= 0xFFFF and 0 <= frame_count <= 0xFFFFFFFF):
        raise JsonSitlError("frame_rate_hz must be 1..65535 and frame_count 0..2^32-1")
    pwm += [0] * (channels - len(pwm))
    if channels == 16:
        return SERVO_16.pack(MAGIC_16, frame_rate_hz, frame_count, *pwm)
    return SERVO_32.pack(MAGIC_32, frame_rate_hz, frame_count, *pwm)


def pwm_to_motor_cmd(
    pwm_us: Sequence[int],
    out: np.ndarray | None = None,
    *,
    pwm_min_us: int = PWM_MIN_US,
    pwm_max_us: int = PWM_MAX_US,
) -> np.ndarray:
    """ESC commands 0..1 of motors 1..4 from servo channels 1..4 (ArduCopter motor order).

    ArduCopter's quad X outputs motor i on SERVO i (1 front-right CCW, 2 rear-left CCW,
    3 front-left CW, 4 rear-right CW), the order the physics uses, so channel i drives
    motor i: (pwm - 1000) / 1000, clipped. Channel value 0 (not output) is 0.
    `out`: an optional float64 array of 4 to fill instead of allocating.
    """
    if len(pwm_us) < N_MOTORS:
        raise JsonSitlError(f"need at least {N_MOTORS} PWM channels, got {len(pwm_us)}")
    cmd = np.empty(N_MOTORS) if out is None else out
    span = float(pwm_max_us - pwm_min_us)
    for i in range(N_MOTORS):
        c = (pwm_us[i] - pwm_min_us) / span
        cmd[i] = 0.0 if c < 0.0 else (1.0 if c > 1.0 else c)
    return cmd


def motor_cmd_to_pwm(cmd: Sequence[float]) -> list[int]:
    """PWM microseconds for ESC commands 0..1 (the inverse of `pwm_to_motor_cmd`, rounded)."""
    return [int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * min(max(c, 0.0), 1.0))) for c in cmd]


def _vec(values) -> list[float]:
    out = [float(v) for v in values]
    for v in out:
        if not math.isfinite(v):
            raise JsonSitlError(f"state has a non-finite value: {out}")
    return out


def encode_state(
    state,
    *,
    timestamp_s: float | None = None,
    wind: bool = True,
    battery: bool = True,
    rangefinder_m: float | None = None,
    airspeed_m_s: float | None = None,
) -> bytes:
    """One JSON state line for ArduPilot from a `VehicleState` (or a `VehicleView`).

    `timestamp_s` defaults to `state.time_s`. Optional fields: `velocity_wind` and `battery`
    (on by default), `rng_1` and `airspeed` when given. JsonSitlError on a NaN/inf value
    (ArduPilot would silently read garbage).
    """
    t = float(state.time_s if timestamp_s is None else timestamp_s)
    if not math.isfinite(t) or t < 0.0:
        raise JsonSitlError(f"timestamp must be finite and >= 0, got {t}")
    doc: dict = {
        "timestamp": t,
        "imu": {
            "gyro": _vec(state.omega_frd_rad_s),
            "accel_body": _vec(state.specific_force_frd_m_s2),
        },
        "position": _vec(state.pos_ned_m),
        "velocity": _vec(state.vel_ned_m_s),  # must precede velocity_wind (strstr)
        "quaternion": _vec(state.q_wxyz),
    }
    if wind:
        doc["velocity_wind"] = _vec(state.wind_ned_m_s)
    if battery:
        volt, amp = _vec((state.battery_voltage_v, state.battery_current_a))
        doc["battery"] = {"voltage": volt, "current": amp}
    if rangefinder_m is not None:
        doc["rng_1"] = _vec((rangefinder_m,))[0]
    if airspeed_m_s is not None:
        doc["airspeed"] = _vec((airspeed_m_s,))[0]
    return b"\n" + json.dumps(doc, separators=(",", ":")).encode("ascii") + b"\n"


def decode_state(line: bytes | str) -> dict:
    """Parse a state line back into a dict (for clients and tests); JsonSitlError if bad."""
    text = line.decode("ascii") if isinstance(line, bytes | bytearray) else line
    try:
        doc = json.loads(text.strip())
    except (ValueError, UnicodeDecodeError) as exc:
        raise JsonSitlError(f"not a JSON state line: {exc}") from None
    if not isinstance(doc, dict):
        raise JsonSitlError("state line is not a JSON object")
    for key in ("timestamp", "imu", "position", "velocity"):
        if key not in doc:
            raise JsonSitlError(f"state line lacks the mandatory field {key!r}")
    if "quaternion" not in doc and "attitude" not in doc:
        raise JsonSitlError("state line has neither quaternion nor attitude")
    return doc
