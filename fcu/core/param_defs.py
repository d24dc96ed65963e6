"""Every fcu parameter, declared once: name, type, default, range, unit, one-line doc.

Names, units and meanings follow ArduCopter 4.5 where the parameter exists there (so QGC, MAVProxy
and Mission Planner show familiar names); the list order is the stable MAVLink `param_index`
order — append only, never reorder or rename. Units are ArduPilot's wire units (cm, cm/s, cdeg,
deg/s, ms); `fcu.core.config` converts them to SI once, when they are set.

Defaults for the gains are tuned for the default airframe `kisilowski2020` (2.5 kg, I = 5e-3 kg m²,
arm 0.122 m) flying in the quadsitl sim; the paper's own PI gains are the `kisilowski2020` preset
in `fcu/presets/`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class ParamType(IntEnum):
    """Storage type; values mirror MAV_PARAM_TYPE so the link can send them unchanged."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    FLOAT = 9


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter's declaration."""

    name: str
    type: ParamType
    default: float
    min: float
    max: float
    unit: str
    doc: str


F, I8, I16, I32 = ParamType.FLOAT, ParamType.INT8, ParamType.INT16, ParamType.INT32


def _rate_pid(axis: str, p: float, i: float, d: float, flte: float, fltd: float) -> list[ParamDef]:
    a = f"ATC_RAT_{axis}"
    label = {"RLL": "roll", "PIT": "pitch", "YAW": "yaw"}[axis]
    return [
        ParamDef(f"{a}_P", F, p, 0.0, 5.0, "", f"{label} rate P: normalised torque per rad/s"),
        ParamDef(f"{a}_I", F, i, 0.0, 10.0, "", f"{label} rate I: normalised torque per rad"),
        ParamDef(f"{a}_D", F, d, 0.0, 0.5, "", f"{label} rate D: normalised torque per rad/s²"),
        ParamDef(f"{a}_FF", F, 0.0, 0.0, 2.0, "", f"{label} rate feed-forward on the target"),
        ParamDef(f"{a}_IMAX", F, 0.5, 0.0, 1.0, "", f"{label} rate integrator limit"),
        ParamDef(f"{a}_FLTT", F, 0.0, 0.0, 200.0, "Hz", f"{label} rate target low-pass, 0 = off"),
        ParamDef(f"{a}_FLTE", F, flte, 0.0, 200.0, "Hz", f"{label} rate error low-pass, 0 = off"),
        ParamDef(f"{a}_FLTD", F, fltd, 0.0, 200.0, "Hz", f"{label} rate D-term low-pass, 0 = off"),
    ]


