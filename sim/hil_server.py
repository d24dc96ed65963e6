"""HIL lockstep server: PX4's `simulator_mavlink` protocol over TCP (default 127.0.0.1:4560),
and optionally a Unix-domain stream socket as well (`sim serve --unix PATH`).

Two layers:
- `HilSession` — the protocol, sans-I/O: bytes in (`receive`), bytes out (`step`), and the
  lockstep rule `ready()`. Unit-testable without sockets or clocks. Its hot path packs every
  frame of a step into one preallocated buffer (`step_frames`): a step is one numba call
  (`sim.lockstep_kernel`: physics, sensors and the frames, packed in place; a GPS step adds
  its HIL_GPS from Python), with the general Python packing kept for the rare turns (a
  diverged state, a refused command) and for the pymavlink reference encoder and signing; it
  decodes the clean lockstep answer without pymavlink objects (`HilDecoder.clean_actuator`);
  anything else goes the general pymavlink way.
- `HilServer` — the socket edge: accepts one autopilot at a time on either socket, pumps bytes
  (per lockstep step: one sendall, one blocking recv_into a preallocated buffer), paces with an
  injected `PacedClock`, handles reconnects and signals.

Protocol, per step (one step = one HIL_SENSOR period, 2500 µs at the default 400 Hz):
1. the world advances one period holding the latest motor command (zero until one arrives);
2. the sim sends, in this order, whatever is due: HIL_GPS (GPS rate), HIL_STATE_QUATERNION and
   DEBUG_FLOAT_ARRAY "TRUTH" (truth rate, 100 Hz; full ground truth, layout
   `sim.hil_messages.TRUTH_FIELDS`), BATTERY_STATUS (10 Hz), ESC_TELEMETRY_1_TO_4 (100 Hz), and
   last the HIL_SENSOR (every step, `id` 0) that closes the step — so an autopilot that bundles
   "everything since the previous HIL_SENSOR" gets this step's GPS with this step's IMU;
3. lockstep: once any HIL_ACTUATOR_CONTROLS with flags bit 0 (LOCKSTEP) has arrived, the sim
   does not take the next step until the *answer* to the last HIL_SENSOR arrived: an
   HIL_ACTUATOR_CONTROLS whose `time_usec` >= that sensor's `time_usec` (PX4 and our fcu stamp
   the answer with the sensor time they run on); `time_usec == 0` also counts, for clients
   without a clock. Older actuator messages still update the command but do not release the step.
   Handshake: a new client's first HIL_SENSOR also waits for an answer (up to `handshake_s`,
   1 s wall), so an autopilot that answers every sensor — ours — is in lockstep from its first
   step and the run is deterministic. A client that stays silent (PX4 needs a sensor stream
   to boot before it answers) then gets sensors paced in real time (x speed; 'max' paces at 1x
   until lockstep, since a non-lockstep client cannot keep up with an unpaced sim).
Stop-at (SIM_STOP_AT / `--stop-at S`): pause the world like Gazebo's pause, at an exact sim time.
After the step that reaches the stop time (its HIL_SENSOR is the last one sent, time_usec = the
stop time) no step is taken, but the server keeps reading the socket and answering PARAM_*;
a PARAM_SET of SIM_STOP_AT to a later time (or 0) resumes, paced from the moment of resuming.
While no client is connected the world is frozen (sim time does not advance). On reconnect the
world keeps its state (the vehicle stays where it was, motors command zero until the new client
answers) unless `reset_on_connect`, which puts it back at the spawn point at rest; sim time
always runs forward. A second client while one is connected is refused (accepted and closed).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import signal
import socket
import stat
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim import lockstep_kernel as K
from sim.hil_codec import frame_plan
from sim.hil_messages import (
    LOCKSTEP_FLAG,
    ActuatorCommand,
    HilDecoder,
    HilEncoder,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
)
from sim.pacing import PacedClock
from sim.sim_params import SimParamError
from sim.world import SimWorld

DEFAULT_BIND = "127.0.0.1"
DEFAULT_PORT = 4560
BAD_PARAM = "bad_param"

Warn = Callable[[str, str], None]

_GPS = mavlink2.MAVLink_hil_gps_message
_STATE_QUATERNION = mavlink2.MAVLink_hil_state_quaternion_message
_FLOAT_ARRAY = mavlink2.MAVLink_debug_float_array_message
_BATTERY = mavlink2.MAVLink_battery_status_message
_ESC = mavlink2.MAVLink_esc_telemetry_1_to_4_message
_SENSOR = mavlink2.MAVLink_hil_sensor_message
_ARMED_FLAG = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
#: Room for every frame one step may send, signed (13 more bytes each) and unsigned.
_STEP_BUFFER_BYTES = 2 * sum(
    frame_plan(cls).max_frame_len + 13
    for cls in (_GPS, _STATE_QUATERNION, _FLOAT_ARRAY, _BATTERY, _ESC, _SENSOR)
)


_lockstep_entry = K.lockstep_entry
_lockstep_pack_entry = K.lockstep_pack_entry
_clean_answer_entry = K.clean_answer_entry
#: Sensor flags that need `SensorSuite.kernel_upkeep` (a noise refill, a full latency ring).
_KERNEL_UPKEEP = 16 | 32  # sim.sensors._F_REFILL | _F_HIST_FULL
_HIST_FULL = 32
_SENSED = 1 | 2 | 4 | 8  # sim.sensors._F_IMU | _F_BARO | _F_MAG | _F_GPS
_RECV_BUFFER_BYTES = 1 << 16
_SEND_TIMEOUT = struct.pack("ll", 5, 0)  # struct timeval: SO_SNDTIMEO of a served client, 5 s
#: SO_RCVTIMEO of a served client: the longest a lockstep step waits in recv for its answer
#: before the serve loop looks at the rest (lost answers, stop requests), as its poll timeout.
_RECV_TIMEOUT = struct.pack("ll", 0, 200_000)
#: Lockstep steps between two looks at the listeners (a second client is refused then).
_LISTENER_CHECK_STEPS = 64


def _period_us(rate_hz: float) -> int:
    """Schedule period of a message rate, integer µs (as sim.sensors.SampleSchedule)."""
    return max(1, round(1e6 / rate_hz))


def _next_due(next_us: int, period_us: int, time_us: int) -> int:
    """The next due time after a message went at `time_us` (due at `next_us`): one period on,
    or, when slots were skipped, one period from now rather than a burst."""
    next_us += period_us
    return next_us if next_us > time_us else time_us + period_us


def stderr_warn(reason: str, detail: str) -> None:
    """Default warning sink: one line on stderr."""
    print(f"sim: warning: {reason}: {detail}", file=sys.stderr, flush=True)


@dataclass(frozen=True, slots=True)
class StreamRates:
    """Rates (Hz) of the messages besides HIL_SENSOR (which goes every step)."""

    truth_hz: float = 100.0
    battery_hz: float = 10.0
    esc_hz: float = 100.0


class HilSession:
    """The simulator side of one autopilot connection, without I/O.

    `receive(data)` parses the autopilot's bytes and returns reply bytes (PARAM_VALUE);
    `ready()` says whether the next step may be taken; `step()` takes it and returns the bytes
    to send. `on_speed(value)` is called when SIM_SPEEDUP changes (0 = max).
    """

    def __init__(
        self,
        world: SimWorld,
        *,
        encoder: HilEncoder | None = None,
        rates: StreamRates | None = None,
        warn: Warn | None = stderr_warn,
        on_speed: Callable[[float], None] | None = None,
    ) -> None:
        self.world = world
        self.encoder = encoder or HilEncoder()
        self._warn = warn
        self.decoder = HilDecoder(warn=warn)
        rates = rates or StreamRates()
        # Schedules as next-due sim times (integer µs), with sim.sensors.SampleSchedule's rule,
        # in one int64 vector the lockstep kernel shares (sim.lockstep_kernel S_* indices);
        # S_EXTRAS_NEXT is the earliest of the three: one compare on most steps.
        sched = self._sched = np.zeros(K.S_N, dtype=np.int64)
        sched[K.S_TRUTH_PERIOD] = _period_us(rates.truth_hz)
        sched[K.S_BATT_PERIOD] = _period_us(rates.battery_hz)
        sched[K.S_ESC_PERIOD] = _period_us(rates.esc_hz)
        self.on_speed = on_speed
        # One preallocated buffer per step: every frame is packed into it in place and the
        # server sends it with one sendall (`step_frames` returns a view of it).
        self._out = bytearray(_STEP_BUFFER_BYTES)
        self._out_view = memoryview(self._out)
        self._kernel_args = self._lockstep_kernel_args()
        self._rx_buf: bytearray | None = None  # the buffer `receive_from` last read
        self._rx_staging = np.zeros(16, dtype=np.float32)
        self._rx_addresses = None
        self.motor_cmd_norm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.lockstep = False
        self.awaiting_answer = False
        self.handshake = True
        self.last_sensor_us = -1
        self.steps_sent = 0
        self.armed = False
        self.resends = 0
        self._drops_at_step = 0

    def _lockstep_kernel_args(self) -> np.ndarray | None:
        """The address vector `sim.lockstep_kernel.lockstep_step` takes for this session, or None
        where steps take the general path (a model without the fast path, the pymavlink
        reference encoder)."""
        world = self.world
        world_arrays = getattr(world, "kernel_arrays", None)  # a stand-in world may lack it
        arrays = world_arrays() if world_arrays is not None else None
        model_arrays = getattr(getattr(world, "model", None), "kernel_arrays", None)
        if arrays is None or model_arrays is None or not self.encoder.lean:
            return None
        model_arrays = model_arrays(world.step_us * 1e-6)
        if model_arrays is None:
            return None
        mem, noise, substeps, substep_s = model_arrays
        view_buf, wst = arrays
        wst[K.W_SUBSTEPS] = substeps
        wst[K.W_SUBSTEP_S] = substep_s
        sysid, compid = self.encoder.ids
        self._sched[K.S_SYSID] = sysid
        self._sched[K.S_COMPID] = compid
        f, ist, hist = world.sensors.kernel_arrays()
        # kept alive here: the kernel reads them by address
        geo = K.geo_vector(world.sensors.frame)
        buf = np.frombuffer(self._out, dtype=np.uint8)
        staging = np.zeros(64, dtype=np.float32)
        self._kernel_arrays = (
            mem, noise, view_buf, f, ist, hist, wst, self._sched, geo, buf, staging,
        )  # fmt: skip
        return K.kernel_addresses(self._kernel_arrays)

    @property
    def counters(self):
        """Input counters (frames, actuator messages, drops by reason)."""
        return self.decoder.counters

    def connect(self) -> None:
        """A new client: forget the previous one's lockstep state, command and partial bytes."""
        self.decoder.reset_stream()
        self.motor_cmd_norm = (0.0, 0.0, 0.0, 0.0)
        self.lockstep = False
        self.awaiting_answer = False
        self.handshake = True
        self.armed = False

    def ready(self) -> bool:
        """True when the next step may be taken.

        Lockstep: the last sensor was answered. Handshake (a new client, nothing received
        yet): the first HIL_SENSOR waits for its answer too, so a client that answers every
        sensor gets a deterministic run from its first step; `end_handshake()` gives up on a
        client that needs a sensor stream first (PX4 starts answering only after it booted).
        Never while the world is held at SIM_STOP_AT.
        """
        if self.world.held:
            return False
        return not (self.awaiting_answer and (self.lockstep or self.handshake))

    def end_handshake(self) -> None:
        """Stop waiting for the first answer; stream sensors in real time until lockstep."""
        self.handshake = False

    def step(self) -> bytes:
        """Advance the world one step and return this step's messages (HIL_SENSOR last).

        RuntimeError while the world is held at SIM_STOP_AT (check `ready()` first).
        """
        return bytes(self.step_frames())

    def step_frames(self) -> memoryview:
        """`step()` without the copy: a view of the step buffer, valid until the next step.

        The server's hot path: every frame is packed in place into one preallocated buffer
        (`HilEncoder.write`), sent with one sendall.
        """
        world = self.world
        if world.held:
            raise RuntimeError(
                f"the world is held at t={world.time_us} us (SIM_STOP_AT); "
                "set SIM_STOP_AT later or to 0 to resume"
            )
        enc = self.encoder
        addresses = self._kernel_args
        if addresses is not None and world.sensors._hist is not self._kernel_arrays[5]:
            addresses = self._kernel_args = self._lockstep_kernel_args()  # a sample elsewhere
        if addresses is not None and enc.lean and not enc.signing:
            c0, c1, c2, c3 = self.motor_cmd_norm
            t_us = world.time_us + world.step_us
            try:
                r = _lockstep_entry(addresses, c0, c1, c2, c3, t_us, enc.seq)
                if r == K.NEED_NOISE:  # the physics noise block ran out: as advance_fast does
                    world.model.refill_noise()
                    r = _lockstep_entry(addresses, c0, c1, c2, c3, t_us, enc.seq)
            except (TypeError, ValueError):  # not 4 plain numbers: the general path checks
                r = K.NOT_STEPPED
            if r >= 0 or r <= K.SLOW:
                world.steps += 1
                if r < 0:  # a GPS step: its HIL_GPS from the reading, then the rest in the kernel
                    flags = K.SLOW - r
                    readings = world.sensors.readings_after(flags, *world.kernel_imu(), t_us)
                    gps = readings.gps
                    off = 0
                    if gps is not None:
                        fields = enc.hil_gps_fields(gps, t_us)
                        off = enc.write(_GPS, fields, self._out, self._out_view, 0)
                    # (readings_after did this sample's upkeep: the ring may have grown)
                    r = _lockstep_pack_entry(addresses, t_us, enc.seq, off, flags & _SENSED)
                    if flags & _HIST_FULL:
                        self._kernel_args = self._lockstep_kernel_args()
                flags = r & K.FLAGS_MASK
                if flags & _KERNEL_UPKEEP:
                    world.sensors.kernel_upkeep(flags)
                    self._kernel_args = self._lockstep_kernel_args()  # the ring may have grown
                enc.seq = (r >> K.SEQ_SHIFT) & 0xFF
                self.last_sensor_us = t_us
                self._drops_at_step = self.decoder.counters.drops
                self.awaiting_answer = True
                self.steps_sent += 1
                return self._out_view[: r >> K.END_SHIFT]
            if r == K.DIVERGED:  # stepped, not sampled: the world resets; packed here
                world.steps += 1
                return self._pack(*world.kernel_diverged())
        return self._pack(*world.step(self.motor_cmd_norm))

    def _pack(self, state, readings) -> memoryview:
        """Pack a step's frames (the general path) into the step buffer; returns the view."""
        t_us = readings.time_us  # = world.time_us
        enc = self.encoder
        view = self._out_view
        off = 0
        if readings.gps_updated and readings.gps is not None:
            off = enc.write(_GPS, enc.hil_gps_fields(readings.gps, t_us), self._out, view, off)
        sched = self._sched
        if t_us >= sched[K.S_EXTRAS_NEXT]:  # 3 of 4 steps carry only the HIL_SENSOR
            off = self._write_extras(state, t_us, off)
        sched[K.S_SENSOR_START] = off
        off = enc.write_hil_sensor(readings, self._out, view, off)
        sched[K.S_SENSOR_END] = off
        self.last_sensor_us = t_us
        self._drops_at_step = self.decoder.counters.drops
        self.awaiting_answer = True
        self.steps_sent += 1
        return view[:off]

    def _write_extras(self, state, t_us: int, off: int) -> int:
        """The truth (HIL_STATE_QUATERNION + TRUTH), BATTERY_STATUS and ESC frames due at
        `t_us`, in that order, written at `off`; returns the end."""
        world = self.world
        enc = self.encoder
        buf = self._out
        view = self._out_view
        sched = self._sched
        truth_next, truth_period, batt_next, batt_period, esc_next, esc_period = sched[:6].tolist()
        truth_due = t_us >= truth_next
        esc_due = t_us >= esc_next
        g = enc.gather(state) if truth_due or esc_due else None  # one read of the state
        if truth_due:
            truth_next = _next_due(truth_next, truth_period, t_us)
            frame = world.sensors.frame
            off = enc.write_state_quaternion(state, t_us, frame, buf, view, off, g)
            off = enc.write_truth(state, t_us, buf, view, off, g)
        if t_us >= batt_next:
            batt_next = _next_due(batt_next, batt_period, t_us)
            fields = enc.battery_status_fields(state, world.consumed_mah, world.consumed_j)
            off = enc.write(_BATTERY, fields, buf, view, off)
        if esc_due:
            esc_next = _next_due(esc_next, esc_period, t_us)
            off = enc.write_esc_telemetry(state, buf, view, off, g)
        sched[K.S_TRUTH_NEXT] = truth_next
        sched[K.S_BATT_NEXT] = batt_next
        sched[K.S_ESC_NEXT] = esc_next
        sched[K.S_EXTRAS_NEXT] = min(truth_next, batt_next, esc_next)
        return off

    @property
    def last_sensor_frame(self) -> bytes:
        """The HIL_SENSOR frame of the latest step (b"" before the first)."""
        start, end = self._sched[K.S_SENSOR_START : K.S_SENSOR_END + 1].tolist()
        return bytes(self._out[start:end])

    def answer_may_be_lost(self) -> bool:
        """True while waiting for an answer and corrupt input may have swallowed it.

        A corrupt frame start can swallow the bytes of the answer after it (MAVLink resyncs only
        at the next frame), which would stall lockstep forever. Two signs: a drop counted since
        the last sensor was sent, or a partial frame pending in the decoder — a bogus length
        byte holds the answer as its payload and counts no drop until that many bytes arrived,
        which an autopilot that only answers sensors never sends. On a clean link a partial
        frame is pending only between two TCP reads, so the server, which re-sends only after
        this stayed True for `lockstep_resend_s` of wall time, does not re-send there.
        """
        if not (self.lockstep and self.awaiting_answer):
            return False
        return self.counters.total_dropped() > self._drops_at_step or self.decoder.pending_bytes > 0

    def resend_sensor(self) -> bytes:
        """The last HIL_SENSOR again (same time_usec), to ask for a lost answer; counted."""
        self.resends += 1
        self._drops_at_step = self.counters.total_dropped()
        return self.last_sensor_frame

    def receive(self, data: bytes | bytearray | memoryview) -> bytes:
        """Consume bytes from the autopilot; returns bytes to send back (parameter replies).

        Fast path: one clean HIL_ACTUATOR_CONTROLS (the lockstep answer, what almost every read
        holds) is decoded without a parser or event objects; anything else goes through
        `HilDecoder.feed`. `data` may be a view of the server's receive buffer.
        """
        answer = self.decoder.clean_actuator(data)
        if answer is not None:
            time_us, self.motor_cmd_norm, flags, mode = answer
            self.handshake = False
            self.armed = bool(mode & _ARMED_FLAG)
            if flags & LOCKSTEP_FLAG:
                self.lockstep = True
            if self.awaiting_answer and (time_us >= self.last_sensor_us or time_us == 0):
                self.awaiting_answer = False
            return b""
        if type(data) is not bytes:
            data = bytes(data)
        replies: list[bytes] = []
        for event in self.decoder.feed(data):
            if isinstance(event, ActuatorCommand):
                self._actuator(event)
            elif isinstance(event, ParamRequestList):
                params = self.world.params
                for i, name in enumerate(params.names()):
                    replies.append(self._param_value(name, i))
            elif isinstance(event, ParamRequestRead):
                replies.extend(self._param_read(event))
            elif isinstance(event, ParamSet):
                replies.extend(self._param_set(event))
        return b"".join(replies)

    def receive_from(self, buf: bytearray, n: int) -> bytes:
        """`receive(buf[:n])` with the lockstep answer decoded where it landed: one numba call
        (`sim.lockstep_kernel.clean_answer`) reads the server's receive buffer `buf` in place
        (the same values and checks as `HilDecoder.clean_actuator`); anything else goes
        through `receive`."""
        if buf is not self._rx_buf:
            self._rx_addresses = K.rx_addresses(buf, self._rx_staging)
            self._rx_buf = buf  # kept alive here: the kernel reads it by address
        time_us, c0, c1, c2, c3, lockstep, mode = _clean_answer_entry(self._rx_addresses, n)
        decoder = self.decoder
        if time_us < 0 or decoder.pending_bytes:
            return self.receive(memoryview(buf)[:n])
        counters = decoder.counters
        counters.frames += 1
        counters.actuator += 1
        self.motor_cmd_norm = (c0, c1, c2, c3)
        self.handshake = False
        self.armed = bool(mode & _ARMED_FLAG)
        if lockstep:
            self.lockstep = True
        if self.awaiting_answer and (time_us >= self.last_sensor_us or time_us == 0):
            self.awaiting_answer = False
        return b""

    def _actuator(self, cmd: ActuatorCommand) -> None:
        self.handshake = False
        self.motor_cmd_norm = cmd.motor_cmd_norm
        self.armed = cmd.armed
        if cmd.lockstep:
            self.lockstep = True
        if self.awaiting_answer and (cmd.time_us >= self.last_sensor_us or cmd.time_us == 0):
            self.awaiting_answer = False

    def _param_value(self, name: str, index: int) -> bytes:
        params = self.world.params
        return self.encoder.param_value(name, params.get(name), len(params), index)

    def _bad_param(self, detail: str) -> list[bytes]:
        if self.counters.drop(BAD_PARAM) and self._warn is not None:
            self._warn(BAD_PARAM, detail)
        return []

    def _param_read(self, req: ParamRequestRead) -> list[bytes]:
        params = self.world.params
        try:
            name = params.name_at(req.index) if req.index >= 0 else req.name
            index = params.index_of(name)
        except SimParamError as exc:
            return self._bad_param(str(exc))
        return [self._param_value(name, index)]

    def _param_set(self, req: ParamSet) -> list[bytes]:
        params = self.world.params
        try:
            index = params.index_of(req.name)
        except SimParamError as exc:
            return self._bad_param(str(exc))
        try:
            value = self.world.set_param(req.name, req.value)
        except SimParamError as exc:
            self._bad_param(str(exc))
            return [self._param_value(req.name, index)]  # the unchanged value
        if req.name == "SIM_SPEEDUP" and self.on_speed is not None:
            self.on_speed(value)
        return [self._param_value(req.name, index)]


