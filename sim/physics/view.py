"""VehicleView: a reusable, live read-out of the vehicle for the lockstep hot path.

Why: a `VehicleState` snapshot costs 13 array copies and a dataclass per step; in lockstep
the sim needs the same numbers ~400 times a second. A view owns one float64 vector laid out
as `layout.V_*` (`N_VIEW` long) and exposes numpy *views* into it under `VehicleState`'s
field names, so sensors and message encoders that read a `VehicleState` read a view
unchanged. `VehicleModel.advance_fast(cmd, dt, out=view.buf)` refills the vector in place.

Live means live: the arrays change at the next refill. Code that keeps a state across steps
(e.g. a GPS latency buffer) must copy what it keeps, or keep `view.snapshot()`.
Units SI; world NED, body FRD, quaternion (w, x, y, z) rotating FRD body -> NED world.
"""

from __future__ import annotations

import numpy as np

from sim.physics import layout as L
from sim.physics.state import VehicleState, state_from_view_buffer


class VehicleView:
    """Named, read-only numpy views into one `N_VIEW` vector (`buf`) refilled in place."""

    __slots__ = (
        "accel_ned_m_s2",
        "buf",
        "force_frd_n",
        "moment_frd_nm",
        "motor_current_a",
        "motor_omega_rad_s",
        "omega_frd_rad_s",
        "pos_ned_m",
        "q_wxyz",
        "rotor_thrust_n",
        "specific_force_frd_m_s2",
        "vel_ned_m_s",
        "wind_ned_m_s",
    )

    def __init__(self, buf: np.ndarray | None = None) -> None:
        if buf is None:
            buf = np.zeros(L.N_VIEW)
        if (
            not isinstance(buf, np.ndarray)
            or buf.dtype != np.float64
            or buf.shape != (L.N_VIEW,)
            or not buf.flags.c_contiguous
        ):
            raise ValueError(f"buf must be a C-contiguous float64 array of shape ({L.N_VIEW},)")
        self.buf = buf
        self.pos_ned_m = self._ro(L.V_POS, 3)
        self.vel_ned_m_s = self._ro(L.V_VEL, 3)
        self.q_wxyz = self._ro(L.V_QUAT, 4)
        self.omega_frd_rad_s = self._ro(L.V_OMEGA, 3)
        self.accel_ned_m_s2 = self._ro(L.V_ACCEL_NED, 3)
        self.specific_force_frd_m_s2 = self._ro(L.V_SPECIFIC_FORCE, 3)
        self.motor_omega_rad_s = self._ro(L.V_MOTOR_W, 4)
        self.motor_current_a = self._ro(L.V_MOTOR_I, 4)
        self.rotor_thrust_n = self._ro(L.V_THRUST, 4)
        self.force_frd_n = self._ro(L.V_FORCE_FRD, 3)
        self.moment_frd_nm = self._ro(L.V_MOMENT_FRD, 3)
        self.wind_ned_m_s = self._ro(L.V_WIND_NED, 3)

    def _ro(self, start: int, n: int) -> np.ndarray:
        view = self.buf[start : start + n]
        view.flags.writeable = False
        return view

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.buf[L.V_TIME])

    @property
    def battery_voltage_v(self) -> float:
        """Battery terminal voltage, V."""
        return float(self.buf[L.V_BATT_V])

    @property
    def battery_current_a(self) -> float:
        """Battery current, A."""
        return float(self.buf[L.V_BATT_I])

    @property
    def battery_soc(self) -> float:
        """Battery state of charge, 0..1."""
        return float(self.buf[L.V_BATT_SOC])

    @property
    def on_ground(self) -> bool:
        """True while resting on / sliding along the ground."""
        return bool(self.buf[L.V_ON_GROUND] > 0.5)

    def snapshot(self) -> VehicleState:
        """A `VehicleState` with copies of the current numbers (equal to `VehicleModel.state()`)."""
        return state_from_view_buffer(self.buf.copy())
