"""Linearisation about hover and the paper's linear-vs-nonlinear impulse comparison (sec. 1).

Why: the paper designs its attitude control on the linearised model and checks it against
the nonlinear one with an input impulse. Here the Jacobians are taken numerically (central
differences) of the *same* derivative the simulator integrates, so the linear model is the
simulator's, not a hand-derived approximation.

Linear state (16, Euler-angle form, SI): NED position (3), NED velocity (3), ZYX Euler
angles roll, pitch, yaw (3, rad), body rates p, q, r (3, FRD rad/s), rotor speeds (4, rad/s).
Rotor speeds are states because the input is what the sim takes, the four ESC commands
(0..1, ArduCopter order): the DC-motor lag is part of the plant. The battery charge is frozen
(it changes over minutes). Hover is at `alt_m` above the ground, out of ground effect, still
air; the linearisation point is exact (all derivatives zero at x0, u0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from sim.physics import layout as L
from sim.physics.airframe import Airframe
from sim.physics.dynamics import derivative
from sim.physics.environment import EnvironmentConfig
from sim.physics.vehicle import VehicleModel

STATE_NAMES = (
    "north_m",
    "east_m",
    "down_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
    "w1_rad_s",
    "w2_rad_s",
    "w3_rad_s",
    "w4_rad_s",
)
N_LIN = len(STATE_NAMES)
CHANNELS = ("thrust", "roll", "pitch", "yaw")
PULSE_S = 0.02  # the "impulse": a 20 ms rectangular command pulse
HOVER_ALT_M = 100.0


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX (yaw, pitch, roll) Euler angles -> quaternion (w, x, y, z), body -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) -> ZYX Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def _to_full(xl: np.ndarray, template: np.ndarray) -> np.ndarray:
    x = template.copy()
    x[L.X_POS : L.X_POS + 6] = xl[0:6]
    x[L.X_QUAT : L.X_QUAT + 4] = euler_to_quat(*xl[6:9])
    x[L.X_OMEGA : L.X_OMEGA + 3] = xl[9:12]
    x[L.X_MOTOR_W : L.X_MOTOR_W + 4] = xl[12:16]
    return x


def _to_linear(x: np.ndarray) -> np.ndarray:
    xl = np.empty(N_LIN)
    xl[0:6] = x[L.X_POS : L.X_POS + 6]
    xl[6:9] = quat_to_euler(x[L.X_QUAT : L.X_QUAT + 4])
    xl[9:12] = x[L.X_OMEGA : L.X_OMEGA + 3]
    xl[12:16] = x[L.X_MOTOR_W : L.X_MOTOR_W + 4]
    return xl


def _linear_derivative(xl, u, p, template) -> np.ndarray:
    x = _to_full(xl, template)
    dx = np.empty(L.N_STATE)
    y = np.empty(L.N_OUT)
    derivative(x, np.asarray(u, dtype=np.float64), p, dx, y)
    roll, pitch, _yaw = xl[6:9]
    wp, wq, wr = xl[9:12]
    out = np.empty(N_LIN)
    out[0:6] = dx[L.X_POS : L.X_POS + 6]
    # ZYX Euler kinematics
    out[6] = wp + (wq * math.sin(roll) + wr * math.cos(roll)) * math.tan(pitch)
    out[7] = wq * math.cos(roll) - wr * math.sin(roll)
    out[8] = (wq * math.sin(roll) + wr * math.cos(roll)) / math.cos(pitch)
    out[9:12] = dx[L.X_OMEGA : L.X_OMEGA + 3]
    out[12:16] = dx[L.X_MOTOR_W : L.X_MOTOR_W + 4]
    return out


def _hover_model(airframe: Airframe, environment: EnvironmentConfig | None) -> VehicleModel:
    return VehicleModel(airframe, environment=environment, spawn_alt_m=HOVER_ALT_M)


def linearize_hover(
    airframe: Airframe, *, environment: EnvironmentConfig | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, x0, u0) of x_dot = A (x - x0) + B (u - u0) about hover (16 states, 4 inputs).

    Numerical central-difference Jacobian of the simulator's own derivative. x0 is hover at
    100 m (out of ground effect), u0 the hover ESC commands.
    """
    model = _hover_model(airframe, environment)
    p = model.params
    template = model.state_vector()
    x0 = _to_linear(template)
    u0 = np.full(4, model.hover_throttle())
    f0 = _linear_derivative(x0, u0, p, template)
    a = np.empty((N_LIN, N_LIN))
    b = np.empty((N_LIN, 4))
    for k in range(N_LIN):
        h = 1e-6 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        a[:, k] = (
            _linear_derivative(xp, u0, p, template) - _linear_derivative(xm, u0, p, template)
        ) / (2 * h)
    for k in range(4):
        h = 1e-6
        up, um = u0.copy(), u0.copy()
        up[k] += h
        um[k] -= h
        b[:, k] = (
            _linear_derivative(x0, up, p, template) - _linear_derivative(x0, um, p, template)
        ) / (2 * h)
    if np.max(np.abs(f0)) > 1e-6:
        raise RuntimeError(f"hover trim is not an equilibrium (|f0| = {np.max(np.abs(f0)):.3g})")
    return a, b, x0, u0


