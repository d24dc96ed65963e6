"""What the estimator tells the rest of the fcu: attitude, rates, position, velocity, health."""

from __future__ import annotations

from dataclasses import dataclass

from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import Quat, Vec3


@dataclass(frozen=True, slots=True)
class NavHealth:
    """Estimator health flags, used by arming checks and mode requirements."""

    attitude_ok: bool = False
    horiz_pos_ok: bool = False
    vert_ok: bool = False
    gps_ok: bool = False
    mag_ok: bool = False

    @property
    def healthy(self) -> bool:
        """Attitude and height good: enough for non-GPS modes."""
        return self.attitude_ok and self.vert_ok


@dataclass(frozen=True, slots=True)
class NavState:
    """Estimated vehicle state. Position is NED metres from the EKF origin (first good GPS fix).

    euler_rad is (roll, pitch, yaw); accel_ned_m_s2 is kinematic acceleration (gravity removed).
    lat/lon/alt are NaN until the origin is set.
    """

    time_us: int
    q_wxyz: Quat
    euler_rad: Vec3
    omega_frd_rad_s: Vec3
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    accel_ned_m_s2: Vec3
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    origin_set: bool
    health: NavHealth


#: `NavState(...)` for the 400 Hz path: the same frozen object, built positionally without the
#: dataclass __init__'s per-field object.__setattr__ (see frozen_build).
make_nav_state = positional_builder(NavState)
