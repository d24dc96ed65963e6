"""VehicleModel: the stateful wrapper the sim process drives (HIL server, CLI, tests).

Holds the model memory (`layout.M_*`: state vector, held command, parameter vector and RK4
scratch in one array) and the seeded random generator; each `advance()` integrates
ceil(duration * rate) equal RK4 sub-steps in one numba call (`dynamics.advance_mem`) with the
motor command held (command check, clipping, sub-steps and the read-out all inside that call),
then returns a `VehicleState` backed by one fresh view vector whose fields are built on first
read. No I/O and no clock: time is the integrated simulation time. Same seed + same inputs ->
bit-identical trajectory.

Noise: the kernel's standard-normal draws (Dryden turbulence, vortex-ring fluctuation, one
row of `layout.N_NOISE` per sub-step) are taken from the seeded generator in blocks of
`NOISE_BLOCK_ROWS` rows and consumed in order (the kernel keeps the next row in the memory's
header and asks for a refill when the block runs short), so a run is a pure function of the
seed and the inputs whatever mix of `advance`/`advance_fast` calls drives it. A refused
(non-finite) command draws nothing.

The lockstep hot path is `advance_fast(cmd, duration_s, out=view.buf)`: the same numba call
filling a preallocated `VehicleView` vector (no per-call array allocations). It is bit for
bit the trajectory and numbers of `advance()` + `state()`. Both call the kernels' compiled
wrappers directly (`sim.physics.entry`), skipping the dispatcher's per-call type resolution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim.physics import layout as L
from sim.physics.airframe import RHO_SEA_LEVEL_KG_M3, Airframe
from sim.physics.dynamics import ADVANCE_NEED_NOISE, ADVANCE_OK, advance_mem, view_mem
from sim.physics.entry import entry_point
from sim.physics.environment import EnvironmentConfig, WindConfig
from sim.physics.params import build_params, set_disturbance_params, set_wind_params
from sim.physics.state import VehicleState, state_from_view_buffer
from sim.physics.view import VehicleView

MAX_SUBSTEPS_PER_CALL = 10_000_000
RK4_STABLE_LAMBDA_DT = 2.5  # RK4's real-axis stability limit is 2.785
NOISE_BLOCK_ROWS = 512  # sub-steps of kernel noise drawn per generator call (7 normals each)
# the kernels' compiled wrappers, called without the dispatcher's type resolution (see
# sim.physics.entry): every array passed is the model's own or a validated view buffer
_advance_mem = entry_point(advance_mem)
_view_mem = entry_point(view_mem)


class VehicleModel:
    """A simulated quadcopter: rigid body, DC motors, battery, rotor aero, ground, wind.

    `motor_cmd_norm` is the ESC command per motor, 0..1, in ArduCopter motor order (values
    outside are clipped, like an ESC's input range). `rig_axis` ("roll", "pitch", "yaw")
    pins the CG and frees exactly one body rotation axis: the paper's one-axis test rig.
    """

    def __init__(
        self,
        airframe: Airframe,
        *,
        environment: EnvironmentConfig | None = None,
        wind: WindConfig | None = None,
        seed: int = 0,
        spawn_alt_m: float = 0.0,
        physics_rate_hz: float = 1000.0,
        rig_axis: str | None = None,
    ) -> None:
        if not isinstance(airframe, Airframe):
            raise TypeError(f"airframe must be an Airframe, got {type(airframe).__name__}")
        if not (isinstance(physics_rate_hz, int | float) and math.isfinite(physics_rate_hz)):
            raise ValueError(f"physics_rate_hz must be a finite number, got {physics_rate_hz!r}")
        if not 10.0 <= physics_rate_hz <= 100_000.0:
            raise ValueError(f"physics_rate_hz must be in [10, 100000], got {physics_rate_hz}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self._airframe = airframe
        self._environment = environment if environment is not None else EnvironmentConfig()
        self._wind = wind if wind is not None else WindConfig()
        self._seed = int(seed)
        self._rate_hz = float(physics_rate_hz)
        self._rig_axis = rig_axis
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        # the model memory (layout.M_*): state, held command, parameters, scratch and the call
        # header in one array, so a step is one numba call with few arguments
        self._mem = np.zeros((L.M_ROWS, L.M_COLS))
        self._hdr = self._mem[L.M_HDR]
        self._x = self._mem[L.M_X, : L.N_STATE]
        self._cmd = self._mem[L.M_U, :4]
        self._p = self._mem[L.M_P, : L.N_PARAM]
        self._p[:] = build_params(
            airframe,
            self._environment,
            self._wind,
            physics_rate_hz=self._rate_hz,
            rig_axis=rig_axis,
        )
        self._rng = np.random.default_rng(self._seed)
        self._stiffness_error = self._check_stiffness()
        self._noise_block = np.zeros((NOISE_BLOCK_ROWS, L.N_NOISE))
        self._fast_duration_s: float | None = None
        self._fast_n = 0
        self._fast_dt_s = 0.0
        self._fresh_noise = False  # more sub-steps per call than the block holds
        self._fast_out: np.ndarray | None = None
        self._no_view = np.zeros(0)
        self.reset(spawn_alt_m)

    # ---- properties ---------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self._x[L.X_TIME])

    @property
    def airframe(self) -> Airframe:
        """The airframe this model flies."""
        return self._airframe

    @property
    def environment(self) -> EnvironmentConfig:
        """The environment settings."""
        return self._environment

    @property
    def wind(self) -> WindConfig:
        """The current wind settings."""
        return self._wind

    @property
    def physics_rate_hz(self) -> float:
        """Maximum physics sub-step rate; `advance` uses equal steps at or above it, Hz."""
        return self._rate_hz

    @property
    def params(self) -> np.ndarray:
        """A copy of the kernel parameter vector (see `sim.physics.layout`)."""
        return self._p.copy()

    def state_vector(self) -> np.ndarray:
        """A copy of the kernel state vector (see `sim.physics.layout`)."""
        return self._x.copy()

    def _check_stiffness(self) -> str | None:
        """Why RK4 at this rate would be unstable for this airframe's motors, or None."""
        af = self._airframe
        mot = af.motor
        rho_ratio = self._environment.density_at_home_kg_m3() / RHO_SEA_LEVEL_KG_M3
        w_max = af.rotor.omega_max_rad_s
        if mot.model == "first_order":
            lam = 1.0 / min(mot.tau_up_s, mot.tau_down_s)
        else:
            damping = 2.0 * af.rotor.torque_coeff_nm_s2 * rho_ratio * w_max
            damping += mot.ke_v_s_rad**2 / mot.resistance_ohm + mot.friction_nm_s_rad
            lam = damping / af.rotor.inertia_kg_m2
            if mot.inductance_h > 0.0:
                lam = max(lam, mot.resistance_ohm / mot.inductance_h)
        if lam / self._rate_hz > RK4_STABLE_LAMBDA_DT:
            need = lam / RK4_STABLE_LAMBDA_DT
            return (
                f"airframe {af.name!r}: motor dynamics too stiff for RK4 at "
                f"{self._rate_hz:g} Hz (fastest pole {lam:.3g} 1/s needs >= {need:.3g} Hz)"
            )
        return None

    # ---- stepping -----------------------------------------------------------------------
    def advance(self, motor_cmd_norm: Sequence[float], duration_s: float) -> VehicleState:
        """Integrate `duration_s` with the command held; ceil(duration * rate) RK4 sub-steps.

        Raises ValueError for bad input, or when the airframe's motor dynamics are too stiff
        for the physics rate (e.g. the forced `kisilowski2020_literal` preset).
        """
        if self._stiffness_error is not None:
            raise ValueError(self._stiffness_error)
        if duration_s != self._fast_duration_s or type(duration_s) is not float:
            self._prepare_duration(duration_s)
        buf = np.empty(L.N_VIEW)
        noise = self._noise_for(motor_cmd_norm) if self._fresh_noise else self._noise_block
        try:
            c0, c1, c2, c3 = motor_cmd_norm  # type: ignore[misc]
            status = _advance_mem(self._mem, noise, buf, c0, c1, c2, c3)
        except (TypeError, ValueError):
            status = self._advance_checked(motor_cmd_norm, noise, buf)
        if status != ADVANCE_OK:
            self._advance_again(status, motor_cmd_norm, noise, buf)
        return state_from_view_buffer(buf)

    def advance_fast(
        self,
        motor_cmd_norm: np.ndarray | Sequence[float],
        duration_s: float,
        out: np.ndarray | None = None,
    ) -> None:
        """`advance()` without the snapshot: integrate in place, optionally fill a view vector.

        Same sub-steps, noise draws and arithmetic as `advance()`, so the trajectory is bit
        identical. `out`: a C-contiguous float64 vector of `layout.N_VIEW` (e.g. a
        `VehicleView.buf`) refilled with the post-step numbers `state()` would return.
        Fastest with the same `duration_s` and `out` every call (both are checked once and
        cached); the command is any 4 numbers (tuple, list or array). Raises ValueError for
        bad input, like `advance()`.
        """
        if self._stiffness_error is not None:
            raise ValueError(self._stiffness_error)
        if duration_s != self._fast_duration_s or type(duration_s) is not float:
            self._prepare_duration(duration_s)
        if out is None:
            out = self._no_view
        elif out is not self._fast_out:
            self._check_view_buffer(out)
            self._fast_out = out
        noise = self._noise_for(motor_cmd_norm) if self._fresh_noise else self._noise_block
        try:
            c0, c1, c2, c3 = motor_cmd_norm  # type: ignore[misc]
            status = _advance_mem(self._mem, noise, out, c0, c1, c2, c3)
        except (TypeError, ValueError):
            status = self._advance_checked(motor_cmd_norm, noise, out)
        if status != ADVANCE_OK:
            self._advance_again(status, motor_cmd_norm, noise, out)

    def kernel_arrays(self, duration_s: float) -> tuple[np.ndarray, np.ndarray, int, float] | None:
        """(memory, noise block, sub-steps, sub-step s) for running `dynamics.advance_mem`
        inside another kernel (`sim.lockstep_kernel`) with steps of `duration_s`.

        Prepares the memory's header for that duration, as the first `advance_fast` would.
        None when such a step cannot go that way: the airframe is too stiff for the rate, or
        one step takes more sub-steps than the noise block holds. The caller refills the
        block the way `advance_fast` does (`advance_fast` itself, when the kernel says so).
        """
        if self._stiffness_error is not None:
            return None
        self._prepare_duration(duration_s)
        if self._fresh_noise:
            return None
        return self._mem, self._noise_block, self._fast_n, self._fast_dt_s

    def refill_noise(self) -> None:
        """Draw the next noise block (what `advance_fast` does when the kernel asks for it);
        only when `dynamics.advance_mem` returned ADVANCE_NEED_NOISE, or the stream changes."""
        self._rng.standard_normal(out=self._noise_block)
        self._hdr[L.M_ROW] = 0.0

    def _advance_checked(self, motor_cmd_norm: object, noise: np.ndarray, out: np.ndarray) -> int:
        """The kernel call for a command that is not 4 plain numbers (raises if it is bad)."""
        c0, c1, c2, c3 = self._check_cmd(motor_cmd_norm).tolist()  # type: ignore[arg-type]
        return _advance_mem(self._mem, noise, out, c0, c1, c2, c3)

    def _advance_again(
        self, status: int, motor_cmd_norm: object, noise: np.ndarray, out: np.ndarray
    ) -> None:
        """After a kernel call that did not step: refill the noise block and retry with the
        command it already loaded (clipped), or refuse the command."""
        if status == ADVANCE_NEED_NOISE:
            self.refill_noise()
            c0, c1, c2, c3 = self._cmd.tolist()
            if _advance_mem(self._mem, noise, out, c0, c1, c2, c3) == ADVANCE_OK:
                return
        self._check_cmd(motor_cmd_norm)  # type: ignore[arg-type]  # raises with the message
        raise ValueError(f"motor_cmd_norm must be finite, got {motor_cmd_norm!r}")

    def _noise_for(self, motor_cmd_norm: object) -> np.ndarray:
        """Fresh normals for a call longer than the noise block (command checked first, so a
        refused command draws nothing)."""
        self._check_cmd(motor_cmd_norm)  # type: ignore[arg-type]
        return self._rng.standard_normal((self._fast_n, L.N_NOISE))

    def outputs_into(self, out: np.ndarray) -> None:
        """Fill `out` (C-contiguous float64, `layout.N_VIEW`) with the current state's numbers.

        The in-place counterpart of `state()`: same values bit for bit, no allocations.
        """
        if out is not self._fast_out:
            self._check_view_buffer(out)
        _view_mem(self._mem, out)

    def view(self) -> VehicleView:
        """A new `VehicleView` holding the current numbers; refill it with
        `advance_fast(cmd, dt, out=view.buf)` (the arrays are live views into `view.buf`)."""
        v = VehicleView()
        self.outputs_into(v.buf)
        return v

    def _prepare_duration(self, duration_s: float) -> None:
        """Validate a fast-path duration and size the reusable noise buffer for it."""
        if not (isinstance(duration_s, int | float | np.floating) and math.isfinite(duration_s)):
            raise ValueError(f"duration_s must be a finite number, got {duration_s!r}")
        if duration_s < 0.0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        n = math.ceil(duration_s * self._rate_hz - 1e-9)
        if n > MAX_SUBSTEPS_PER_CALL:
            raise ValueError(f"duration_s {duration_s} is too long for one call")
        self._fast_n = n
        self._fast_dt_s = duration_s / n if n > 0 else 0.0
        self._fast_duration_s = duration_s if type(duration_s) is float else None
        self._fresh_noise = n > NOISE_BLOCK_ROWS
        self._hdr[L.M_N_STEPS] = n
        self._hdr[L.M_DT] = self._fast_dt_s
        self._hdr[L.M_FRESH] = 1.0 if self._fresh_noise else 0.0

    @staticmethod
    def _check_view_buffer(out: object) -> None:
        if (
            not isinstance(out, np.ndarray)
            or out.dtype != np.float64
            or out.shape != (L.N_VIEW,)
            or not out.flags.c_contiguous
            or not out.flags.writeable
        ):
            raise ValueError(
                f"out must be a writeable C-contiguous float64 array of shape ({L.N_VIEW},)"
            )

    def state(self) -> VehicleState:
        """Snapshot of the current state (with forces, currents and thrusts evaluated now)."""
        buf = np.empty(L.N_VIEW)
        _view_mem(self._mem, buf)
        return state_from_view_buffer(buf)

    # ---- run-time inputs ----------------------------------------------------------------
    def set_disturbance(self, force_frd_n: Sequence[float], torque_frd_nm: Sequence[float]) -> None:
        """Set the paper's disturbance vector W: a body-frame force (N) and torque (N m)."""
        set_disturbance_params(self._p, force_frd_n, torque_frd_nm)
        self._force = self._p[L.P_DIST_F : L.P_DIST_F + 3].copy()
        self._torque = self._p[L.P_DIST_M : L.P_DIST_M + 3].copy()

    def set_wind(self, wind: WindConfig) -> None:
        """Replace the wind settings (turbulence filter states carry on)."""
        if not isinstance(wind, WindConfig):
            raise TypeError(f"wind must be a WindConfig, got {type(wind).__name__}")
        set_wind_params(self._p, wind)
        self._wind = wind

    def reset(
        self, spawn_alt_m: float = 0.0, *, motor_omega_rad_s: Sequence[float] | None = None
    ) -> None:
        """Restart at time 0, level, heading north, `spawn_alt_m` above the ground (m).

        On the ground the rotors are stopped; in the air they start at the hover speed
        (trimmed) unless `motor_omega_rad_s` gives the four speeds. The battery is full and
        the random generator is re-seeded, so a reset run repeats bit for bit.
        """
        if not (isinstance(spawn_alt_m, int | float) and math.isfinite(spawn_alt_m)):
            raise ValueError(f"spawn_alt_m must be a finite number, got {spawn_alt_m!r}")
        if spawn_alt_m < 0.0:
            raise ValueError(
                f"spawn_alt_m must be >= 0 (NED z = 0 is the ground), got {spawn_alt_m}"
            )
        x = np.zeros(L.N_STATE)
        x[L.X_POS + 2] = -float(spawn_alt_m)
        x[L.X_QUAT] = 1.0
        if motor_omega_rad_s is not None:
            w = np.asarray(motor_omega_rad_s, dtype=np.float64)
            if w.shape != (4,) or not np.all(np.isfinite(w)) or np.any(w < 0.0):
                raise ValueError("motor_omega_rad_s must be 4 finite speeds >= 0")
        elif spawn_alt_m > 0.0 and self._rig_axis is None:
            w = np.full(4, self.hover_rotor_speed_rad_s())
        else:
            w = np.zeros(4)
        x[L.X_MOTOR_W : L.X_MOTOR_W + 4] = w
        if self._airframe.motor.inductance_h > 0.0:
            x[L.X_MOTOR_I : L.X_MOTOR_I + 4] = [self._steady_current_a(wi) for wi in w]
        x[L.X_CONTACT] = 1.0 if (spawn_alt_m == 0.0 and self._environment.ground) else 0.0
        self._p[L.P_RIG_POS : L.P_RIG_POS + 3] = x[L.X_POS : L.X_POS + 3]
        self._x[:] = x
        self._cmd[:] = 0.0
        self._rng = np.random.default_rng(self._seed)
        self._hdr[L.M_ROW] = NOISE_BLOCK_ROWS  # block used up: the first step draws a new one

    # ---- trims --------------------------------------------------------------------------
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed with 4 T = m g out of ground effect in still air at home density."""
        af = self._airframe
        rho_ratio = self._environment.density_at_home_kg_m3() / RHO_SEA_LEVEL_KG_M3
        g = self._environment.gravity_m_s2
        return math.sqrt(af.mass_kg * g / (4.0 * af.rotor.thrust_coeff_n_s2 * rho_ratio))

    def hover_throttle(self) -> float:
        """ESC command (0..1, all four motors) that hovers at full battery, still air."""
        w = self.hover_rotor_speed_rad_s()
        return float(self.throttle_for_rotor_speeds([w, w, w, w])[0])

    def throttle_for_rotor_speeds(self, omega_rad_s: Sequence[float]) -> np.ndarray:
        """ESC commands holding the four rotors at these speeds in steady state (full battery).

        Hover aerodynamics (Q = d w^2) and the battery sag of the whole load are included.
        Commands above 1 mean the speed is out of reach.
        """
        w = np.asarray(omega_rad_s, dtype=np.float64)
        if w.shape != (4,) or not np.all(np.isfinite(w)) or np.any(w < 0.0):
            raise ValueError("omega_rad_s must be 4 finite speeds >= 0")
        af = self._airframe
        mot = af.motor
        bat = af.battery
        if mot.model == "first_order":
            return w / af.rotor.omega_max_rad_s
        currents = np.array([self._steady_current_a(wi) for wi in w])
        v_motor = mot.resistance_ohm * currents + mot.ke_v_s_rad * w
        c0 = bat.full_voltage_v - bat.internal_resistance_ohm * bat.avionics_current_a
        disc = c0 * c0 - 4.0 * bat.internal_resistance_ohm * float(np.sum(currents * v_motor))
        if disc < 0.0:
            return np.full(4, np.inf)
        v_batt = 0.5 * (c0 + math.sqrt(disc))
        return v_motor / v_batt

    def _steady_current_a(self, omega: float) -> float:
        af = self._airframe
        rho_ratio = self._environment.density_at_home_kg_m3() / RHO_SEA_LEVEL_KG_M3
        q = af.rotor.torque_coeff_nm_s2 * omega * omega * rho_ratio
        q += af.motor.friction_nm_s_rad * omega
        return q / af.motor.ke_v_s_rad

    # ---- input checks -------------------------------------------------------------------
    @staticmethod
    def _check_cmd(motor_cmd_norm: Sequence[float]) -> np.ndarray:
        try:
            cmd = np.array(motor_cmd_norm, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"motor_cmd_norm must be 4 numbers, got {motor_cmd_norm!r}") from exc
        if cmd.shape != (4,):
            raise ValueError(f"motor_cmd_norm must be 4 numbers, got shape {cmd.shape}")
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"motor_cmd_norm must be finite, got {cmd.tolist()}")
        return np.clip(cmd, 0.0, 1.0)