PARAM_DEFS: tuple[ParamDef, ...] = (
    # --- identity, frame, estimator -------------------------------------------------------
    ParamDef("SYSID_THISMAV", I16, 1, 1, 255, "", "MAVLink system id of this vehicle"),
    ParamDef("SYSID_MYGCS", I16, 255, 1, 255, "", "system id of the GCS whose heartbeat counts"),
    ParamDef("FRAME_CLASS", I8, 1, 1, 1, "", "frame class: 1 = quad"),
    ParamDef("FRAME_TYPE", I8, 1, 0, 1, "", "quad layout: 0 = plus (paper), 1 = X (ArduCopter)"),
    ParamDef("AHRS_EKF_TYPE", I8, 3, 3, 10, "", "estimator: 3 = quadsitl EKF, 10 = SITL truth"),
    ParamDef("AHRS_RP_P", F, 0.2, 0.05, 1.0, "1/s", "attitude filter accel correction gain"),
    ParamDef("AHRS_YAW_P", F, 0.2, 0.05, 1.0, "1/s", "attitude filter compass correction gain"),
    ParamDef("COMPASS_DEC", F, 0.0, -3.142, 3.142, "rad", "magnetic declination (east +)"),
    ParamDef("AHRS_GYRO_BI", F, 0.01, 0.0, 0.2, "1/s²", "attitude filter gyro bias gain"),
    ParamDef("INS_GYRO_FILTER", F, 40.0, 0.0, 256.0, "Hz", "gyro low-pass for control, 0 = off"),
    ParamDef("INS_ACCEL_FILTER", F, 20.0, 0.0, 256.0, "Hz", "accel low-pass for control"),
    ParamDef("GPS_DELAY_MS", I16, 120, 0, 500, "ms", "GPS lag to compensate (sim: 120)"),
    ParamDef("EK3_ACC_P_NSE", F, 0.35, 0.01, 5.0, "m/s²", "EKF accel process noise"),
    ParamDef("EK3_ABIAS_P_NSE", F, 0.003, 0.0, 0.1, "m/s³", "EKF accel bias process noise"),
    ParamDef("EK3_ALT_M_NSE", F, 0.5, 0.05, 10.0, "m", "EKF barometer height noise"),
    ParamDef("EK3_POSNE_M_NSE", F, 0.5, 0.05, 10.0, "m", "EKF GPS horizontal position noise"),
    ParamDef("EK3_VELNE_M_NSE", F, 0.3, 0.05, 5.0, "m/s", "EKF GPS horizontal velocity noise"),
    ParamDef("EK3_VELD_M_NSE", F, 0.5, 0.05, 5.0, "m/s", "EKF GPS vertical velocity noise"),
    ParamDef("EK3_GPS_CHECK_H", F, 2.5, 0.5, 50.0, "m", "max GPS eph accepted for position"),
    ParamDef("GPS_MIN_SATS", I8, 6, 0, 30, "", "minimum satellites for a good fix"),
    # --- rate loop (ATC_RAT_*) --------------------------------------------------------------
    *_rate_pid("RLL", 0.10, 0.10, 0.003, 0.0, 20.0),
    *_rate_pid("PIT", 0.10, 0.10, 0.003, 0.0, 20.0),
    *_rate_pid("YAW", 0.30, 0.03, 0.0, 2.5, 0.0),
    # --- attitude loop ------------------------------------------------------------------------
    ParamDef("ATC_ANG_RLL_P", F, 6.0, 0.0, 20.0, "1/s", "roll angle P: rad/s per rad"),
    ParamDef("ATC_ANG_PIT_P", F, 6.0, 0.0, 20.0, "1/s", "pitch angle P: rad/s per rad"),
    ParamDef("ATC_ANG_YAW_P", F, 3.0, 0.0, 20.0, "1/s", "yaw angle P: rad/s per rad"),
    ParamDef("ATC_ACCEL_R_MAX", F, 110000, 0, 1_800_000, "cdeg/s²", "roll accel limit, 0 = off"),
    ParamDef("ATC_ACCEL_P_MAX", F, 110000, 0, 1_800_000, "cdeg/s²", "pitch accel limit, 0 = off"),
    ParamDef("ATC_ACCEL_Y_MAX", F, 27000, 0, 720_000, "cdeg/s²", "yaw accel limit, 0 = off"),
    ParamDef("ATC_RATE_R_MAX", F, 360.0, 0.0, 1080.0, "deg/s", "roll rate limit, 0 = off"),
    ParamDef("ATC_RATE_P_MAX", F, 360.0, 0.0, 1080.0, "deg/s", "pitch rate limit, 0 = off"),
    ParamDef("ATC_RATE_Y_MAX", F, 180.0, 0.0, 1080.0, "deg/s", "yaw rate limit, 0 = off"),
    ParamDef("ATC_ANGLE_BOOST", I8, 1, 0, 1, "", "raise collective with tilt (1/cos)"),
    ParamDef("ANGLE_MAX", I16, 3000, 1000, 8000, "cdeg", "maximum lean angle in all modes"),
    # --- pilot ----------------------------------------------------------------------------------
    ParamDef("PILOT_Y_RATE", F, 202.5, 1.0, 500.0, "deg/s", "yaw rate at full yaw stick"),
    ParamDef("PILOT_SPEED_UP", I16, 250, 50, 500, "cm/s", "pilot max climb rate"),
    ParamDef("PILOT_SPEED_DN", I16, 0, 0, 500, "cm/s", "pilot max descent, 0 = PILOT_SPEED_UP"),
    ParamDef("PILOT_ACCEL_Z", I16, 250, 50, 500, "cm/s²", "pilot vertical acceleration"),
    ParamDef("THR_DZ", I16, 100, 0, 300, "PWM", "throttle dead zone around mid stick"),
    # --- position control (PSC_*) ----------------------------------------------------------------
    ParamDef("PSC_POSZ_P", F, 1.0, 0.0, 5.0, "1/s", "altitude error -> climb rate gain"),
    ParamDef("PSC_VELZ_P", F, 5.0, 0.0, 20.0, "1/s", "climb rate error -> accel gain"),
    ParamDef("PSC_VELZ_I", F, 0.0, 0.0, 10.0, "1/s²", "climb rate error integral gain"),
    ParamDef("PSC_VELZ_IMAX", F, 1000.0, 0.0, 2000.0, "cm/s²", "climb rate integrator limit"),
    ParamDef("PSC_ACCZ_P", F, 0.5, 0.0, 3.0, "", "vertical accel P, throttle per 10 m/s²"),
    ParamDef("PSC_ACCZ_I", F, 1.0, 0.0, 5.0, "", "vertical accel I, throttle per 10 m/s per s"),
    ParamDef("PSC_ACCZ_D", F, 0.0, 0.0, 0.4, "", "vertical accel D"),
    ParamDef("PSC_ACCZ_IMAX", F, 800.0, 0.0, 1000.0, "d%", "vertical accel integrator limit"),
    ParamDef("PSC_ACCZ_FLTE", F, 20.0, 0.0, 100.0, "Hz", "vertical accel error low-pass"),
    ParamDef("PSC_POSXY_P", F, 1.0, 0.0, 5.0, "1/s", "horizontal position -> velocity gain"),
    ParamDef("PSC_VELXY_P", F, 2.0, 0.0, 10.0, "1/s", "horizontal velocity -> accel gain"),
    ParamDef("PSC_VELXY_I", F, 1.0, 0.0, 10.0, "1/s²", "horizontal velocity integral gain"),
    ParamDef("PSC_VELXY_D", F, 0.5, 0.0, 2.0, "", "horizontal velocity derivative gain"),
    ParamDef("PSC_VELXY_IMAX", F, 1000.0, 0.0, 4500.0, "cm/s²", "horizontal vel integrator limit"),
    ParamDef("PSC_VELXY_FLTD", F, 5.0, 0.0, 100.0, "Hz", "horizontal velocity D low-pass"),
    ParamDef("PSC_JERK_XY", F, 5.0, 1.0, 20.0, "m/s³", "horizontal jerk limit of go-to paths"),
    ParamDef("PSC_JERK_Z", F, 5.0, 5.0, 50.0, "m/s³", "vertical jerk limit of go-to paths"),
    # --- navigation speeds ----------------------------------------------------------------------
    ParamDef("WPNAV_SPEED", F, 1000.0, 20.0, 2000.0, "cm/s", "horizontal speed for waypoints/RTL"),
    ParamDef("WPNAV_SPEED_UP", F, 250.0, 10.0, 1000.0, "cm/s", "climb speed for waypoints"),
    ParamDef("WPNAV_SPEED_DN", F, 150.0, 10.0, 500.0, "cm/s", "descent speed for waypoints"),
    ParamDef("WPNAV_RADIUS", F, 200.0, 5.0, 1000.0, "cm", "waypoint reached radius"),
    ParamDef("WPNAV_ACCEL", F, 250.0, 50.0, 500.0, "cm/s²", "horizontal acceleration"),
    ParamDef("WPNAV_ACCEL_Z", F, 100.0, 50.0, 500.0, "cm/s²", "vertical acceleration"),
    ParamDef("LOIT_SPEED", F, 1250.0, 20.0, 3500.0, "cm/s", "LOITER max horizontal speed"),
    ParamDef("LOIT_ACC_MAX", F, 500.0, 100.0, 981.0, "cm/s²", "LOITER max acceleration"),
    ParamDef("LOIT_BRK_ACCEL", F, 250.0, 25.0, 250.0, "cm/s²", "LOITER braking acceleration"),
    ParamDef("GUID_TIMEOUT", F, 3.0, 0.1, 5.0, "s", "GUIDED velocity/attitude target timeout"),
    # --- RTL / LAND -----------------------------------------------------------------------------
    ParamDef("RTL_ALT", F, 1500.0, 200.0, 300000.0, "cm", "RTL return altitude above home"),
    ParamDef("RTL_ALT_FINAL", F, 0.0, 0.0, 1000.0, "cm", "RTL final altitude, 0 = land"),
    ParamDef("RTL_SPEED", F, 0.0, 0.0, 2000.0, "cm/s", "RTL return speed, 0 = WPNAV_SPEED"),
    ParamDef("RTL_LOIT_TIME", I32, 5000, 0, 60000, "ms", "RTL loiter above home before descent"),
    ParamDef("RTL_CLIMB_MIN", F, 0.0, 0.0, 3000.0, "cm", "RTL minimum climb before return"),
    ParamDef("LAND_SPEED", F, 50.0, 30.0, 200.0, "cm/s", "final descent rate"),
    ParamDef("LAND_SPEED_HIGH", F, 0.0, 0.0, 500.0, "cm/s", "descent above LAND_ALT_LOW, 0=WPNAV"),
    ParamDef("LAND_ALT_LOW", F, 1000.0, 100.0, 10000.0, "cm", "height to slow to LAND_SPEED"),
    ParamDef("DISARM_DELAY", I8, 10, 0, 127, "s", "auto-disarm delay after landing, 0 = off"),
    # --- arming / failsafes ---------------------------------------------------------------------
    ParamDef("ARMING_CHECK", I32, 1, 0, 0x7FFFFFFF, "", "pre-arm check bitmask, 1 = all"),
    ParamDef("FS_GCS_ENABLE", I8, 0, 0, 5, "", "GCS failsafe: 0 off, 1 RTL, 5 LAND"),
    ParamDef("FS_GCS_TIMEOUT", F, 5.0, 2.0, 120.0, "s", "GCS heartbeat loss timeout"),
    ParamDef("BATT_MONITOR", I8, 4, 0, 4, "", "battery monitor: 0 off, 4 voltage and current"),
    ParamDef("BATT_CAPACITY", I32, 5000, 0, 100000, "mAh", "battery capacity"),
    ParamDef("BATT_ARM_VOLT", F, 0.0, 0.0, 100.0, "V", "minimum voltage to arm, 0 = off"),
    ParamDef("BATT_LOW_VOLT", F, 10.5, 0.0, 100.0, "V", "low battery voltage, 0 = off"),
    ParamDef("BATT_CRT_VOLT", F, 0.0, 0.0, 100.0, "V", "critical battery voltage, 0 = off"),
    ParamDef("BATT_LOW_TIMER", I8, 10, 0, 120, "s", "seconds below a threshold to trigger"),
    ParamDef("BATT_FS_LOW_ACT", I8, 0, 0, 5, "", "low battery action: 0 warn, 1 land, 2 RTL"),
    ParamDef("BATT_FS_CRT_ACT", I8, 0, 0, 5, "", "critical battery action: 0 warn, 1 land, 2 RTL"),
    # --- motors (MOT_*) -------------------------------------------------------------------------
    ParamDef("MOT_SPIN_ARM", F, 0.10, 0.0, 0.2, "", "motor output when armed and idle"),
    ParamDef("MOT_SPIN_MIN", F, 0.15, 0.0, 0.3, "", "lowest motor output in flight"),
    ParamDef("MOT_SPIN_MAX", F, 0.95, 0.9, 1.0, "", "highest motor output"),
    ParamDef("MOT_THST_EXPO", F, 1.0, -1.0, 1.0, "", "thrust curve: 0 linear, 1 thrust ∝ cmd²"),
    ParamDef("MOT_THST_HOVER", F, 0.35, 0.125, 0.6875, "", "hover throttle (thrust fraction)"),
    ParamDef("MOT_HOVER_LEARN", I8, 2, 0, 2, "", "hover throttle learning: 0 off 1 learn 2 save"),
    ParamDef("MOT_BAT_VOLT_MAX", F, 0.0, 0.0, 100.0, "V", "voltage compensation top, 0 = off"),
    ParamDef("MOT_BAT_VOLT_MIN", F, 0.0, 0.0, 100.0, "V", "voltage compensation bottom"),
    ParamDef("MOT_SPOOL_TIME", F, 0.5, 0.05, 2.0, "s", "spool up time idle -> flight"),
    ParamDef("MOT_YAW_HEADROOM", I16, 200, 0, 500, "PWM", "output reserved for yaw"),
    # --- fence ----------------------------------------------------------------------------------
    ParamDef("FENCE_ENABLE", I8, 0, 0, 1, "", "geofence enable"),
    ParamDef("FENCE_TYPE", I8, 7, 0, 15, "", "fence types: 1 max alt, 2 circle, 4 polygon"),
    ParamDef("FENCE_ACTION", I8, 1, 0, 5, "", "breach: 0 report, 1 RTL/land, 2 land, 4 brake"),
    ParamDef("FENCE_ALT_MAX", F, 100.0, 10.0, 1000.0, "m", "fence maximum altitude above home"),
    ParamDef("FENCE_RADIUS", F, 300.0, 30.0, 10000.0, "m", "circular fence radius around home"),
    ParamDef("FENCE_MARGIN", F, 2.0, 1.0, 10.0, "m", "distance inside the fence to stay"),
    # --- missions, guided, rally, RC (missions issue; appended, never reorder) --------------------
    ParamDef("COMPASS_AUTODEC", I8, 1, 0, 1, "", "set COMPASS_DEC from WMM at the EKF origin"),
    ParamDef("AUTO_OPTIONS", I32, 0, 0, 7, "", "AUTO: 1 allow arming, 2 takeoff w/o throttle"),
    ParamDef("WP_YAW_BEHAVIOR", I8, 2, 0, 3, "", "AUTO yaw: 0 keep, 1 face wp, 2 not in RTL"),
    ParamDef("GUID_OPTIONS", I32, 0, 0, 255, "", "GUIDED: 8 = attitude target thrust is thrust"),
    ParamDef("RALLY_LIMIT_KM", F, 0.3, 0.0, 100.0, "km", "farthest rally point RTL uses"),
    ParamDef("RALLY_INCL_HOME", I8, 1, 0, 1, "", "RTL may pick home when it is closer"),
    ParamDef("RC_OVERRIDE_TIME", F, 3.0, -1.0, 120.0, "s", "RC override/MANUAL_CONTROL timeout"),
    ParamDef("FS_THR_ENABLE", I8, 1, 0, 6, "", "RC failsafe: 0 off, 1 RTL, 3 land, 5 land"),
    ParamDef("MIS_RESTART", I8, 0, 0, 1, "", "AUTO: 0 resume mission, 1 restart from start"),
    ParamDef("ATC_SLEW_YAW", F, 6000.0, 500.0, 18000.0, "cdeg/s", "AUTO/GUIDED yaw slew rate"),
    ParamDef("GCS_PID_MASK", I16, 0, 0, 15, "", "PID_TUNING axes: 1 roll 2 pitch 4 yaw 8 accel z"),
    ParamDef("ATC_THR_MIX_MIN", F, 0.1, 0.1, 0.25, "", "throttle-mix landed: attitude may lift"),
    ParamDef("ATC_THR_MIX_MAX", F, 0.5, 0.5, 0.9, "", "throttle-mix in auto-throttle flight"),
    ParamDef("ATC_THR_MIX_MAN", F, 0.1, 0.1, 0.9, "", "throttle-mix in manual-throttle flight"),
)

PARAM_INDEX: dict[str, int] = {d.name: i for i, d in enumerate(PARAM_DEFS)}
PARAM_BY_NAME: dict[str, ParamDef] = {d.name: d for d in PARAM_DEFS}

assert len(PARAM_INDEX) == len(PARAM_DEFS), "duplicate parameter name"
assert all(len(d.name) <= 16 for d in PARAM_DEFS), "parameter name longer than 16 chars"
