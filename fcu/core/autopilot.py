"""The autopilot core: one `step` per HIL_SENSOR, commands from protocol handlers.

Pure: no sockets, no clock (time is `SensorFrame.time_us`), no global RNG; the only I/O is the
parameter store's own persistence. Per step: estimator -> failsafes -> flight mode (position /
altitude controllers) -> attitude -> rate -> mixer -> motor shaping -> land detector.
The numeric hot path runs in numba kernels over the controllers' float64 state arrays: one call
for the estimator (`estimator_step`), one for the xy + z controllers of a position-controlled
mode (`position_stage`), and one for attitude -> rate -> mixer -> motors -> land detector ->
hover learning (`output_stage`); the classes stay the API. Each kernel's arrays are views into
one buffer and it is called through its compiled entry point (`kernel_entry`): per-argument
dispatch and array unboxing were most of a call's cost. Slow checks run on a sim-time
schedule where ArduCopter runs them slower than the loop: battery failsafe 10 Hz (its charge
count still follows every current sample), fence 25 Hz, disarmed home 1 Hz; the GCS and RC
timeouts are compared every cycle and called only when they can fire. The per-cycle records
(NavState, Setpoints, MotorOutputs) are built positionally (frozen_build).
Commands never raise: bad input returns DENIED/FAILED before reaching a controller.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from fcu.core.arming import ArmingInputs, arm_failures, prearm_failures
from fcu.core.commands import CommandResult, PilotInput, Severity
from fcu.core.config import FcuConfig
from fcu.core.control.altitude import AltitudeController, _build_altitude_status
from fcu.core.control.attitude import ERR as ATT_ERR
from fcu.core.control.attitude import Q_SP as ATT_Q_SP
from fcu.core.control.attitude import RATE_SP as ATT_RATE_SP
from fcu.core.control.attitude import AttitudeController, _build_attitude_status
from fcu.core.control.mixer import LIM_HI as MIX_LIM_HI
from fcu.core.control.mixer import LIM_LO as MIX_LIM_LO
from fcu.core.control.mixer import LIM_RP as MIX_LIM_RP
from fcu.core.control.mixer import LIM_YAW as MIX_LIM_YAW
from fcu.core.control.mixer import THRUST as MIX_THRUST
from fcu.core.control.mixer import Mixer
from fcu.core.control.motor_output import SPOOL as MOT_SPOOL
from fcu.core.control.motor_output import MotorOutput, SpoolState
from fcu.core.control.output_stage import O_ATT as IN_ATT
from fcu.core.control.output_stage import O_LAND as IN_LAND
from fcu.core.control.output_stage import O_MIX as IN_MIX
from fcu.core.control.output_stage import O_MOT as IN_MOT
from fcu.core.control.output_stage import O_PITCH as IN_PITCH
from fcu.core.control.output_stage import O_ROLL as IN_ROLL
from fcu.core.control.output_stage import O_YAW as IN_YAW
from fcu.core.control.output_stage import output_stage, pack_inner_state
from fcu.core.control.pid import PID_STATUS_INDEX, pid_status_from
from fcu.core.control.position import PositionController, _build_position_status
from fcu.core.control.position_stage import O_ACC as PS_ACC
from fcu.core.control.position_stage import O_VE as PS_VE
from fcu.core.control.position_stage import O_VEL as PS_VEL
from fcu.core.control.position_stage import O_VN as PS_VN
from fcu.core.control.position_stage import POSITION_STATE_SIZE
from fcu.core.control.rate import RateController, _build_rate_status
from fcu.core.estimator.attitude import BIAS as ATT_BIAS
from fcu.core.estimator.estimator import O_ATT as EST_ATT
from fcu.core.estimator.estimator import O_PF as EST_PF
from fcu.core.estimator.estimator import Estimator
from fcu.core.estimator.geodesy import lla_to_ne_m
from fcu.core.estimator.position import AXIS_SIZE
from fcu.core.estimator.position import B as POS_B
from fcu.core.failsafe import (
    BatteryMonitor,
    FailsafeAction,
    FailsafeEvent,
    GcsFailsafe,
    RcFailsafe,
)
from fcu.core.fence import (
    FenceAction,
    FenceLimits,
    FenceMonitor,
    FenceType,
    FenceZones,
    zones_from_plan,
)
from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import Quat, Vec3
from fcu.core.kernel_entry import entry_point
from fcu.core.land_detector import LANDED as LAND_LANDED
from fcu.core.land_detector import LandDetector
from fcu.core.mission import MissionItem, MissionResult, MissionType, Plan, PlanStore
from fcu.core.modes import MODE_CLASSES, CopterMode, FlightMode, ModeContext, Setpoints
from fcu.core.modes.auto import AutoMode, MissionState
from fcu.core.modes.guided import GuidedMode, GuidedSubmode
from fcu.core.modes.rtl import RtlMode, RtlPhase
from fcu.core.params import ParameterStore
from fcu.core.rally import rally_points_ned
from fcu.core.sensors import SensorFrame
from fcu.core.status import (
    BatteryState,
    GpsState,
    HomePosition,
    LandedState,
    MavState,
    MotorOutputs,
    VehicleStatus,
)

DEFAULT_DT_S = 1.0 / 400.0
MIN_DT_S = 0.0005
MAX_DT_S = 0.02
HOME_MAX_DIST_FROM_ORIGIN_M = 50_000.0  # ArduPilot's EKF_ORIGIN_MAX_DIST_M (far_from_EKF_origin)
STATUSTEXT_QUEUE = 64
FENCE_CHECK_PERIOD_US = 40_000  # 25 Hz, as ArduCopter's fence_check
BATTERY_CHECK_PERIOD_US = 100_000  # 10 Hz, as ArduCopter's AP_BattMonitor::read (failsafes)
FENCE_GIVE_UP_DISTANCE_M = 100.0
REACHED_QUEUE = 64
HOME_UPDATE_PERIOD_US = 1_000_000  # disarmed home follows the EKF at 1 Hz ...
HOME_UPDATE_MIN_MOVE_M = 0.5  # ... when the vehicle moved this far (no HOME_POSITION spam)
_build_motor_outputs = positional_builder(MotorOutputs)
_output_stage = entry_point(output_stage)  # the compiled kernel, without the dispatcher
_SPOOL_NAMES = tuple(SpoolState(i).name for i in range(len(SpoolState)))


def _index(*parts: object) -> np.ndarray:
    """Buffer indices for `numpy.take`: ints and (offset, indices) pairs, flattened in order."""
    out: list[int] = []
    for part in parts:
        if isinstance(part, int):
            out.append(part)
        else:
            offset, indices = part  # type: ignore[misc]
            out.extend(offset + i for i in indices)
    return np.array(out, dtype=np.intp)


# What internals() reads from each kernel buffer, gathered in one `take`: the inner loop's
# attitude q_sp, error, rate_sp (0..9), the roll, pitch, yaw PIDs (10, 19, 28), the mixer's
# thrusts and limit flags (37..44), the spool state (45) and landed (46) ...
_INNER_SNAPSHOT = _index(
    (IN_ATT, range(ATT_Q_SP, ATT_Q_SP + 4)), (IN_ATT, range(ATT_ERR, ATT_ERR + 3)),
    (IN_ATT, range(ATT_RATE_SP, ATT_RATE_SP + 3)), (IN_ROLL, PID_STATUS_INDEX),
    (IN_PITCH, PID_STATUS_INDEX), (IN_YAW, PID_STATUS_INDEX),
    (IN_MIX, range(MIX_THRUST, MIX_THRUST + 4)),
    (IN_MIX, (MIX_LIM_RP, MIX_LIM_YAW, MIX_LIM_LO, MIX_LIM_HI)), IN_MOT + MOT_SPOOL,
    IN_LAND + LAND_LANDED,
)  # fmt: skip
# ... the z velocity and acceleration PIDs, the N and E velocity PIDs (9 numbers each) ...
_POSITION_SNAPSHOT = _index((PS_VEL, PID_STATUS_INDEX), (PS_ACC, PID_STATUS_INDEX),
                            (PS_VN, PID_STATUS_INDEX), (PS_VE, PID_STATUS_INDEX))  # fmt: skip
# ... and the estimator's gyro bias (FRD) and accelerometer bias (N, E, D).
_ESTIMATOR_SNAPSHOT = _index(
    (EST_ATT, range(ATT_BIAS, ATT_BIAS + 3)),
    (EST_PF, (POS_B, AXIS_SIZE + POS_B, 2 * AXIS_SIZE + POS_B)),
)  # fmt: skip


def _plain_pid(w: list, k: int) -> dict[str, object]:
    """A PidStatus as a plain dict (its fields in order) from the 9 numbers at w[k:k + 9]."""
    return {"target": w[k], "actual": w[k + 1], "error": w[k + 2], "p": w[k + 3],
            "i": w[k + 4], "d": w[k + 5], "ff": w[k + 6], "output": w[k + 7],
            "limited": w[k + 8] != 0.0}  # fmt: skip


def _mixer_internals(v: list) -> dict[str, object]:
    """The mixer's internals (thrusts and saturation flags) from the output stage's numbers."""
    return {
        "thrust_norm": (v[37], v[38], v[39], v[40]),
        "limit_roll_pitch": v[41] != 0.0,
        "limit_yaw": v[42] != 0.0,
        "limit_throttle_lower": v[43] != 0.0,
        "limit_throttle_upper": v[44] != 0.0,
    }


def _plain_record(record: object) -> dict[str, object]:
    """A flat dataclass record as a dict of its fields (the rarely used slow path)."""
    return {name: getattr(record, name) for name in record.__dataclass_fields__}  # type: ignore[attr-defined]


class Autopilot:
    """ArduCopter-like flight controller core for a quad (X or +)."""

    def __init__(self, params: ParameterStore, *, frame: str = "X") -> None:
        if frame not in ("X", "x", "+"):
            raise ValueError(f"frame must be 'X' or '+', got {frame!r}")
        self.params = params
        self.frame = "X" if frame in ("X", "x") else "+"
        try:
            params.set("FRAME_TYPE", 1 if self.frame == "X" else 0, save=False)
        except Exception:
            pass
        cfg = FcuConfig.from_params(params, self.frame)
        self.cfg = cfg
        self.estimator = Estimator(cfg.estimator)
        self.rate_ctl = RateController(cfg.rate_roll, cfg.rate_pitch, cfg.rate_yaw)
        self.att_ctl = AttitudeController(cfg.attitude)
        self.alt_ctl = AltitudeController(cfg.altitude, cfg.throttle_hover)
        self.pos_ctl = PositionController(cfg.position)
        self.mixer = Mixer(self.frame)
        self.motors = MotorOutput(cfg.motors)
        self.land_detector = LandDetector()
        self.battery = BatteryMonitor()
        self.gcs_failsafe = GcsFailsafe()
        self.rc_failsafe = RcFailsafe()
        self.plans = PlanStore()
        self.fence = FenceMonitor()
        self._fence_zones = FenceZones()
        self._fence_key: tuple | None = None
        self._rally_key: tuple | None = None
        self._origin_seen: tuple | None = None  # (origin, home, plan revisions) last handled
        self._next_fence_us = 0
        self._next_battery_us = 0
        self._batt_dt_s = 0.0  # time since the battery failsafe last ran
        self._charge_dt_s = 0.0  # ... and since the charge was last counted
        self._reached: deque[int] = deque(maxlen=REACHED_QUEUE)
        self._declination_done = False
        self.armed = False
        self._time_us: int | None = None
        self._statustext: deque[tuple[int, str]] = deque(maxlen=STATUSTEXT_QUEUE)
        self._home: HomePosition | None = None
        self._home_lla_pending: tuple[float, float, float] | None = None
        self._home_locked = False  # set by DO_SET_HOME (or a mission): arming keeps it
        self._next_home_update_us = 0
        self._disarm_timer_s = 0.0
        self._thr_mix = cfg.thr_mix_min  # ArduCopter's throttle_rpy_mix, slewed each cycle
        self._imu_seen = self._baro_seen_us = self._mag_seen_us = -(10**12)
        self._pilot = PilotInput()
        self.ctx = ModeContext(cfg, self.pos_ctl, self.alt_ctl, self.estimator.state)
        self._modes: dict[CopterMode, FlightMode] = {}
        self._mode: FlightMode = self._get_mode(CopterMode.STABILIZE)
        self._mode.init()
        self._sp = Setpoints()
        self._outputs = MotorOutputs((0.0, 0.0, 0.0, 0.0), False)
        self._inner = self._pack_inner()
        params.subscribe(self._on_param_change)

    # ------------------------------------------------------------------------------------------
    def _on_param_change(self, name: str, value: float) -> None:
        cfg = FcuConfig.from_params(self.params, self.frame)
        self.cfg = cfg
        self.ctx.cfg = cfg
        self.estimator.configure(cfg.estimator)
        self.rate_ctl.set_gains(cfg.rate_roll, cfg.rate_pitch, cfg.rate_yaw)
        self.att_ctl.set_gains(cfg.attitude)
        self.alt_ctl.set_gains(cfg.altitude)
        self.pos_ctl.set_gains(cfg.position)
        self.motors.set_shaping(cfg.motors)
        if name == "MOT_THST_HOVER":
            self.alt_ctl.throttle_hover = float(value)
        if name == "FRAME_TYPE" and not self.armed:
            self.frame = "X" if int(value) == 1 else "+"
            self.mixer = Mixer(self.frame)
            self._inner = self._pack_inner()

    def _pack_inner(self) -> np.ndarray:
        """The inner-loop controllers' state in one buffer (their arrays become views into it),
        which the output kernel updates in place (see output_stage.pack_inner_state)."""
        inner = pack_inner_state(self.att_ctl, self.rate_ctl, self.mixer, self.motors,
                                 self.land_detector)  # fmt: skip
        self._inner_mix = self.mixer.m
        return inner

    def _get_mode(self, number: CopterMode) -> FlightMode:
        mode = self._modes.get(number)
        if mode is None:
            mode = MODE_CLASSES[number](self.ctx)
            self._modes[number] = mode
        return mode

    def _text(self, severity: Severity, text: str) -> None:
        self._statustext.append((int(severity), text[:50]))
        self.ctx.changes += 1

    # ------------------------------------------------------------------------------------------
    def step(self, frame: SensorFrame) -> MotorOutputs:
        """Run one control cycle on a sensor frame; returns the motor commands."""
        if type(frame) is not SensorFrame and not isinstance(frame, SensorFrame):
            return self._outputs
        t = frame.time_us
        if type(t) is not int and not isinstance(t, int):
            return self._outputs
        last_t = self._time_us
        if last_t is None:
            dt = DEFAULT_DT_S
        else:
            if t <= last_t:
                return self._outputs  # duplicate or out-of-order frame: ignore
            dt = (t - last_t) * 1e-6
            dt = MIN_DT_S if dt < MIN_DT_S else MAX_DT_S if dt > MAX_DT_S else dt
        self._time_us = t
        cfg = self.cfg
        est = self.estimator
        nav = est.update(frame, dt)
        if frame.imu is not None:
            self._imu_seen = t
        if frame.baro is not None:
            self._baro_seen_us = t
        if frame.mag is not None:
            self._mag_seen_us = t
        if frame.battery is not None:
            b = frame.battery
            if self._charge_dt_s != 0.0 and cfg.batt_monitor > 0:
                # the charge the last sample's current drew since the last check (the 10 Hz
                # failsafe check would otherwise count it at the new current)
                self.battery.count_charge(self._charge_dt_s)
            self._charge_dt_s = 0.0
            self.battery.sample(b.voltage_v, b.current_a, b.remaining_pct)
            if self.battery.voltage_v is not None:
                self.motors.update_battery(self.battery.voltage_v, dt)
        home = self._home
        origin = est._origin
        if home is not None and home.pos_ned_m is None and origin:
            home = self._home = self._make_home(home.lat_deg, home.lon_deg, home.alt_amsl_m)
        armed = self.armed
        if not armed and not self._home_locked and t >= self._next_home_update_us:
            self._update_home_disarmed(t)
            home = self._home
        landed_now = bool(self.land_detector.d[LAND_LANDED])  # LandDetector.landed, inlined
        ctx = self.ctx
        ctx.nav = nav
        ctx.time_us = t
        ctx.armed = armed
        ctx.landed = landed_now
        ctx.tilt_cos = est.tilt_cos
        ctx.pilot = self._pilot
        ctx.home_ned_m = home.pos_ned_m if home is not None else None
        ctx.origin = origin
        if origin is not None:
            seen = self._origin_seen
            if (
                seen is None or seen[0] is not origin or seen[1] is not home
                or seen[2] != self.plans.serial
            ):  # fmt: skip
                self._on_origin(origin)
        if armed and not landed_now:
            ctx.auto_armed = True
        # failsafes: the battery at 10 Hz (ArduCopter's AP_BattMonitor::read), the GCS and RC
        # timeouts every cycle but only called when they can fire (see _run_failsafes)
        self._batt_dt_s += dt
        self._charge_dt_s += dt
        if t >= self._next_battery_us:
            self._next_battery_us = t + BATTERY_CHECK_PERIOD_US
            self._run_failsafes(t, dt)
        else:
            gcs = self.gcs_failsafe
            last = gcs.last_heartbeat_us
            rc = self.rc_failsafe
            last_rc = rc.last_input_us
            if (
                last is not None and not gcs.active and (t - last) * 1e-6 > cfg.fs_gcs_timeout_s
            ) or (
                last_rc is not None and not rc.active
                and (t - last_rc) * 1e-6 > cfg.rc_override_time_s
            ):  # fmt: skip
                self._run_failsafes(t, dt, battery=False)
        if t >= self._next_fence_us:
            self._next_fence_us = t + FENCE_CHECK_PERIOD_US
            self._check_fence(t)
        mode = self._mode
        sp = mode.run(dt)
        self._sp = sp
        if ctx.events:
            self._handle_mode_events()
        if ctx.disarm_requested is not None:
            self._do_disarm(ctx.disarm_requested)
            ctx.disarm_requested = None
        # --- attitude -> rate -> mixer -> motors: one numba call ---
        armed = self.armed
        flying = armed and sp.spool_up
        q_sp = sp.q_sp
        if q_sp is None:
            use_euler, d0, d1, d2, d3 = True, sp.roll_rad, sp.pitch_rad, sp.yaw_rad, 0.0
        else:
            use_euler = False
            d0, d1, d2, d3 = q_sp
        relax = not flying or ctx.landed
        manual = mode.has_manual_throttle
        # throttle-mix (AC_AttitudeControl_Multi): how far attitude may lift the collective
        if relax:
            mix_want = cfg.thr_mix_min
        elif manual:
            mix_want = cfg.thr_mix_man
        else:
            mix_want = cfg.thr_mix_max
        thr_mix = self._thr_mix
        if thr_mix < mix_want:  # up quickly (0.1 -> 0.9 in 0.4 s), down slowly (in 1.6 s)
            thr_mix = self._thr_mix = min(mix_want, thr_mix + 2.0 * dt)
        elif thr_mix > mix_want:
            thr_mix = self._thr_mix = max(mix_want, thr_mix - 0.5 * dt)
        if self.mixer.m is not self._inner_mix:  # a new Mixer (FRAME_TYPE): pack it in
            self._inner = self._pack_inner()
        q = nav.q_wxyz
        w = nav.omega_frd_rad_s
        acc = nav.accel_ned_m_s2
        alt_ctl = self.alt_ctl
        alt_g = alt_ctl._g
        # hover learning (AltitudeController.learn_hover) runs in the kernel, after the motors
        learn = armed and alt_g.hover_learn and not manual
        c0, c1, c2, c3, lim_lo, lim_hi, _spool, landed_f, alt_ctl.throttle_hover = _output_stage(
            self._inner, q[0], q[1], q[2], q[3], use_euler, d0, d1, d2, d3, sp.yaw_rate_rad_s,
            w[0], w[1], w[2], dt, sp.throttle, armed, flying, relax, alt_ctl.throttle_hover,
            acc[0], acc[1], acc[2], nav.vel_ned_m_s[2], thr_mix, learn, ctx.tilt_cos,
            alt_g.thr_hover_min, alt_g.thr_hover_max,
        )  # fmt: skip
        ctx.limit_lower = lim_lo != 0.0
        ctx.limit_upper = lim_hi != 0.0
        if armed and landed_f != 0.0 and cfg.disarm_delay_s > 0.0:
            self._auto_disarm(dt, True)
        else:  # what _auto_disarm does when disarmed, disabled or in the air (never idle)
            self._disarm_timer_s = 0.0
        out = self._outputs = _build_motor_outputs((c0, c1, c2, c3), self.armed)
        return out

    def _home_from_ekf(self) -> HomePosition | None:
        """Home at the current EKF position, or None without a good position estimate."""
        nav = self.estimator.state
        if not (nav.origin_set and nav.health.horiz_pos_ok):
            return None
        if not all(math.isfinite(v) for v in (nav.lat_deg, nav.lon_deg, nav.alt_amsl_m)):
            return None
        return self._make_home(nav.lat_deg, nav.lon_deg, nav.alt_amsl_m)

    def _update_home_disarmed(self, t: int) -> None:
        """Home follows the vehicle while disarmed and landed (ArduCopter, until arming).

        Set at the first good EKF position, then moved (checked at 1 Hz) when the vehicle is
        more than HOME_UPDATE_MIN_MOVE_M away from it, so a GCS has HOME_POSITION before arming.
        """
        self._next_home_update_us = t + HOME_UPDATE_PERIOD_US
        if self._home is not None and not self.land_detector.landed:
            return
        new = self._home_from_ekf()
        if new is None:
            return
        old = self._home
        if (
            old is not None and old.pos_ned_m is not None and new.pos_ned_m is not None
            and math.dist(old.pos_ned_m, new.pos_ned_m) < HOME_UPDATE_MIN_MOVE_M
        ):  # fmt: skip
            return
        self._home = new
        self.ctx.home_ned_m = new.pos_ned_m

    def _auto_disarm(self, dt: float, landed: bool) -> None:
        """Disarm after DISARM_DELAY s on the ground with throttle down (ArduCopter)."""
        if not self.armed or self.cfg.disarm_delay_s <= 0.0:
            self._disarm_timer_s = 0.0
            return
        mode = self._mode
        if mode.has_manual_throttle:
            idle = landed and self._pilot.throttle <= 0.0
        else:
            idle = landed and not self._sp.spool_up
        self._disarm_timer_s = self._disarm_timer_s + dt if idle else 0.0
        if self._disarm_timer_s >= self.cfg.disarm_delay_s:
            self._do_disarm("auto-disarm")

    def _run_failsafes(self, t: int, dt: float, *, battery: bool = True) -> None:
        """The battery failsafe over the time since its last check (`battery`; `step` runs it
        at 10 Hz), then the GCS and RC timeouts (`step` calls in between only when one of
        them can fire)."""
        cfg = self.cfg
        if battery:
            batt_dt, charge_dt = self._batt_dt_s, self._charge_dt_s
            self._batt_dt_s = self._charge_dt_s = 0.0
            if cfg.batt_monitor > 0 and not self.battery.steady(
                batt_dt, cfg.batt_low_volt_v, cfg.batt_crt_volt_v, cfg.batt_low_timer_s,
                charge_dt_s=charge_dt,
            ):  # fmt: skip
                ev = self.battery.update(
                    batt_dt, low_v=cfg.batt_low_volt_v, crit_v=cfg.batt_crt_volt_v,
                    timer_s=cfg.batt_low_timer_s, low_act=cfg.batt_fs_low_act,
                    crit_act=cfg.batt_fs_crt_act, charge_dt_s=charge_dt,
                )  # fmt: skip
                if ev is not None:
                    self._handle_failsafe(ev)
        gcs = self.gcs_failsafe
        last = gcs.last_heartbeat_us
        # update() can only fire without an active failsafe, after a first heartbeat, timed out
        if last is not None and not gcs.active and (t - last) * 1e-6 > cfg.fs_gcs_timeout_s:
            ev = gcs.update(
                t, enable=cfg.fs_gcs_enable, timeout_s=cfg.fs_gcs_timeout_s, armed=self.armed
            )
            if ev is not None:
                self._handle_failsafe(ev)
        rc = self.rc_failsafe
        last = rc.last_input_us
        # no stick stream yet, already triggered, or input still fresh: update() can't fire
        if last is None or rc.active or (t - last) * 1e-6 <= cfg.rc_override_time_s:
            return
        ev = rc.update(
            t, enable=cfg.fs_thr_enable, timeout_s=cfg.rc_override_time_s, armed=self.armed
        )
        if ev is not None:
            self._pilot = PilotInput(throttle=0.5)  # sticks centred, throttle at hover
            self.ctx.pilot = self._pilot
            if cfg.fs_thr_enable == 2 and self._mode.number is CopterMode.AUTO:
                self._text(Severity.CRITICAL, ev.text)
            else:
                self._handle_failsafe(ev)

    def _handle_failsafe(self, ev: FailsafeEvent) -> None:
        self._text(Severity.CRITICAL, ev.text)
        if not self.armed or ev.action is FailsafeAction.NONE:
            return
        if ev.action is FailsafeAction.TERMINATE:
            self._do_disarm("failsafe terminate")
            return
        if self.land_detector.landed:
            self._do_disarm(f"{ev.kind} failsafe while landed")
            return
        if (
            ev.action is FailsafeAction.RTL
            and self._switch_mode(CopterMode.RTL, announce=False) is CommandResult.ACCEPTED
        ):
            return
        if self._mode.number is not CopterMode.LAND:
            self._switch_mode(CopterMode.LAND, announce=False)

    # --- commands --------------------------------------------------------------------------------
    def _arming_inputs(self) -> ArmingInputs:
        t = self._time_us if self._time_us is not None else 0
        nav = self.estimator.state
        stale = 500_000
        fs = self.battery.level
        return ArmingInputs(
            armed=self.armed,
            arming_check=self.cfg.arming_check,
            attitude_ok=self._time_us is not None and nav.health.attitude_ok,
            vert_ok=nav.health.vert_ok,
            horiz_pos_ok=nav.health.horiz_pos_ok,
            imu_present=self._time_us is not None and t - self._imu_seen <= stale,
            baro_present=t - self._baro_seen_us <= stale or self.cfg.estimator.use_truth,
            mag_present=t - self._mag_seen_us <= stale or self.cfg.estimator.use_truth,
            gps_fix_type=self.estimator.gps_fix_type,
            mode_name=self._mode.name,
            mode_allows_arming=self._mode.allows_arming,
            mode_requires_position=self._mode.requires_position,
            battery_voltage_v=self.battery.voltage_v,
            batt_arm_volt_v=self.cfg.batt_arm_volt_v,
            battery_failsafe=fs,
            gcs_failsafe=self.gcs_failsafe.active,
        )

    def prearm_failures(self) -> list[str]:
        """Current pre-arm failure texts (what arming would report)."""
        return prearm_failures(self._arming_inputs())

    def arm(self, *, force: bool = False) -> CommandResult:
        """Arm the motors; without `force` every check must pass (reasons go to STATUSTEXT)."""
        x = self._arming_inputs()
        if self.armed:
            self._text(Severity.CRITICAL, "Arm: Already armed")
            return CommandResult.FAILED
        if not force:
            failures = prearm_failures(x) + arm_failures(x)
            if failures:
                for f in failures:
                    self._text(Severity.CRITICAL, f)
                return CommandResult.FAILED
        self.armed = True
        self.ctx.changes += 1
        nav = self.estimator.state
        if not self._home_locked:  # ArduCopter re-sets home at arming unless DO_SET_HOME locked it
            home = self._home_from_ekf()
            forced_no_pos = home is None and self._home is None and nav.origin_set
            if forced_no_pos and math.isfinite(nav.lat_deg):
                home = self._make_home(nav.lat_deg, nav.lon_deg, nav.alt_amsl_m)
            if home is not None:
                self._home = home
                self.ctx.home_ned_m = home.pos_ned_m
        self.rate_ctl.reset()
        self.alt_ctl.relax(nav.pos_ned_m[2])
        self.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        self._disarm_timer_s = 0.0
        self._mode.yaw_sp_rad = nav.euler_rad[2]
        self.ctx.armed = True
        if force:
            self._text(Severity.WARNING, "Arm: checks skipped (forced)")
        return CommandResult.ACCEPTED

    def disarm(self, *, force: bool = False) -> CommandResult:
        """Disarm; refused in the air unless forced (MAVLink param2 = 21196)."""
        if not self.armed:
            return CommandResult.ACCEPTED
        if not force and not self.land_detector.landed:
            self._text(Severity.CRITICAL, "Arm: Disarm refused, vehicle flying")
            return CommandResult.FAILED
        self._do_disarm("forced" if force else "command")
        return CommandResult.ACCEPTED

    def _do_disarm(self, reason: str) -> None:
        if not self.armed:
            return
        self.armed = False
        self.ctx.changes += 1
        self.ctx.armed = False
        self.ctx.auto_armed = False
        self._disarm_timer_s = 0.0
        self._text(Severity.INFO, f"Disarming motors ({reason})")
        if self.cfg.hover_learn == 2:
            h = round(self.alt_ctl.throttle_hover, 4)
            d = self.params.definition("MOT_THST_HOVER")
            if d.min <= h <= d.max and abs(h - self.params.get("MOT_THST_HOVER")) > 1e-4:
                self.params.set("MOT_THST_HOVER", h)

    def set_mode(self, mode: int) -> CommandResult:
        """Change flight mode by ArduCopter number."""
        if isinstance(mode, bool) or not isinstance(mode, int):
            try:
                if isinstance(mode, float) and mode.is_integer():
                    mode = int(mode)
                else:
                    return CommandResult.DENIED
            except (TypeError, ValueError):
                return CommandResult.DENIED
        try:
            number = CopterMode(mode)
        except ValueError:
            self._text(Severity.WARNING, f"Mode change to {mode} failed: unknown mode")
            return CommandResult.DENIED
        return self._switch_mode(number)

    def _switch_mode(self, number: CopterMode, *, announce: bool = True) -> CommandResult:
        if number is self._mode.number:
            return CommandResult.ACCEPTED
        if number not in MODE_CLASSES:
            self._text(Severity.WARNING, f"Mode change to {number.name} failed: unsupported")
            return CommandResult.UNSUPPORTED
        new = self._get_mode(number)
        nav = self.estimator.state
        if new.requires_position and not nav.health.horiz_pos_ok:
            self._text(Severity.WARNING, f"Mode change failed: {new.name} requires position")
            return CommandResult.DENIED
        if (
            not nav.health.attitude_ok
            and self._time_us is not None
            and number is not CopterMode.STABILIZE
        ):
            self._text(Severity.WARNING, f"Mode change failed: {new.name} needs attitude")
            return CommandResult.DENIED
        self.ctx.landed = self.land_detector.landed
        if not new.init():
            self._text(Severity.WARNING, f"Mode change failed: {new.name} init failed")
            return CommandResult.DENIED
        self._mode.exit()
        self._mode = new
        self.ctx.changes += 1
        if not announce:
            self._text(Severity.CRITICAL, f"Failsafe: mode {new.name}")
        return CommandResult.ACCEPTED

    def takeoff(self, alt_m: float) -> CommandResult:
        """GUIDED takeoff to `alt_m` above home (armed and landed)."""
        if (
            isinstance(alt_m, bool)
            or not isinstance(alt_m, int | float)
            or not math.isfinite(alt_m)
        ):
            return CommandResult.DENIED
        if not 0.0 < alt_m <= 1000.0:
            return CommandResult.DENIED
        if not isinstance(self._mode, GuidedMode):
            self._text(Severity.WARNING, "Takeoff: mode must be GUIDED")
            return CommandResult.DENIED
        if not self.armed:
            self._text(Severity.WARNING, "Takeoff: not armed")
            return CommandResult.DENIED
        if not self.land_detector.landed:
            return CommandResult.TEMPORARILY_REJECTED
        return (
            CommandResult.ACCEPTED
            if self._mode.start_takeoff(float(alt_m))
            else CommandResult.FAILED
        )

    def land(self) -> CommandResult:
        """Switch to LAND."""
        return self._switch_mode(CopterMode.LAND)

    def return_to_launch(self) -> CommandResult:
        """Switch to RTL (needs home and a position estimate)."""
        if self._home is None or self._home.pos_ned_m is None:
            self._text(Severity.WARNING, "Mode change failed: RTL needs home")
            return CommandResult.DENIED
        return self._switch_mode(CopterMode.RTL)

    def set_home(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> CommandResult:
        """Set home to a WGS-84 position (MAV_CMD_DO_SET_HOME)."""
        vals = (lat_deg, lon_deg, alt_amsl_m)
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in vals):
            return CommandResult.DENIED
        if not all(math.isfinite(v) for v in vals):
            return CommandResult.DENIED
        if not (
            -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0 and -1000 < alt_amsl_m < 20000
        ):
            return CommandResult.DENIED
        origin = self.estimator.origin
        if origin is not None:  # ArduPilot refuses a home far from the EKF origin
            n_m, e_m = lla_to_ne_m(float(lat_deg), float(lon_deg), origin[0], origin[1])
            if math.hypot(n_m, e_m) > HOME_MAX_DIST_FROM_ORIGIN_M:
                return CommandResult.DENIED
        self._home = self._make_home(float(lat_deg), float(lon_deg), float(alt_amsl_m))
        self.ctx.home_ned_m = self._home.pos_ned_m
        self._home_locked = True
        return CommandResult.ACCEPTED

    def _make_home(self, lat: float, lon: float, alt: float) -> HomePosition:
        origin = self.estimator.origin
        ned = None
        if origin is not None:
            n, e = lla_to_ne_m(lat, lon, origin[0], origin[1])
            ned = (n, e, origin[2] - alt)
        return HomePosition(lat, lon, alt, ned)

    def set_pilot_input(self, pilot: PilotInput) -> None:
        """Latest sticks (RC override / MANUAL_CONTROL); bad values are sanitised.

        Each call also feeds the RC failsafe (input stopping for RC_OVERRIDE_TIME triggers it).
        """
        if not isinstance(pilot, PilotInput):
            return
        self._pilot = pilot.sanitised()
        if self.rc_failsafe.input(self._time_us or 0):
            self._text(Severity.CRITICAL, "Radio Failsafe Cleared")
        if self.armed and self._pilot.throttle > 0.0:
            self.ctx.auto_armed = True  # raising the throttle lets AUTO take off (ArduCopter)

    def note_gcs_heartbeat(self, sysid: int, time_us: int) -> None:
        """A HEARTBEAT from a GCS arrived at sim time `time_us` (only SYSID_MYGCS counts)."""
        if not isinstance(sysid, int) or not isinstance(time_us, int):
            return
        if sysid == self.cfg.sysid_mygcs and self.gcs_failsafe.heartbeat(time_us):
            self._text(Severity.CRITICAL, "GCS Failsafe Cleared")

    # --- guided targets (offboard API) -----------------------------------------------------------
    def _guided(self) -> GuidedMode | None:
        return self._mode if isinstance(self._mode, GuidedMode) else None

    def set_guided_position(self, pos_ned_m: Vec3, yaw_rad: float | None = None) -> CommandResult:
        """GUIDED: fly to a NED position (m from the EKF origin)."""
        g = self._guided()
        if g is None:
            return CommandResult.DENIED
        try:
            ok = g.set_position_target(tuple(float(v) for v in pos_ned_m), yaw_rad)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return CommandResult.DENIED
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def set_guided_velocity(self, vel_ned_m_s: Vec3, yaw_rate_rad_s: float = 0.0) -> CommandResult:
        """GUIDED: fly a NED velocity (times out after GUID_TIMEOUT)."""
        g = self._guided()
        if g is None:
            return CommandResult.DENIED
        try:
            ok = g.set_velocity_target(tuple(float(v) for v in vel_ned_m_s), float(yaw_rate_rad_s))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return CommandResult.DENIED
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def set_guided_attitude(
        self, q_wxyz: Quat, thrust: float, yaw_rate_rad_s: float = 0.0
    ) -> CommandResult:
        """GUIDED: hold an attitude with collective `thrust` 0..1 (times out)."""
        g = self._guided()
        if g is None:
            return CommandResult.DENIED
        try:
            ok = g.set_attitude_target(
                tuple(float(v) for v in q_wxyz), float(thrust), float(yaw_rate_rad_s)
            )  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return CommandResult.DENIED
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    # --- origin-dependent state: declination, fence zones, rally points --------------------------
    def _on_origin(self, origin: tuple[float, float, float]) -> None:
        seen = self._origin_seen
        if (
            seen is not None and seen[0] is origin and seen[1] is self._home
            and seen[2] == self.plans.serial
        ):  # fmt: skip
            return  # nothing it depends on changed since the last call (the usual cycle)
        self._origin_seen = (origin, self._home, self.plans.serial)
        if not self._declination_done:
            self._declination_done = True
            if self.cfg.compass_autodec:
                try:
                    from fcu.core.declination import declination_rad

                    dec = declination_rad(*origin)
                except (ValueError, ImportError, OSError) as exc:
                    self._text(Severity.WARNING, f"COMPASS_AUTODEC failed: {exc}"[:50])
                else:
                    old = self.cfg.estimator.declination_rad
                    if abs(dec - old) > 1e-4:
                        self.params.set("COMPASS_DEC", round(dec, 5), save=False)
                        self.estimator.shift_heading(dec - old)
        rev_f = self.plans.revision[MissionType.FENCE]
        if self._fence_key != (rev_f, origin):
            self._fence_key = (rev_f, origin)
            self._fence_zones = zones_from_plan(
                self.plans.get(MissionType.FENCE).items, origin[0], origin[1]
            )
        home_d = self._home.pos_ned_m[2] if self._home is not None and self._home.pos_ned_m else 0.0
        rev_r = self.plans.revision[MissionType.RALLY]
        if self._rally_key != (rev_r, origin, home_d):
            self._rally_key = (rev_r, origin, home_d)
            self.ctx.rally_ned_m = tuple(
                rally_points_ned(self.plans.get(MissionType.RALLY).items, origin, home_d)
            )

    def _fence_limits(self) -> FenceLimits:
        c = self.cfg
        return FenceLimits(c.fence_enable, c.fence_type, c.fence_action, c.fence_alt_max_m,
                           c.fence_radius_m)  # fmt: skip

    def _check_fence(self, t: int) -> None:
        limits = self._fence_limits()
        nav = self.estimator.state
        if not limits.enabled or not nav.origin_set:
            self.fence.update(t, FenceType(0))
            return
        home = self._home.pos_ned_m if self._home is not None else None
        pos = (nav.pos_ned_m[0], nav.pos_ned_m[1])
        height = self.ctx.height_above_home_m
        breached = self.fence.check(limits, pos, height, (home[0], home[1]) if home else None,
                                    self._fence_zones)  # fmt: skip
        new = self.fence.update(t, breached)
        if not new or not self.armed:
            return
        self._text(Severity.CRITICAL, f"Fence breached: {self.fence.describe(new)}")
        action = limits.action
        if action == FenceAction.REPORT_ONLY:
            return
        if self.land_detector.landed:
            self._do_disarm("fence breach while landed")
            return
        far = (
            FenceType.CIRCLE in new and home is not None
            and math.dist(pos, (home[0], home[1])) > limits.radius_m + FENCE_GIVE_UP_DISTANCE_M
        )  # fmt: skip
        if action == FenceAction.BRAKE_OR_LAND and not far:
            target = CopterMode.BRAKE
        elif action == FenceAction.LAND or action == FenceAction.SMART_RTL_OR_LAND or far:
            target = CopterMode.LAND
        else:
            target = CopterMode.RTL
        if target is CopterMode.RTL and (self._home is None or self._home.pos_ned_m is None):
            target = CopterMode.LAND
        if self._mode.number is target:
            return
        if self._switch_mode(target, announce=False) is not CommandResult.ACCEPTED:
            self._switch_mode(CopterMode.LAND, announce=False)

    def _handle_mode_events(self) -> None:
        events = self.ctx.events
        self.ctx.events = []
        for ev in events:
            kind = ev[0]
            if kind == "text":
                self._text(Severity(ev[1]), ev[2])
            elif kind == "reached":
                self._reached.append(int(ev[1]))
                self.ctx.changes += 1
            elif kind == "home_here":
                n = self.estimator.state
                if n.origin_set:
                    self.set_home(n.lat_deg, n.lon_deg, n.alt_amsl_m)
            elif kind == "home" and self.set_home(*ev[1:4]) is not CommandResult.ACCEPTED:
                self._text(Severity.WARNING, "Auto: DO_SET_HOME refused")

    # --- missions (MISSION_* protocol and mission commands) --------------------------------------
    def _auto(self) -> AutoMode:
        return self._get_mode(CopterMode.AUTO)  # type: ignore[return-value]

    def plan(self, mission_type: MissionType) -> Plan:
        """The stored mission, fence or rally plan."""
        return self.plans.get(mission_type)

    def replace_plan(self, mission_type: MissionType, items) -> MissionResult:
        """Store an uploaded plan (MISSION: items seq 1..N, home excluded); validates it all."""
        try:
            mission_type = MissionType(mission_type)
            items = tuple(items)
        except (TypeError, ValueError):
            return MissionResult.ERROR
        if not all(isinstance(i, MissionItem) for i in items):
            return MissionResult.ERROR
        result = self.plans.replace(mission_type, items)
        if result is MissionResult.ACCEPTED:
            if mission_type is MissionType.MISSION:
                self._auto().load(self.plans.get(mission_type).items)
            self._fence_key = self._rally_key = self._origin_seen = None
            if self.estimator.origin is not None:
                self._on_origin(self.estimator.origin)
        return result

    def start_mission(self) -> CommandResult:
        """MAV_CMD_MISSION_START: switch to AUTO (if needed) and let it take off."""
        auto = self._auto()
        if not auto.items:
            self._text(Severity.WARNING, "Mission start failed: no mission")
            return CommandResult.FAILED
        if self.armed:
            self.ctx.auto_armed = True
        if self._mode.number is not CopterMode.AUTO:
            result = self._switch_mode(CopterMode.AUTO)
            if result is not CommandResult.ACCEPTED:
                return result
        elif auto.state in (MissionState.COMPLETE, MissionState.NOT_STARTED):
            auto.restart()
            auto.exit()
            auto.init()
        return CommandResult.ACCEPTED

    def set_mission_current(self, seq: int) -> CommandResult:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT (seq 1..N; 0 is taken as 1)."""
        if isinstance(seq, bool) or not isinstance(seq, int):
            return CommandResult.DENIED
        auto = self._auto()
        if seq == 0 and auto.items:
            seq = 1
        return CommandResult.ACCEPTED if auto.set_current(seq) else CommandResult.DENIED

    def pause_continue(self, resume: bool) -> CommandResult:
        """MAV_CMD_DO_PAUSE_CONTINUE in AUTO and GUIDED."""
        mode = self._mode
        ok = mode.resume() if resume else mode.pause()
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def change_speed(self, kind: int, speed_m_s: float) -> CommandResult:
        """MAV_CMD_DO_CHANGE_SPEED: kind 0/1 horizontal, 2 climb, 3 descent; m/s."""
        if not isinstance(speed_m_s, int | float) or not math.isfinite(speed_m_s):
            return CommandResult.DENIED
        if kind not in (0, 1, 2, 3):
            return CommandResult.DENIED
        ok = self._mode.set_speed(kind, float(speed_m_s))
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def condition_yaw(self, angle_deg: float, rate_deg_s: float, direction: int,
                      relative: bool) -> CommandResult:  # fmt: skip
        """MAV_CMD_CONDITION_YAW in AUTO / GUIDED."""
        vals = (angle_deg, rate_deg_s)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in vals):
            return CommandResult.DENIED
        if not (0.0 <= angle_deg <= 360.0) or rate_deg_s < 0.0 or rate_deg_s > 360.0:
            return CommandResult.DENIED
        heading = self.estimator.state.euler_rad[2]
        a = math.radians(angle_deg)
        target = heading + (-a if direction < 0 else a) if relative else a
        ok = self._mode.set_yaw_target(target, math.radians(rate_deg_s))
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def reposition(self, lat_deg: float, lon_deg: float, alt_m: float, *, relative_alt: bool,
                   change_mode: bool, speed_m_s: float | None = None) -> CommandResult:  # fmt: skip
        """MAV_CMD_DO_REPOSITION: GUIDED go-to (switching to GUIDED when `change_mode`)."""
        vals = (lat_deg, lon_deg, alt_m)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in vals):
            return CommandResult.DENIED
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0) or (
            lat_deg == 0.0 and lon_deg == 0.0
        ):
            return CommandResult.DENIED
        if not isinstance(self._mode, GuidedMode) and not change_mode:
            return CommandResult.DENIED
        if not self.armed or self.land_detector.landed:
            return CommandResult.FAILED
        target = self.ctx.location_to_ned(lat_deg, lon_deg, alt_m, relative_alt)
        if target is None:
            return CommandResult.FAILED
        if not isinstance(self._mode, GuidedMode):
            result = self._switch_mode(CopterMode.GUIDED)
            if result is not CommandResult.ACCEPTED:
                return result
        g = self._guided()
        assert g is not None
        if speed_m_s is not None and speed_m_s > 0.0:
            g.set_speed(1, speed_m_s)
        return CommandResult.ACCEPTED if g.set_position_target(target) else CommandResult.FAILED

    def drain_mission_reached(self) -> list[int]:
        """Seqs of mission commands completed since the last call (MISSION_ITEM_REACHED)."""
        out = list(self._reached)
        self._reached.clear()
        return out

    @property
    def mission_progress(self) -> tuple[int, int, MissionState, bool]:
        """(current seq, mission item count incl. home, MISSION_STATE, in AUTO)."""
        auto = self._auto()
        return (auto.current_seq, len(auto.items) + 1, auto.state,
                self._mode.number is CopterMode.AUTO)  # fmt: skip

    # --- guided targets from SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET -------------------------
    def set_guided_target(
        self, *, pos_ned_m: Vec3 | None = None, vel_ned_m_s: Vec3 | None = None,
        accel_ned_m_s2: Vec3 | None = None, yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
    ) -> CommandResult:  # fmt: skip
        """GUIDED target from any valid MAVLink combination (as ArduCopter's handler)."""
        g = self._guided()
        if g is None:
            return CommandResult.DENIED
        try:
            if pos_ned_m is not None and vel_ned_m_s is not None:
                ok = g.set_posvel_target(pos_ned_m, vel_ned_m_s, accel_ned_m_s2 or (0.0, 0.0, 0.0),
                                         yaw_rad, yaw_rate_rad_s)  # fmt: skip
            elif vel_ned_m_s is not None:
                ok = g.set_velocity_target(vel_ned_m_s, yaw_rate_rad_s, yaw_rad=yaw_rad,
                                           accel_ned_m_s2=accel_ned_m_s2)  # fmt: skip
            elif pos_ned_m is not None and accel_ned_m_s2 is None:
                ok = g.set_position_target(pos_ned_m, yaw_rad, yaw_rate_rad_s)
            elif accel_ned_m_s2 is not None and pos_ned_m is None:
                ok = g.set_accel_target(accel_ned_m_s2, yaw_rad, yaw_rate_rad_s)
            else:
                return CommandResult.DENIED
        except (TypeError, ValueError):
            return CommandResult.DENIED
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def set_guided_attitude_target(
        self, q_wxyz: Quat | None, thrust: float, *, body_rates_frd_rad_s: Vec3 | None = None,
        yaw_rate_rad_s: float = 0.0,
    ) -> CommandResult:  # fmt: skip
        """SET_ATTITUDE_TARGET: thrust is a climb-rate demand unless GUID_OPTIONS bit 3 is set."""
        g = self._guided()
        if g is None:
            return CommandResult.DENIED
        try:
            ok = g.set_attitude_target(
                q_wxyz, thrust, yaw_rate_rad_s, body_rates_frd_rad_s=body_rates_frd_rad_s,
                thrust_is_climb_rate=not self.cfg.guid_options & 8,
            )  # fmt: skip
        except (TypeError, ValueError):
            return CommandResult.DENIED
        return CommandResult.ACCEPTED if ok else CommandResult.FAILED

    def target_report(self) -> tuple[str, Vec3 | None, Vec3 | None, float | None]:
        """(kind, pos NED, vel NED, yaw) of the GUIDED target or AUTO leg, for telemetry."""
        mode = self._mode
        if isinstance(mode, GuidedMode):
            return mode.target_report
        if isinstance(mode, AutoMode) and mode.destination_ned_m is not None:
            return "position", mode.destination_ned_m, None, None
        return "none", None, None, None

    @property
    def fence_present(self) -> bool:
        """A fence is configured (FENCE_TYPE bits or a fence plan)."""
        return bool(self.cfg.fence_type & 15)

    @property
    def fence_enabled(self) -> bool:
        return self.cfg.fence_enable

    # --- reporting -------------------------------------------------------------------------------
    @property
    def mode(self) -> FlightMode:
        """The active flight mode object."""
        return self._mode

    @property
    def pilot(self) -> PilotInput:
        """The stick input in use (RC override / MANUAL_CONTROL, centred after RC failsafe)."""
        return self._pilot

    @property
    def home(self) -> HomePosition | None:
        """Home as `status.home` reports it, without building the whole snapshot (per-cycle
        change detection in the GCS link reads this)."""
        return self._home

    @property
    def status(self) -> VehicleStatus:
        """Snapshot of the vehicle for telemetry."""
        nav = self.estimator.state
        if self._time_us is None:
            sys_status = MavState.BOOT
        elif self.armed:
            sys_status = (
                MavState.CRITICAL
                if (self.battery.level or self.gcs_failsafe.active)
                else MavState.ACTIVE
            )
        else:
            sys_status = MavState.STANDBY
        landed = self.land_detector.landed
        mode = self._mode
        if not self.armed or landed:
            landed_state = LandedState.ON_GROUND
            if (
                self.armed
                and isinstance(mode, GuidedMode)
                and mode.submode is GuidedSubmode.TAKEOFF
            ):
                landed_state = LandedState.TAKEOFF
        elif isinstance(mode, GuidedMode) and mode.submode is GuidedSubmode.TAKEOFF:
            landed_state = LandedState.TAKEOFF
        elif mode.number is CopterMode.LAND or (
            isinstance(mode, RtlMode) and mode.phase is RtlPhase.LAND
        ):
            landed_state = LandedState.LANDING
        else:
            landed_state = LandedState.IN_AIR
        b = self.battery
        return VehicleStatus(
            time_us=self._time_us or 0,
            armed=self.armed,
            mode=int(mode.number),
            mode_name=mode.name,
            system_status=sys_status,
            landed_state=landed_state,
            nav=nav,
            home=self._home,
            battery=BatteryState(
                b.voltage_v, b.current_a, b.remaining_pct, b.consumed_mah, b.level
            ),
            gps=GpsState(self.estimator.gps_fix_type, self.estimator.gps_satellites),
            health=nav.health,
            prearm_failures=tuple(self.prearm_failures()) if not self.armed else (),
            setpoints=self._sp,
            throttle=self._sp.throttle if self.armed else 0.0,
            throttle_hover=self.alt_ctl.throttle_hover,
            failsafe_gcs=self.gcs_failsafe.active,
        )

    @property
    def changes(self) -> int:
        """A counter bumped whenever the arming state, the mode, the STATUSTEXT queue, the
        reached-item queue or the mission progress (`mission_progress`) changes: a per-cycle
        poller that saw the same value last cycle has nothing new to look at."""
        return self.ctx.changes

    @property
    def statustext_pending(self) -> int:
        """How many STATUSTEXT messages are queued (a per-cycle poller drains only when > 0)."""
        return len(self._statustext)

    def drain_statustext(self) -> list[tuple[int, str]]:
        """Pop every queued (MAV_SEVERITY, text) message."""
        out = list(self._statustext)
        self._statustext.clear()
        return out

    def _snapshot_numbers(self) -> tuple[list, list | None, list]:
        """The numbers internals() reads, gathered from each kernel buffer with one `take` and
        `tolist` (layouts `_INNER_SNAPSHOT`, `_POSITION_SNAPSHOT` (None before the xy + z
        kernel first ran: then the controllers' own arrays hold them), `_ESTIMATOR_SNAPSHOT`)."""
        if self.mixer.m is not self._inner_mix:  # a new Mixer (FRAME_TYPE): pack it in
            self._inner = self._pack_inner()
        st = self.pos_ctl._garr.base
        w = None
        if st is not None and st is self.alt_ctl._garr.base and len(st) == POSITION_STATE_SIZE:
            w = st.take(_POSITION_SNAPSHOT).tolist()
        return (self._inner.take(_INNER_SNAPSHOT).tolist(), w,
                self.estimator._state.take(_ESTIMATOR_SNAPSHOT).tolist())  # fmt: skip

    def internals(self) -> dict[str, object]:
        """Controller setpoints and terms, mixer outputs, estimator state — for the logs.

        Taken at 50 Hz by the recorder: the numbers are gathered from the kernel buffers in
        one pass (`_snapshot_numbers`) and the records built positionally (frozen_build): the
        same records the controllers' `status()` give.
        """
        est = self.estimator
        v, w, e = self._snapshot_numbers()
        att = _build_attitude_status((v[0], v[1], v[2], v[3]), (v[4], v[5], v[6]),
                                     (v[7], v[8], v[9]))  # fmt: skip
        rate = _build_rate_status(pid_status_from(v, 10), pid_status_from(v, 19),
                                  pid_status_from(v, 28))  # fmt: skip
        alt = self.alt_ctl
        pos = self.pos_ctl
        if w is not None:
            alt_status = _build_altitude_status(
                alt.pos_sp_d_m, alt._vel_sp, alt._accel_sp, alt.throttle, alt.throttle_hover,
                pid_status_from(w, 0), pid_status_from(w, 9),
            )  # fmt: skip
            pos_status = _build_position_status(
                pos.pos_sp_ne_m, pos._vel_sp, pos._accel_sp, pos._roll, pos._pitch,
                pid_status_from(w, 18), pid_status_from(w, 27),
            )  # fmt: skip
        else:
            alt_status = alt.status()
            pos_status = pos.status()
        return {
            "time_us": self._time_us,
            "mode": self._mode.name,
            "armed": self.armed,
            "landed": v[46] != 0.0,
            "setpoints": self._sp,
            "q_sp": att.q_sp,
            "rate_sp_frd_rad_s": att.rate_sp_frd_rad_s,
            "rate": rate,
            "attitude": att,
            "altitude": alt_status,
            "position": pos_status,
            "mixer": _mixer_internals(v),
            "motor_cmd_norm": self._outputs.motor_cmd_norm,
            "spool_state": _SPOOL_NAMES[int(v[45])],
            "throttle_hover": alt.throttle_hover,
            "nav": est.state,
            "gyro_bias_frd_rad_s": (e[0], e[1], e[2]),
            "accel_bias_ned_m_s2": (e[3], e[4], e[5]),
            "ekf_origin": est.origin,
        }

    def internals_plain(self) -> dict[str, object]:
        """internals() with every record as a plain dict (str keys, floats, bools, tuples,
        None; nested records nested dicts), keys in the records' field order.

        For the recorder: `orjson.dumps` of each value gives the same bytes as of the
        internals() value (orjson writes a dataclass as such a dict), about 3x faster.
        """
        est = self.estimator
        v, w, e = self._snapshot_numbers()
        alt = self.alt_ctl
        pos = self.pos_ctl
        if w is not None:
            vel_pid, acc_pid = _plain_pid(w, 0), _plain_pid(w, 9)
            vn_pid, ve_pid = _plain_pid(w, 18), _plain_pid(w, 27)
        else:
            vel_pid, acc_pid = _plain_record(alt._vel_pid.status()), _plain_record(
                alt._accel_pid.status())  # fmt: skip
            vn_pid, ve_pid = _plain_record(pos._vn_pid.status()), _plain_record(
                pos._ve_pid.status())  # fmt: skip
        q_sp = (v[0], v[1], v[2], v[3])
        rate_sp = (v[7], v[8], v[9])
        sp = self._sp
        nav = est.state
        h = nav.health
        return {
            "time_us": self._time_us,
            "mode": self._mode.name,
            "armed": self.armed,
            "landed": v[46] != 0.0,
            "setpoints": {
                "roll_rad": sp.roll_rad,
                "pitch_rad": sp.pitch_rad,
                "yaw_rad": sp.yaw_rad,
                "yaw_rate_rad_s": sp.yaw_rate_rad_s,
                "throttle": sp.throttle,
                "spool_up": sp.spool_up,
                "q_sp": sp.q_sp,
            },
            "q_sp": q_sp,
            "rate_sp_frd_rad_s": rate_sp,
            "rate": {
                "roll": _plain_pid(v, 10),
                "pitch": _plain_pid(v, 19),
                "yaw": _plain_pid(v, 28),
            },
            "attitude": {
                "q_sp": q_sp,
                "error_frd_rad": (v[4], v[5], v[6]),
                "rate_sp_frd_rad_s": rate_sp,
            },
            "altitude": {
                "pos_sp_d_m": alt.pos_sp_d_m,
                "vel_sp_d_m_s": alt._vel_sp,
                "accel_sp_d_m_s2": alt._accel_sp,
                "throttle": alt.throttle,
                "throttle_hover": alt.throttle_hover,
                "vel": vel_pid,
                "accel": acc_pid,
            },
            "position": {
                "pos_sp_ned_m": pos.pos_sp_ne_m,
                "vel_sp_ned_m_s": pos._vel_sp,
                "accel_sp_ned_m_s2": pos._accel_sp,
                "roll_sp_rad": pos._roll,
                "pitch_sp_rad": pos._pitch,
                "vel_n": vn_pid,
                "vel_e": ve_pid,
            },
            "mixer": _mixer_internals(v),
            "motor_cmd_norm": self._outputs.motor_cmd_norm,
            "spool_state": _SPOOL_NAMES[int(v[45])],
            "throttle_hover": alt.throttle_hover,
            "nav": {
                "time_us": nav.time_us,
                "q_wxyz": nav.q_wxyz,
                "euler_rad": nav.euler_rad,
                "omega_frd_rad_s": nav.omega_frd_rad_s,
                "pos_ned_m": nav.pos_ned_m,
                "vel_ned_m_s": nav.vel_ned_m_s,
                "accel_ned_m_s2": nav.accel_ned_m_s2,
                "lat_deg": nav.lat_deg,
                "lon_deg": nav.lon_deg,
                "alt_amsl_m": nav.alt_amsl_m,
                "origin_set": nav.origin_set,
                "health": {
                    "attitude_ok": h.attitude_ok,
                    "horiz_pos_ok": h.horiz_pos_ok,
                    "vert_ok": h.vert_ok,
                    "gps_ok": h.gps_ok,
                    "mag_ok": h.mag_ok,
                },
            },
            "gyro_bias_frd_rad_s": (e[0], e[1], e[2]),
            "accel_bias_ned_m_s2": (e[3], e[4], e[5]),
            "ekf_origin": est.origin,
        }
