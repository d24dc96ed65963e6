"""MANUAL_CONTROL and RC_CHANNELS_OVERRIDE from the ground station -> pilot sticks.

Only the GCS whose system id is SYSID_MYGCS may fly the vehicle this way (ArduPilot's rule).
Sticks drive STABILIZE, ALT_HOLD and LOITER (and raise AUTO from the ground); every message
also feeds the core's RC failsafe, which triggers when they stop for RC_OVERRIDE_TIME.

MANUAL_CONTROL: x pitch (+1000 = stick forward = nose down), y roll, r yaw (-1000..1000),
z throttle (0..1000); INT16_MAX marks an axis as unused (it keeps its last value).
RC_CHANNELS_OVERRIDE: channels 1-4 = roll, pitch, throttle, yaw (ArduPilot's RCMAP default),
PWM 1000..2000; pitch PWM above 1500 = stick back = nose up; UINT16_MAX = leave as is, 0 =
release (back to centre, throttle low: there is no radio to fall back to).
Roll, pitch and yaw get a dead zone of `STICK_DEADZONE` around centre (RCn_DZ = 20 PWM); the
throttle dead band is THR_DZ, applied by the modes.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.commands import PilotInput
from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
INT16_MAX = 32767
UINT16_MAX = 65535
STICK_DEADZONE = 0.04  # 20 PWM of 500


def deadzone(value: float, dz: float = STICK_DEADZONE) -> float:
    """Zero inside +-dz, rescaled outside so full stick is still 1."""
    if not math.isfinite(value):
        return 0.0
    v = max(-1.0, min(1.0, value))
    if abs(v) <= dz:
        return 0.0
    return math.copysign((abs(v) - dz) / (1.0 - dz), v)


class ManualControlProtocol:
    """Keeps the latest stick values and hands them to the core."""

    def __init__(self, gcs: GcsEndpoint, autopilot) -> None:
        self.gcs = gcs
        self.ap = autopilot
        self.sticks = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "throttle": 0.0}
        self.accepted = 0
        self.refused = 0  # not from SYSID_MYGCS or not for us
        gcs.on("MANUAL_CONTROL", self._on_manual_control)
        gcs.on("RC_CHANNELS_OVERRIDE", self._on_override)

    def _from_my_gcs(self, req: Request) -> bool:
        if req.src_system != self.ap.cfg.sysid_mygcs:
            self.refused += 1
            return False
        return True

    def _apply(self) -> None:
        s = self.sticks
        self.ap.set_pilot_input(
            PilotInput(deadzone(s["roll"]), deadzone(s["pitch"]), deadzone(s["yaw"]), s["throttle"])
        )
        self.accepted += 1

    def _on_manual_control(self, req: Request) -> None:
        m = req.msg
        if int(m.target) not in (0, self.gcs.sysid) or not self._from_my_gcs(req):
            return
        s = self.sticks
        if m.x != INT16_MAX:
            s["pitch"] = -m.x / 1000.0
        if m.y != INT16_MAX:
            s["roll"] = m.y / 1000.0
        if m.r != INT16_MAX:
            s["yaw"] = m.r / 1000.0
        if m.z != INT16_MAX:
            s["throttle"] = max(0.0, min(1.0, m.z / 1000.0))
        self._apply()

    def _on_override(self, req: Request) -> None:
        m = req.msg
        if not self._from_my_gcs(req):
            return
        s = self.sticks
        for name, pwm, centre in (
            ("roll", m.chan1_raw, True),
            ("pitch", m.chan2_raw, True),
            ("throttle", m.chan3_raw, False),
            ("yaw", m.chan4_raw, True),
        ):
            if pwm == UINT16_MAX:
                continue
            if pwm == 0:
                s[name] = 0.0
                continue
            pwm = max(1000, min(2000, int(pwm)))
            s[name] = (pwm - 1500) / 500.0 if centre else (pwm - 1000) / 1000.0
        self._apply()