class _Shutdown(Exception):
    """Raised from the signal handler to leave the serve loop cleanly."""


class HilServer:
    """HIL listener (TCP, and a Unix stream socket if asked) that serves one autopilot at a time,
    forever (until `stop()` or a signal).

    `speed`: real-time factor, None = max. `clock` is injected (tests can pass their own).
    `unix_path`: also listen on a Unix-domain stream socket at this path (a private link to an
    autopilot on the same machine, cheaper than loopback TCP); the first autopilot to connect on
    either is served, with the same byte stream, lockstep and reconnect rules. The path is
    unlinked at `close()`; a path that exists and is not a socket is refused (ValueError), as
    is a socket another live server listens on (OSError EADDRINUSE).
    """

    def __init__(
        self,
        session: HilSession,
        *,
        bind: str = DEFAULT_BIND,
        port: int = DEFAULT_PORT,
        unix_path: str | None = None,
        speed: float | None = 1.0,
        clock: PacedClock | None = None,
        reset_on_connect: bool = False,
        lockstep_resend_s: float = 1.0,
        handshake_s: float = 1.0,
        out=sys.stdout,
        log=sys.stderr,
    ) -> None:
        self.session = session
        self.speed = speed
        self.clock = clock or PacedClock(self._effective_speed())
        self.reset_on_connect = reset_on_connect
        self.lockstep_resend_s = lockstep_resend_s
        self.handshake_s = handshake_s
        self._out = out
        self._log = log
        self._stop = False
        self.connections = 0
        self.refused = 0
        self.unix_path: str | None = None
        self._unix_listener: socket.socket | None = None
        self._unix_inode: tuple[int, int, int] | None = None
        if unix_path is not None:
            self._unix_listener = _unix_listener(unix_path)  # first: a bad path fails early
            self.unix_path = unix_path
            st = os.stat(unix_path)
            self._unix_inode = _file_identity(st)  # unlink only our own socket file
        try:
            self._listener = socket.create_server((bind, port), reuse_port=False, backlog=4)
        except OSError:
            self._close_unix()
            raise
        self._listener.setblocking(False)
        self.address = self._listener.getsockname()[:2]
        self._listeners = [self._listener]
        if self._unix_listener is not None:
            self._listeners.append(self._unix_listener)
        self._rbuf = bytearray(_RECV_BUFFER_BYTES)  # every read lands here (recv_into)
        session.on_speed = self._speed_param

    def _effective_speed(self) -> float | None:
        if self.session.lockstep:
            return self.speed
        return self.speed if self.speed is not None else 1.0

    def _speed_param(self, value: float) -> None:
        self.speed = None if value <= 0.0 else float(value)
        self.clock.set_speed(self._effective_speed(), self.session.world.time_us)

    def _say(self, text: str) -> None:
        print(f"sim: {text}", file=self._log, flush=True)

    def announce(self) -> None:
        """Print the lines launchers and tests parse (tcp first; unix next, if listening)."""
        host, port = self.address
        print(f"sim: listening on tcp:{host}:{port}", file=self._out, flush=True)
        if self.unix_path is not None:
            print(f"sim: listening on unix:{self.unix_path}", file=self._out, flush=True)

    def stop(self) -> None:
        """Ask the serve loop to return (safe from signal handlers and other threads)."""
        self._stop = True

    def install_signal_handlers(self) -> None:
        """SIGINT/SIGTERM -> leave the loop and return normally (exit status 0)."""

        def handler(signum: int, frame: object) -> None:
            if self._stop:  # a second signal (Ctrl-C to the group, then the launcher's SIGTERM)
                return  # must not interrupt the orderly close
            self._stop = True
            raise _Shutdown

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)

    def serve_forever(self) -> None:
        """Accept and serve clients until stopped; always closes the sockets."""
        try:
            conn = None
            while not self._stop:
                if conn is None:
                    conn = self._accept(timeout_s=0.2)
                if conn is not None:
                    conn = self._serve(conn)  # the next client if it arrived as this one left
        except _Shutdown:
            pass
        finally:
            self.close()

    def _close_unix(self) -> None:
        if self._unix_listener is None:
            return
        with contextlib.suppress(OSError):
            self._unix_listener.close()
        self._unix_listener = None
        if self.unix_path is not None:
            with contextlib.suppress(OSError):
                st = os.lstat(self.unix_path)
                if stat.S_ISSOCK(st.st_mode) and _file_identity(st) == self._unix_inode:
                    os.unlink(self.unix_path)

    def close(self) -> None:
        """Close the listeners (unlinking the Unix socket) and print the input counters."""
        with contextlib.suppress(OSError):
            self._listener.close()
        self._close_unix()
        c = self.session.counters
        dropped = " ".join(f"{k}={v}" for k, v in sorted(c.dropped.items())) or "none"
        self._say(
            f"stopped at t={self.session.world.time_us / 1e6:.3f} s; "
            f"frames={c.frames} actuator={c.actuator} dropped: {dropped}"
        )

    def _accept_on(self, listener: socket.socket) -> socket.socket | None:
        try:
            conn, _peer = listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        return conn

    def _accept(self, timeout_s: float) -> socket.socket | None:
        readable, _, _ = select.select(self._listeners, [], [], timeout_s)
        for listener in readable:
            conn = self._accept_on(listener)
            if conn is not None:
                return conn
        return None

    def _current_gone(self, conn: socket.socket) -> bool:
        """Drain what the current client sent; True if it has closed its end."""
        while True:
            readable, _, _ = select.select([conn], [], [], 0.0)
            if not readable:
                return False
            data = conn.recv(65536)
            if not data:
                return True
            reply = self.session.receive(data)
            if reply:
                conn.sendall(reply)

    def _take_or_refuse(self, conn: socket.socket, listener: socket.socket) -> socket.socket | None:
        """A second client knocks: it replaces the current one only if that one has left."""
        extra = self._accept_on(listener)
        if extra is None:
            return None
        try:
            gone = self._current_gone(conn)
        except OSError:
            gone = True
        if gone:
            return extra
        self.refused += 1
        self._say(f"refused a second client from {_peer_text(extra)} (one autopilot at a time)")
        extra.close()
        return None

    def _hold_changed(self, held: bool) -> bool:
        """Say so when the world starts or stops holding at SIM_STOP_AT; re-anchor pacing."""
        t_s = self.session.world.time_us / 1e6
        if held:
            self._say(f"holding at t={t_s:.6f} s (SIM_STOP_AT); set it later or to 0 to resume")
        else:
            stop_us = self.session.world.stop_at_us
            until = f"until t={stop_us / 1e6:.6f} s" if stop_us else "(no stop time)"
            self._say(f"resumed at t={t_s:.6f} s {until}")
            self.clock.reanchor(self.session.world.time_us)
        return held

    def _configure(self, conn: socket.socket) -> None:
        """Socket options of a served client: no Nagle on TCP, 1 MiB buffers, blocking I/O
        with a 5 s kernel send timeout (a client that stops reading for 5 s is dropped) and a
        200 ms receive timeout (the lockstep wait for an answer, `_lockstep_run`)."""
        if conn.family != socket.AF_UNIX:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            conn.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
        # Blocking, without Python's socket timeout: with one, every send and recv polls first
        # (two more system calls per step). The kernel's own timeouts bound the waits instead:
        # a lockstep step waits for its answer in recv_into (SO_RCVTIMEO), other reads happen
        # after poll() said readable.
        conn.setblocking(True)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, _SEND_TIMEOUT)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _RECV_TIMEOUT)

    def _lockstep_run(self, conn: socket.socket, clock: PacedClock) -> bool:
        """Lockstep steps back to back while each is due at once: per step one sendall and one
        blocking recv_into (the answer; SO_RCVTIMEO bounds the wait), no poll.

        Returns False if the client closed the connection, True when the loop must look
        again: the next step is not due yet (paced: returns right after sending, so the
        caller's sleep until the step is due is the one wake-up), the session is not ready
        (no answer yet, corrupt input, SIM_STOP_AT), lockstep or the speed changed, a stop was
        asked, or `_LISTENER_CHECK_STEPS` steps went by (a second client knocking is answered
        by the caller's poll).
        """
        session = self.session
        world = session.world
        step_frames = session.step_frames
        receive_from = session.receive_from
        sendall = conn.sendall
        recv_into = conn.recv_into
        rbuf = self._rbuf
        # Unpaced stays unpaced: the speed changes only through lockstep (the loop ends when
        # it does) or a SIM_SPEEDUP PARAM_SET (its PARAM_VALUE reply ends the loop too).
        paced = clock.speed is not None
        step_us = world.step_us
        for _ in range(_LISTENER_CHECK_STEPS):
            sendall(step_frames())
            if paced and clock.delay_s(world.time_us + step_us) > 0.0:
                # the next step is not due yet: the caller sleeps until it is, then reads the
                # answer (one wake-up per pacing quantum, not one for the answer and one more)
                return True
            try:
                n = recv_into(rbuf)
            except (BlockingIOError, InterruptedError):  # no answer within the receive timeout
                return True
            if not n:
                return False
            reply = receive_from(rbuf, n)
            if reply:
                sendall(reply)
                return True
            # ready() in lockstep: answered and not held at SIM_STOP_AT
            if session.awaiting_answer or world.held or self._stop or not session.lockstep:
                return True
        return True

    def _serve(self, conn: socket.socket) -> socket.socket | None:
        """Serve one client until it leaves; returns a client that connected as it left.

        Lockstep steps that are due at once (`--speed max`, or within a pacing quantum) run
        in `_lockstep_run`: two system calls per step, one sendall of the step's frames and
        one blocking recv_into the preallocated buffer for the answer; a zero-timeout poll of
        every socket (a second client, anything else) after at most `_LISTENER_CHECK_STEPS`
        of them. Otherwise (paced: a sleep until the step is due comes first, see below) one
        poll waits for the answer, a second client or the timeout, then one recv_into.
        Everything that is not the step (handshake, lost answers, SIM_STOP_AT) is looked at
        only while the session is not ready.
        """
        session = self.session
        world = session.world
        clock = self.clock
        successor: socket.socket | None = None
        self.connections += 1
        self._say(f"autopilot connected from {_peer_text(conn)}")
        self._configure(conn)
        session.connect()
        if self.reset_on_connect and self.connections > 1:
            world.reset_vehicle()
        clock.set_speed(self._effective_speed(), world.time_us)
        was_lockstep = False
        was_held = False  # a world already held when a client connects is announced
        # One registered poll object for the step loop (no select list built per step).
        poller = select.poll()
        conn_fd = conn.fileno()
        poller.register(conn_fd, select.POLLIN)
        by_fd = {}
        for listener in self._listeners:
            poller.register(listener.fileno(), select.POLLIN)
            by_fd[listener.fileno()] = listener
        poll = poller.poll
        recv_into = conn.recv_into
        sendall = conn.sendall
        rbuf = self._rbuf
        wall = time.monotonic
        corrupt_since_s: float | None = None
        handshake_until_s = wall() + self.handshake_s
        try:
            while not self._stop:
                timeout_ms = 200.0
                if session.ready():
                    corrupt_since_s = None
                    if was_held:
                        was_held = self._hold_changed(False)
                    if session.lockstep != was_lockstep:
                        was_lockstep = session.lockstep
                        clock.set_speed(self._effective_speed(), world.time_us)
                    delay_s = clock.delay_s(world.time_us + world.step_us)
                    if delay_s <= 0.0:
                        if session.lockstep:
                            if not self._lockstep_run(conn, clock):
                                return None  # the client closed the connection
                        else:
                            sendall(session.step_frames())
                        timeout_ms = 0.0  # look at every socket now, then go on
                    else:
                        timeout_ms = min(delay_s, 0.2) * 1000.0
                else:
                    if session.lockstep and session.awaiting_answer and not world.held:
                        # Paced lockstep: sleep until the next step is due before looking for
                        # the answer, so the process wakes once per step (answer and deadline
                        # together), not twice: each wake-up from idle costs a cold cache.
                        pace_s = clock.delay_s(world.time_us + world.step_us)
                        if pace_s > 0.0:
                            time.sleep(min(pace_s, 0.2))
                    if session.handshake and session.awaiting_answer:
                        remaining_s = handshake_until_s - wall()
                        if remaining_s <= 0.0:
                            session.end_handshake()
                            self._say(
                                "no answer to the first HIL_SENSOR; streaming in real time "
                                "until an HIL_ACTUATOR_CONTROLS arrives"
                            )
                            clock.reanchor(world.time_us)
                            timeout_ms = 0.0
                        else:
                            timeout_ms = min(200.0, remaining_s * 1000.0)
                    if session.answer_may_be_lost():
                        now_s = wall()
                        if corrupt_since_s is None:
                            corrupt_since_s = now_s
                        if now_s - corrupt_since_s >= self.lockstep_resend_s:
                            sendall(session.resend_sensor())
                            self._say(
                                f"lockstep answer lost to corrupt input; resent HIL_SENSOR "
                                f"t={session.last_sensor_us} (resend #{session.resends})"
                            )
                            corrupt_since_s = None
                        else:
                            timeout_ms = min(timeout_ms, self.lockstep_resend_s * 1000.0)
                    else:
                        corrupt_since_s = None
                    if world.held != was_held:
                        was_held = self._hold_changed(world.held)
                        timeout_ms = 0.0
                events = poll(timeout_ms)
                for fd, _event in events:
                    if fd == conn_fd:
                        n = recv_into(rbuf)
                        if not n:
                            return None
                        reply = session.receive_from(rbuf, n)
                        if reply:
                            sendall(reply)
                    else:
                        successor = self._take_or_refuse(conn, by_fd[fd])
                        if successor is not None:
                            return successor
        except (ConnectionError, TimeoutError, OSError) as exc:
            if not isinstance(exc, ConnectionResetError | BrokenPipeError):
                self._say(f"client connection error: {exc!r}")
        finally:
            with contextlib.suppress(OSError):
                conn.close()
            self._say(
                f"autopilot disconnected at t={world.time_us / 1e6:.3f} s "
                f"(world {'resets' if self.reset_on_connect else 'keeps its state'} on reconnect)"
            )
        return successor