def channel_direction(airframe: Airframe, channel: str) -> np.ndarray:
    """Unit-peak mixer direction of a command channel in ArduCopter motor order.

    thrust: all motors; roll: +roll (right side down) speeds up the left motors; pitch:
    +pitch (nose up) speeds up the front motors; yaw: +yaw (nose right) speeds up the CCW
    motors. Built from the airframe's rotor positions and spins, so it fits "X" and "+".
    """
    pos = airframe.rotor_positions_frd_m
    if channel == "thrust":
        d = np.ones(4)
    elif channel == "roll":
        d = -pos[:, 1]
    elif channel == "pitch":
        d = pos[:, 0]
    elif channel == "yaw":
        d = airframe.spin_directions.copy()
    else:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
    d = np.where(np.abs(d) < 1e-12, 0.0, d)
    return d / np.max(np.abs(d))


@dataclass(frozen=True)
class ImpulseComparison:
    """Linear vs nonlinear response to the same command impulse about hover."""

    airframe: str
    channel: str
    amplitude: float
    pulse_s: float
    time_s: np.ndarray  # (n,)
    linear: np.ndarray  # (n, 16) state deviations from hover, STATE_NAMES order
    nonlinear: np.ndarray  # (n, 16)
    state_names: tuple[str, ...] = STATE_NAMES

    def max_abs(self, name: str) -> tuple[float, float]:
        """(linear, nonlinear) peak |deviation| of one state."""
        k = self.state_names.index(name)
        return float(np.max(np.abs(self.linear[:, k]))), float(np.max(np.abs(self.nonlinear[:, k])))

    def summary(self) -> str:
        """A small text table of peak deviations and the linear-vs-nonlinear gap."""
        lines = [
            f"{self.airframe}: {self.channel} impulse {self.amplitude:+g} for "
            f"{self.pulse_s * 1e3:g} ms, {self.time_s[-1]:g} s",
            f"{'state':<10} {'linear peak':>12} {'nonlinear peak':>15} {'max gap':>10}",
        ]
        for k, name in enumerate(self.state_names[:12]):
            gap = float(np.max(np.abs(self.linear[:, k] - self.nonlinear[:, k])))
            lin, non = self.max_abs(name)
            lines.append(f"{name:<10} {lin:>12.4g} {non:>15.4g} {gap:>10.3g}")
        return "\n".join(lines)


def impulse_response_comparison(
    airframe: Airframe,
    channel: str,
    amplitude: float,
    duration: float,
    *,
    environment: EnvironmentConfig | None = None,
    dt_s: float = 0.001,
) -> ImpulseComparison:
    """Apply a 20 ms pulse of `amplitude` (ESC command units) on `channel` about hover.

    Returns both trajectories (deviations from hover) sampled every `dt_s` for `duration` s:
    the linear one from the ZOH-discretised (A, B), the nonlinear one from `VehicleModel`.
    """
    if not (math.isfinite(amplitude) and abs(amplitude) <= 1.0):
        raise ValueError(f"amplitude must be finite and within [-1, 1], got {amplitude!r}")
    if not (math.isfinite(duration) and 0.0 < duration <= 120.0):
        raise ValueError(f"duration must be in (0, 120] s, got {duration!r}")
    direction = channel_direction(airframe, channel)
    a, b, x0, u0 = linearize_hover(airframe, environment=environment)
    n = int(round(duration / dt_s))
    n_pulse = max(1, int(round(PULSE_S / dt_s)))
    # ZOH discretisation via the augmented matrix exponential
    aug = np.zeros((N_LIN + 4, N_LIN + 4))
    aug[:N_LIN, :N_LIN] = a
    aug[:N_LIN, N_LIN:] = b
    phi = scipy.linalg.expm(aug * dt_s)
    ad, bd = phi[:N_LIN, :N_LIN], phi[:N_LIN, N_LIN:]
    du = amplitude * direction
    lin = np.zeros((n + 1, N_LIN))
    non = np.zeros((n + 1, N_LIN))
    model = _hover_model(airframe, environment)
    for k in range(n):
        u_dev = du if k < n_pulse else np.zeros(4)
        lin[k + 1] = ad @ lin[k] + bd @ u_dev
        model.advance(np.clip(u0 + u_dev, 0.0, 1.0), dt_s)
        dev = _to_linear(model.state_vector()) - x0
        dev[8] = (dev[8] + math.pi) % (2 * math.pi) - math.pi
        non[k + 1] = dev
    return ImpulseComparison(
        airframe=airframe.name,
        channel=channel,
        amplitude=float(amplitude),
        pulse_s=n_pulse * dt_s,
        time_s=np.arange(n + 1) * dt_s,
        linear=lin,
        nonlinear=non,
    )


def render_impulse_comparison(result: ImpulseComparison, path: str) -> None:
    """Write a PNG of the linear (dashed) vs nonlinear (solid) impulse response."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [
        ("attitude (deg)", (6, 7, 8), 180.0 / math.pi),
        ("body rates (deg/s)", (9, 10, 11), 180.0 / math.pi),
        ("velocity NED (m/s)", (3, 4, 5), 1.0),
        ("position NED (m)", (0, 1, 2), 1.0),
        ("rotor speed (rad/s)", (12, 13, 14, 15), 1.0),
    ]
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 2.3 * len(groups)), sharex=True)
    t = result.time_s
    for ax, (title, idx, scale) in zip(axes, groups, strict=True):
        for j, k in enumerate(idx):
            color = f"C{j}"
            name = result.state_names[k]
            ax.plot(t, result.nonlinear[:, k] * scale, color=color, label=f"{name} nonlinear")
            ax.plot(
                t, result.linear[:, k] * scale, color=color, linestyle="--", label=f"{name} linear"
            )
        ax.set_ylabel(title, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=4, loc="upper left")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(
        f"{result.airframe}: {result.channel} impulse {result.amplitude:+g} "
        f"({result.pulse_s * 1e3:g} ms) - linearised vs nonlinear about hover"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
