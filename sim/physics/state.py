"""The vehicle's physical state as the rest of the sim sees it (sensors, HIL server, logs).

Frames: world NED (north, east, down) with its origin at the home position on the ground;
body FRD (forward, right, down). Quaternions are (w, x, y, z) and rotate FRD body -> NED world.
All quantities SI. This is a read-only snapshot: the integrator keeps its own flat array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Vec3 = np.ndarray  # shape (3,), float64
Vec4 = np.ndarray  # shape (4,), float64
Quat = np.ndarray  # shape (4,), float64, (w, x, y, z)


@dataclass(frozen=True, slots=True)
class VehicleState:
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
