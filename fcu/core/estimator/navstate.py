"""What the estimator tells the rest of the fcu: attitude, rates, position, velocity, health."""

from __future__ import annotations

from dataclasses import dataclass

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


_SETTERS = tuple(NavState.__dict__[name].__set__ for name in NavState.__dataclass_fields__)
_S = _SETTERS
_new = object.__new__


def make_nav_state(time_us: int, q_wxyz: Quat, euler_rad: Vec3, omega_frd_rad_s: Vec3,
                   pos_ned_m: Vec3, vel_ned_m_s: Vec3, accel_ned_m_s2: Vec3, lat_deg: float,
                   lon_deg: float, alt_amsl_m: float, origin_set: bool,
                   health: NavHealth) -> NavState:  # fmt: skip
    """`NavState(...)` for the 400 Hz path: the same frozen object, built without the
    dataclass __init__'s per-field object.__setattr__ (≈1 µs less per cycle)."""
    s = _new(NavState)
    _S[0](s, time_us)
    _S[1](s, q_wxyz)
    _S[2](s, euler_rad)
    _S[3](s, omega_frd_rad_s)
    _S[4](s, pos_ned_m)
    _S[5](s, vel_ned_m_s)
    _S[6](s, accel_ned_m_s2)
    _S[7](s, lat_deg)
    _S[8](s, lon_deg)
    _S[9](s, alt_amsl_m)
    _S[10](s, origin_set)
    _S[11](s, health)
    return s
