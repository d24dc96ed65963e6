"""Pre-arm and arm checks (ArduCopter AP_Arming_Copter), with ArduPilot-style refusal texts.

`ARMING_CHECK` is a bitmask (1 = all). Checks that protect the vehicle no matter what
(mode allows arming, a position estimate for position modes, an attitude estimate) are
mandatory and run even with ARMING_CHECK = 0; only a force arm (param2 = 2989) skips them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

FORCE_ARM_MAGIC = 2989
FORCE_DISARM_MAGIC = 21196


class ArmingCheck(IntFlag):
    """ARMING_CHECK bits (ArduPilot values)."""

    ALL = 1
    BARO = 2
    COMPASS = 4
    GPS = 8
    INS = 16
    PARAMETERS = 32
    RC = 64
    VOLTAGE = 128
    BATTERY = 256


@dataclass(frozen=True, slots=True)
class ArmingInputs:
    """Everything the checks look at (a snapshot, so the checks are a pure function)."""

    armed: bool
    arming_check: int
    attitude_ok: bool
    vert_ok: bool
    horiz_pos_ok: bool
    imu_present: bool
    baro_present: bool
    mag_present: bool
    gps_fix_type: int
    mode_name: str
    mode_allows_arming: bool
    mode_requires_position: bool
    battery_voltage_v: float | None
    batt_arm_volt_v: float
    battery_failsafe: str | None
    gcs_failsafe: bool


def prearm_failures(x: ArmingInputs) -> list[str]:
    """Texts of every failing pre-arm check ("PreArm: ..."), empty when ready to arm."""
    out: list[str] = []
    bits = x.arming_check

    def on(bit: ArmingCheck) -> bool:
        return bool(bits & ArmingCheck.ALL) or bool(bits & bit)

    if on(ArmingCheck.INS) and not x.imu_present:
        out.append("PreArm: Gyros not healthy")
    if on(ArmingCheck.BARO) and not x.baro_present:
        out.append("PreArm: Barometer not healthy")
    if on(ArmingCheck.COMPASS) and not x.mag_present:
        out.append("PreArm: Compass not healthy")
    if on(ArmingCheck.GPS) and x.mode_requires_position and x.gps_fix_type < 3:
        out.append("PreArm: Need 3D Fix")
    if on(ArmingCheck.BATTERY):
        v = x.battery_voltage_v
        if x.batt_arm_volt_v > 0.0 and v is not None and v < x.batt_arm_volt_v:
            out.append("PreArm: Battery 1 below minimum arming voltage")
        if x.battery_failsafe is not None:
            out.append(f"PreArm: Battery 1 {x.battery_failsafe} failsafe")
    if on(ArmingCheck.PARAMETERS) and x.gcs_failsafe:
        out.append("PreArm: GCS failsafe on")
    # mandatory: the estimator must be usable
    if not x.attitude_ok:
        out.append("PreArm: AHRS not healthy")
    elif not x.vert_ok:
        out.append("PreArm: EKF vertical position is bad")
    if x.mode_requires_position and not x.horiz_pos_ok:
        out.append("PreArm: Need Position Estimate")
    return out


def arm_failures(x: ArmingInputs) -> list[str]:
    """Checks made at the moment of arming ("Arm: ..."), after the pre-arm checks."""
    out: list[str] = []
    if x.armed:
        out.append("Arm: Already armed")
    if not x.mode_allows_arming:
        out.append(f"Arm: Mode {x.mode_name} not armable")
    return out
