"""The vehicle's physical state as the rest of the sim sees it (sensors, HIL server, logs).

Frames: world NED (north, east, down) with its origin at the home position on the ground;
body FRD (forward, right, down). Quaternions are (w, x, y, z) and rotate FRD body -> NED world.
All quantities SI. This is a read-only snapshot: the integrator keeps its own flat array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.physics import layout as L

Vec3 = np.ndarray  # shape (3,), float64
Vec4 = np.ndarray  # shape (4,), float64
Quat = np.ndarray  # shape (4,), float64, (w, x, y, z)


class _PackedTruth:
    """Base of `VehicleState` holding one non-field slot, `_buf`, and building fields lazily.

    `VehicleModel` builds its snapshots on one fresh `layout.N_VIEW` vector kept in `_buf`
    (so the sensors can read the whole truth as one array) and leaves the field slots empty:
    a field is made on its first read (`__getattr__` runs only for an empty slot), as a numpy
    view into `_buf` or a Python float / bool, and stored in its slot, so later reads cost a
    plain slot read. Why: the snapshot is taken 400 times a second and most readers touch two
    or three fields, so building all 17 up front (12 array views) was most of its cost.
    `_buf` is not a dataclass field: `fields()`, equality, `repr`, `replace()` and pickling
    see only the fields (reading them fills them), so a replaced or unpickled state has no
    `_buf` and readers fall back to the fields. The array fields are views into `_buf`, so an
    in-place edit of a field is seen through `_buf` too.
    """

    __slots__ = ("_buf",)

    def __getattr__(self, name: str):
        make = _LAZY.get(name)
        if make is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = make(_get_buf(self))  # AttributeError when there is no buffer either
        _SETTER_BY_NAME[name](self, value)
        return value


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
_SETTER_BY_NAME = {
    name: getattr(VehicleState, name).__set__ for name in VehicleState.__dataclass_fields__
}
_set_buf = _PackedTruth._buf.__set__  # type: ignore[attr-defined]
_get_buf = _PackedTruth._buf.__get__  # type: ignore[attr-defined]


def _array_field(start: int, n: int):
    def make(buf: np.ndarray) -> np.ndarray:
        return buf[start : start + n]

    return make


def _float_field(index: int):
    def make(buf: np.ndarray) -> float:
        return float(buf[index])

    return make


_LAZY = {
    "time_s": _float_field(L.V_TIME),
    "pos_ned_m": _array_field(L.V_POS, 3),
    "vel_ned_m_s": _array_field(L.V_VEL, 3),
    "q_wxyz": _array_field(L.V_QUAT, 4),
    "omega_frd_rad_s": _array_field(L.V_OMEGA, 3),
    "accel_ned_m_s2": _array_field(L.V_ACCEL_NED, 3),
    "specific_force_frd_m_s2": _array_field(L.V_SPECIFIC_FORCE, 3),
    "motor_omega_rad_s": _array_field(L.V_MOTOR_W, 4),
    "motor_current_a": _array_field(L.V_MOTOR_I, 4),
    "rotor_thrust_n": _array_field(L.V_THRUST, 4),
    "force_frd_n": _array_field(L.V_FORCE_FRD, 3),
    "moment_frd_nm": _array_field(L.V_MOMENT_FRD, 3),
    "battery_voltage_v": _float_field(L.V_BATT_V),
    "battery_current_a": _float_field(L.V_BATT_I),
    "battery_soc": _float_field(L.V_BATT_SOC),
    "wind_ned_m_s": _array_field(L.V_WIND_NED, 3),
    "on_ground": lambda buf: bool(buf[L.V_ON_GROUND] > 0.5),
}
assert _LAZY.keys() == VehicleState.__dataclass_fields__.keys()


def state_from_view_buffer(buf: np.ndarray) -> VehicleState:
    """A `VehicleState` backed by `buf` (a fresh, caller-owned N_VIEW vector in the V_* layout).

    The fields are built from `buf` on first read (see `_PackedTruth`): arrays as views into
    it, scalars as Python numbers. `buf` must not be refilled afterwards: the state owns it.
    """
    s = _new_state(VehicleState)
    _set_buf(s, buf)
    return s