def _peer_text(conn: socket.socket) -> str:
    """'127.0.0.1:50312' for TCP, 'unix:PATH' for a Unix socket client."""
    try:
        if conn.family == socket.AF_UNIX:
            return f"unix:{conn.getsockname()}"
        peer = conn.getpeername()
    except OSError:
        return "a client that already left"
    return f"{peer[0]}:{peer[1]}"


def _file_identity(st: os.stat_result) -> tuple[int, int, int]:
    """Device, inode and change time: tells our socket file from a later one at the same path
    (inode numbers are reused at once on tmpfs)."""
    return st.st_dev, st.st_ino, st.st_ctime_ns


def _unix_listener(path: str) -> socket.socket:
    """A listening Unix stream socket at `path`.

    A stale socket file (no server behind it: connecting is refused) is replaced; a path that
    exists and is not a socket is refused with ValueError, a socket with a live server behind
    it with OSError(EADDRINUSE), so a second sim never steals the first one's link.
    """
    if not hasattr(socket, "AF_UNIX"):
        raise ValueError("Unix-domain sockets are not available on this platform")
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        mode = None
    if mode is not None:
        if not stat.S_ISSOCK(mode):
            raise ValueError(f"{path} exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.settimeout(1.0)
            probe.connect(path)
        except (ConnectionRefusedError, FileNotFoundError):
            os.unlink(path)  # stale: left by a process that did not clean up
        except OSError:
            pass  # not connectable for another reason: bind() below says why
        else:
            raise OSError(errno.EADDRINUSE, f"another server listens on {path}")
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(path)
        sock.listen(4)
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock
