"""HIL lockstep server: PX4's `simulator_mavlink` protocol over TCP (default 127.0.0.1:4560).

Two layers:
- `HilSession` — the protocol, sans-I/O: bytes in (`receive`), bytes out (`step`), and the
  lockstep rule `ready()`. Unit-testable without sockets or clocks.
- `HilServer` — the TCP edge: accepts one autopilot at a time, pumps bytes, paces with an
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
import select
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from sim.hil_messages import (
    ActuatorCommand,
    HilDecoder,
    HilEncoder,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
)
from sim.pacing import PacedClock
from sim.sensors import SampleSchedule
from sim.sim_params import SimParamError
from sim.world import SimWorld

DEFAULT_BIND = "127.0.0.1"
DEFAULT_PORT = 4560
BAD_PARAM = "bad_param"

Warn = Callable[[str, str], None]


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
        self._truth = SampleSchedule(rates.truth_hz)
        self._battery = SampleSchedule(rates.battery_hz)
        self._esc = SampleSchedule(rates.esc_hz)
        self.on_speed = on_speed
        self.motor_cmd_norm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.lockstep = False
        self.awaiting_answer = False
        self.handshake = True
        self.last_sensor_us = -1
        self.steps_sent = 0
        self.armed = False
        self.last_sensor_frame = b""
        self.resends = 0
        self._drops_at_step = 0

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
        world = self.world
        if world.held:
            raise RuntimeError(
                f"the world is held at t={world.time_us} us (SIM_STOP_AT); "
                "set SIM_STOP_AT later or to 0 to resume"
            )
        state, readings = world.step(self.motor_cmd_norm)
        t_us = world.time_us
        enc = self.encoder
        out = []
        if readings.gps_updated and readings.gps is not None:
            out.append(enc.hil_gps(readings.gps, t_us))
        if self._truth.due(t_us):
            out.append(enc.hil_state_quaternion(state, t_us, world.sensors.frame))
            out.append(enc.truth_array(state, t_us))
        if self._battery.due(t_us):
            out.append(enc.battery_status(state, world.consumed_mah, world.consumed_j))
        if self._esc.due(t_us):
            out.append(enc.esc_telemetry(state))
        self.last_sensor_frame = enc.hil_sensor(readings)
        out.append(self.last_sensor_frame)
        self.last_sensor_us = t_us
        self._drops_at_step = self.counters.total_dropped()
        self.awaiting_answer = True
        self.steps_sent += 1
        return b"".join(out)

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

    def receive(self, data: bytes) -> bytes:
        """Consume bytes from the autopilot; returns bytes to send back (parameter replies)."""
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
    """TCP listener that serves one autopilot at a time, forever (until `stop()` or a signal).

    `speed`: real-time factor, None = max. `clock` is injected (tests can pass their own).
    """

    def __init__(
        self,
        session: HilSession,
        *,
        bind: str = DEFAULT_BIND,
        port: int = DEFAULT_PORT,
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
        self._listener = socket.create_server((bind, port), reuse_port=False, backlog=4)
        self._listener.setblocking(False)
        self.address = self._listener.getsockname()[:2]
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
        """Print the one line launchers and tests parse."""
        host, port = self.address
        print(f"sim: listening on tcp:{host}:{port}", file=self._out, flush=True)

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

    def close(self) -> None:
        """Close the listener and print the input counters."""
        with contextlib.suppress(OSError):
            self._listener.close()
        c = self.session.counters
        dropped = " ".join(f"{k}={v}" for k, v in sorted(c.dropped.items())) or "none"
        self._say(
            f"stopped at t={self.session.world.time_us / 1e6:.3f} s; "
            f"frames={c.frames} actuator={c.actuator} dropped: {dropped}"
        )

    def _accept(self, timeout_s: float) -> socket.socket | None:
        readable, _, _ = select.select([self._listener], [], [], timeout_s)
        if not readable:
            return None
        try:
            conn, _peer = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        return conn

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

    def _take_or_refuse(self, conn: socket.socket) -> socket.socket | None:
        """A second client knocks: it replaces the current one only if that one has left."""
        try:
            extra, peer = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        try:
            gone = self._current_gone(conn)
        except OSError:
            gone = True
        if gone:
            return extra
        self.refused += 1
        self._say(f"refused a second client from {peer[0]}:{peer[1]} (one autopilot at a time)")
        extra.close()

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

    def _serve(self, conn: socket.socket) -> socket.socket | None:
        """Serve one client until it leaves; returns a client that connected as it left."""
        session = self.session
        successor: socket.socket | None = None
        self.connections += 1
        with contextlib.suppress(OSError):
            peer = conn.getpeername()
            self._say(f"autopilot connected from {peer[0]}:{peer[1]}")
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            conn.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
        conn.settimeout(5.0)  # a client that stops reading for 5 s is dropped
        session.connect()
        if self.reset_on_connect and self.connections > 1:
            session.world.reset_vehicle()
        self.clock.set_speed(self._effective_speed(), session.world.time_us)
        was_lockstep = False
        was_held = False  # a world already held when a client connects is announced
        # One registered poll object for the step loop (no select list built per step).
        poller = select.poll()
        conn_fd, listener_fd = conn.fileno(), self._listener.fileno()
        poller.register(conn_fd, select.POLLIN)
        poller.register(listener_fd, select.POLLIN)
        wall = time.monotonic
        corrupt_since_s: float | None = None
        handshake_until_s = wall() + self.handshake_s
        try:
            while not self._stop:
                timeout_s = 0.2
                if session.handshake and session.awaiting_answer:
                    remaining_s = handshake_until_s - wall()
                    if remaining_s <= 0.0:
                        session.end_handshake()
                        self._say(
                            "no answer to the first HIL_SENSOR; streaming in real time "
                            "until an HIL_ACTUATOR_CONTROLS arrives"
                        )
                        self.clock.reanchor(session.world.time_us)
                    else:
                        timeout_s = min(timeout_s, remaining_s)
                if session.answer_may_be_lost():
                    now_s = wall()
                    if corrupt_since_s is None:
                        corrupt_since_s = now_s
                    if now_s - corrupt_since_s >= self.lockstep_resend_s:
                        conn.sendall(session.resend_sensor())
                        self._say(
                            f"lockstep answer lost to corrupt input; resent HIL_SENSOR "
                            f"t={session.last_sensor_us} (resend #{session.resends})"
                        )
                        corrupt_since_s = None
                    else:
                        timeout_s = min(timeout_s, self.lockstep_resend_s)
                else:
                    corrupt_since_s = None
                if session.world.held != was_held:
                    was_held = self._hold_changed(session.world.held)
                if session.ready():
                    if session.lockstep != was_lockstep:
                        was_lockstep = session.lockstep
                        self.clock.set_speed(self._effective_speed(), session.world.time_us)
                    delay_s = self.clock.delay_s(session.world.time_us + session.world.step_us)
                    if delay_s <= 0.0:
                        conn.sendall(session.step())
                        timeout_s = 0.2 if session.lockstep else 0.0
                    else:
                        timeout_s = min(delay_s, 0.2)
                events = poller.poll(timeout_s * 1000.0)
                if not events:
                    continue
                ready_fds = [fd for fd, _ in events]
                if conn_fd in ready_fds:
                    data = conn.recv(65536)
                    if not data:
                        break
                    reply = session.receive(data)
                    if reply:
                        conn.sendall(reply)
                if listener_fd in ready_fds:
                    successor = self._take_or_refuse(conn)
                    if successor is not None:
                        break
        except (ConnectionError, TimeoutError, OSError) as exc:
            if not isinstance(exc, ConnectionResetError | BrokenPipeError):
                self._say(f"client connection error: {exc!r}")
        finally:
            with contextlib.suppress(OSError):
                conn.close()
            self._say(
                f"autopilot disconnected at t={session.world.time_us / 1e6:.3f} s "
                f"(world {'resets' if self.reset_on_connect else 'keeps its state'} on reconnect)"
            )
        return successor
