"""A tiny point-mass stand-in for `sim.physics.VehicleModel`, for protocol tests only.

Thrust = 4 x cmd x `max_thrust_n` straight up, gravity, ground at z = 0. Exact for constant
input (closed-form integration per call), so tests can assert kinematics.
"""

from __future__ import annotations

import numpy as np

from sim.physics.state import VehicleState

G = 9.80665


class StandInModel:
    def __init__(self, spawn_alt_m: float = 0.0, mass_kg: float = 1.0, max_thrust_n: float = 5.0):
        self.mass_kg = mass_kg
        self.max_thrust_n = max_thrust_n
        self.disturbance = (np.zeros(3), np.zeros(3))
        self.advance_calls: list[tuple[tuple[float, ...], float]] = []
        self.reset(spawn_alt_m)

    def reset(self, spawn_alt_m: float = 0.0, *, motor_omega_rad_s=None) -> None:
        self.time_s = 0.0
        self.z_m = -spawn_alt_m
        self.vz_m_s = 0.0
        self.cmd = (0.0, 0.0, 0.0, 0.0)

    def hover_throttle(self) -> float:
        return self.mass_kg * G / (4 * self.max_thrust_n)

    def set_disturbance(self, force_frd_n, torque_frd_nm) -> None:
        self.disturbance = (np.asarray(force_frd_n, float), np.asarray(torque_frd_nm, float))

    def advance(self, motor_cmd_norm, duration_s: float) -> VehicleState:
        self.advance_calls.append((tuple(motor_cmd_norm), duration_s))
        self.cmd = tuple(float(c) for c in motor_cmd_norm)
        thrust = self.max_thrust_n * sum(self.cmd)
        a = G - (thrust - self.disturbance[0][2]) / self.mass_kg
        self.z_m += self.vz_m_s * duration_s + 0.5 * a * duration_s**2
        self.vz_m_s += a * duration_s
        if self.z_m >= 0.0:
            self.z_m, self.vz_m_s = 0.0, 0.0
        self.time_s += duration_s
        return self.state()

    def state(self) -> VehicleState:
        thrust = self.max_thrust_n * sum(self.cmd)
        on_ground = self.z_m >= 0.0
        sf_z = -G if on_ground else -thrust / self.mass_kg
        return VehicleState(
            time_s=self.time_s,
            pos_ned_m=np.array([0.0, 0.0, self.z_m]),
            vel_ned_m_s=np.array([0.0, 0.0, self.vz_m_s]),
            q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            omega_frd_rad_s=np.zeros(3),
            accel_ned_m_s2=np.zeros(3),
            specific_force_frd_m_s2=np.array([0.0, 0.0, sf_z]),
            motor_omega_rad_s=np.array(self.cmd) * 800.0,
            motor_current_a=np.array(self.cmd) * 10.0,
            rotor_thrust_n=np.array(self.cmd) * self.max_thrust_n,
            force_frd_n=np.array([0.0, 0.0, -thrust]),
            moment_frd_nm=np.zeros(3),
            battery_voltage_v=16.8,
            battery_current_a=sum(self.cmd) * 10.0,
            battery_soc=1.0,
            wind_ned_m_s=np.zeros(3),
            on_ground=on_ground,
        )
