"""The vehicle's physical state as the rest of the sim sees it (sensors, HIL server, logs).

Frames: world NED (north, east, down) with its origin at the home position on the ground;
body FRD (forward, right, down). Quaternions are (w, x, y, z) and rotate FRD body -> NED world.
All quantities SI. This is a read-only snapshot: the integrator keeps its own flat array.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from sim.physics import layout as L

Vec3 = np.ndarray  # shape (3,), float64
Vec4 = np.ndarray  # shape (4,), float64
Quat = np.ndarray  # shape (4,), float64, (w, x, y, z)


class _PackedTruth:
    """Base of `VehicleState` holding one non-field slot, `_buf`.

    `VehicleModel` builds its snapshots as numpy views into one fresh `layout.N_VIEW` vector
    (one allocation instead of 13 copies) and keeps that vector in `_buf`, so the sensors can
    read the whole truth in one array. It is not a dataclass field: `fields()`, equality,
    `repr`, `replace()` and pickling ignore it (a replaced or unpickled state has no `_buf`
    and readers fall back to the fields). The field arrays are views into `_buf`, so an
    in-place edit of a field is seen through `_buf` too.
    """

    __slots__ = ("_buf",)


@dataclass(frozen=True, slots=True)
class VehicleState(_PackedTruth):
    """Ground truth of the vehicle at one instant (after a physics step)."""

    time_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_wxyz: Quat  # rotates FRD body -> NED world
    omega_frd_rad_s: Vec3
    accel_ned_m_s2: Vec3  # kinematic acceleration of the centre of mass
    specific_force_frd_m_s2: Vec3  # what an ideal accelerometer reads: R^T (a - g)
    motor_omega_rad_s: Vec4  # rotor speeds, ArduCopter motor order, always >= 0
    motor_current_a: Vec4
    rotor_thrust_n: Vec4
    force_frd_n: Vec3  # total external force on the body, gravity excluded
    moment_frd_nm: Vec3  # total moment about the centre of mass
    battery_voltage_v: float
    battery_current_a: float
    battery_soc: float  # state of charge, 0..1
    wind_ned_m_s: Vec3  # air velocity at the vehicle (wind, incl. turbulence)
    on_ground: bool


_new_state = object.__new__
_SETTERS = tuple(getattr(VehicleState, name).__set__ for name in VehicleState.__dataclass_fields__)
(
    _set_time,
    _set_pos,
    _set_vel,
    _set_q,
    _set_omega,
    _set_accel,
    _set_sf,
    _set_motor_w,
    _set_motor_i,
    _set_thrust,
    _set_force,
    _set_moment,
    _set_batt_v,
    _set_batt_i,
    _set_soc,
    _set_wind,
    _set_ground,
) = _SETTERS
_set_buf = _PackedTruth._buf.__set__  # type: ignore[attr-defined]
_views = operator.itemgetter(
    slice(L.V_POS, L.V_POS + 3),
    slice(L.V_VEL, L.V_VEL + 3),
    slice(L.V_QUAT, L.V_QUAT + 4),
    slice(L.V_OMEGA, L.V_OMEGA + 3),
    slice(L.V_ACCEL_NED, L.V_ACCEL_NED + 3),
    slice(L.V_SPECIFIC_FORCE, L.V_SPECIFIC_FORCE + 3),
    slice(L.V_MOTOR_W, L.V_MOTOR_W + 4),
    slice(L.V_MOTOR_I, L.V_MOTOR_I + 4),
    slice(L.V_THRUST, L.V_THRUST + 4),
    slice(L.V_FORCE_FRD, L.V_FORCE_FRD + 3),
    slice(L.V_MOMENT_FRD, L.V_MOMENT_FRD + 3),
    slice(L.V_WIND_NED, L.V_WIND_NED + 3),
)


def state_from_view_buffer(buf: np.ndarray, scalars: tuple) -> VehicleState:
    """A `VehicleState` whose arrays are views into `buf` (a fresh, caller-owned N_VIEW vector).

    Why: the snapshot is taken 400 times a second; slicing one vector and setting the frozen
    slots directly costs a third of 13 copies plus the dataclass `__init__`. `scalars` is
    (time_s, battery_voltage_v, battery_current_a, battery_soc, on_ground) as Python numbers.
    `buf` must not be refilled afterwards: the state owns it (kept as `_buf`).
    """
    pos, vel, q, omega, accel, sf, motor_w, motor_i, thrust, force, moment, wind = _views(buf)
    time_s, batt_v, batt_i, soc, on_ground = scalars
    s = _new_state(VehicleState)
    _set_time(s, time_s)
    _set_pos(s, pos)
    _set_vel(s, vel)
    _set_q(s, q)
    _set_omega(s, omega)
    _set_accel(s, accel)
    _set_sf(s, sf)
    _set_motor_w(s, motor_w)
    _set_motor_i(s, motor_i)
    _set_thrust(s, thrust)
    _set_force(s, force)
    _set_moment(s, moment)
    _set_batt_v(s, batt_v)
    _set_batt_i(s, batt_i)
    _set_soc(s, soc)
    _set_wind(s, wind)
    _set_ground(s, on_ground)
    _set_buf(s, buf)
    return s
