"""What the core reports outward: motor outputs each step and the vehicle status snapshot."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from fcu.core.estimator.navstate import NavHealth, NavState
from fcu.core.geometry import Vec3
from fcu.core.modes.base import Setpoints


class MavState(IntEnum):
    """HEARTBEAT system_status (MAV_STATE)."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7


class LandedState(IntEnum):
    """EXTENDED_SYS_STATE landed_state (MAV_LANDED_STATE)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True, slots=True)
class MotorOutputs:
    """One cycle's answer to the sim: four ESC commands 0..1 (ArduCopter motor order)."""

    motor_cmd_norm: tuple[float, float, float, float]
    armed: bool


@dataclass(frozen=True, slots=True)
class HomePosition:
    """Home (set at arming unless set by command): WGS-84 and NED from the EKF origin."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_ned_m: Vec3 | None


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Last battery sample plus consumed charge and failsafe level."""

    voltage_v: float | None
    current_a: float
    remaining_pct: float
    consumed_mah: float
    failsafe: str | None


@dataclass(frozen=True, slots=True)
class GpsState:
    """Last GPS fix quality."""

    fix_type: int
    satellites: int


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """Snapshot for HEARTBEAT, SYS_STATUS, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE etc."""

    time_us: int
    armed: bool
    mode: int
    mode_name: str
    system_status: MavState
    landed_state: LandedState
    nav: NavState
    home: HomePosition | None
    battery: BatteryState
    gps: GpsState
    health: NavHealth
    prearm_failures: tuple[str, ...]
    setpoints: Setpoints
    throttle: float
    throttle_hover: float
    failsafe_gcs: bool
