"""ArduPilot JSON SITL face of the sim: `arducopter --model JSON:127.0.0.1` flies our physics.

Two layers:
- `JsonLockstep` (no sockets, no clock): one physics step of 1 / frame_rate seconds per new
  servo packet, one JSON state line back. frame_count rules follow ArduPilot's own JSON
  examples: the same frame_count again is a duplicate (ignored: no step, no reply); a
  smaller one means SITL restarted (the vehicle is reset to the spawn point at time 0, then
  stepped); a jump forward means frames were lost (counted, then one step as usual:
  ArduPilot's clock advances by our timestamp, so nothing is skipped on its side). Bad
  packets (size, magic, frame_rate 0) are counted and ignored. A step that diverges (NaN
  state or a body rate past `sim.world.BODY_RATE_LIMIT_RAD_S`, the same guard as the HIL
  world) resets the vehicle to spawn while the timestamp runs on, is counted in `diverged`
  and reported through `on_divergence` (default: one stderr line), so no NaN reaches the wire.
- `JsonServer`: UDP on 127.0.0.1:9002 by default, replies to whoever sent the packet,
  paces replies with `--speed` (1 = real time, max = as fast as ArduPilot asks). ArduPilot
  re-sends the same frame after 1 s without an answer; if that happens the last reply is
  sent again (`resent`), so a lost datagram cannot deadlock the lockstep.

PWM 1000..2000 us on servo channels 1..4 drive motors 1..4 (ArduCopter quad X order).
"""

from __future__ import annotations

import math
import select
import signal
import socket
import sys
import time
from dataclasses import dataclass

import numpy as np

from sim.ardupilot_json import JsonSitlError, encode_state, parse_servo_packet, pwm_to_motor_cmd
from sim.pacing import PacedClock
from sim.world import report_divergence_to_stderr, reset_to_spawn, state_diverged

RESEND_AFTER_S = 0.5  # a duplicate this long after our last reply: that reply was lost
POLL_S = 0.2  # how often the server loop checks for a stop request


@dataclass(slots=True)
class JsonStats:
    """Counters of one JSON session (printed when the server stops)."""

    frames: int = 0  # physics steps taken (= replies built)
    duplicates: int = 0  # packets with the previous frame_count, ignored
    missed: int = 0  # frame_count gaps (frames ArduPilot sent that never arrived)
    resets: int = 0  # frame_count went backwards: SITL restarted, vehicle reset
    bad: int = 0  # packets that are not servo packets, ignored
    resent: int = 0  # last reply re-sent because ArduPilot re-sent its frame
    diverged: int = 0  # steps whose physics diverged: vehicle reset to spawn, time ran on

    def summary(self) -> str:
        """One line: every counter."""
        return (
            f"frames {self.frames}, duplicates {self.duplicates}, missed {self.missed}, "
            f"resets {self.resets}, bad {self.bad}, resent {self.resent}, "
            f"diverged {self.diverged}"
        )


class JsonLockstep:
    """Servo packet in -> one physics step -> JSON state line out. No I/O, no clock.

    `model` is a `sim.physics.VehicleModel`; `spawn_alt_m` / `spawn_motors_stopped` say how
    it is put back when ArduPilot restarts or the physics diverges. `on_divergence(time_us,
    count)` is called after each diverged step (None = silent). `last_event` names what the
    last packet did: "step", "diverged", "duplicate", "bad" (with `last_error`).
    """

    def __init__(
        self,
        model,
        *,
        spawn_alt_m: float = 0.0,
        spawn_motors_stopped: bool = False,
        on_divergence=report_divergence_to_stderr,
    ) -> None:
        self.model = model
        self.spawn_alt_m = float(spawn_alt_m)
        self.spawn_motors_stopped = bool(spawn_motors_stopped)
        self.on_divergence = on_divergence
        self.stats = JsonStats()
        self.last_frame: int | None = None
        self.last_event = ""
        self.last_error = ""
        self._cmd = np.zeros(4)
        self._reset_vehicle()
        self.view = model.view()
        self._rate_hz = 0
        self._dt_s = 0.0
        self._time_offset_s = 0.0  # sim time before the last divergence reset, s

    @property
    def time_s(self) -> float:
        """Sim time of the last reply (the JSON timestamp), s: physics time plus the time run
        before any divergence reset, so it never goes back unless ArduPilot restarts."""
        return self._time_offset_s + self.view.time_s

    def _reset_vehicle(self) -> None:
        reset_to_spawn(self.model, self.spawn_alt_m, motors_stopped=self.spawn_motors_stopped)
        self._time_offset_s = 0.0

    def handle(self, data: bytes) -> bytes | None:
        """Process one datagram; the state line to send back, or None (duplicate or bad)."""
        try:
            pkt = parse_servo_packet(data)
        except JsonSitlError as exc:
            self.stats.bad += 1
            self.last_event = "bad"
            self.last_error = str(exc)
            return None
        last = self.last_frame
        if last is not None:
            if pkt.frame_count == last:
                self.stats.duplicates += 1
                self.last_event = "duplicate"
                return None
            if pkt.frame_count < last:
                self.stats.resets += 1
                self._reset_vehicle()
            elif pkt.frame_count > last + 1:
                self.stats.missed += pkt.frame_count - last - 1
        self.last_frame = pkt.frame_count
        if pkt.frame_rate_hz != self._rate_hz:
            self._rate_hz = pkt.frame_rate_hz
            self._dt_s = 1.0 / pkt.frame_rate_hz
        pwm_to_motor_cmd(pkt.pwm_us, self._cmd)
        time_before_s = self.time_s
        self.model.advance_fast(self._cmd, self._dt_s, out=self.view.buf)
        self.stats.frames += 1
        self.last_event = "step"
        if state_diverged(self.view):
            self._reset_after_divergence(time_before_s + self._dt_s)
        return encode_state(self.view, timestamp_s=self.time_s)

    def _reset_after_divergence(self, time_s: float) -> None:
        """Spawn the vehicle again after a diverged step that ended at sim time `time_s`."""
        reset_to_spawn(self.model, self.spawn_alt_m, motors_stopped=self.spawn_motors_stopped)
        self.model.outputs_into(self.view.buf)
        self._time_offset_s = time_s - self.view.time_s
        self.stats.diverged += 1
        self.last_event = "diverged"
        if self.on_divergence is not None:
            self.on_divergence(int(round(time_s * 1e6)), self.stats.diverged)


class JsonServer:
    """UDP server around a `JsonLockstep`: reply to the sender, paced by `clock`."""

    def __init__(
        self,
        session: JsonLockstep,
        *,
        bind: str = "127.0.0.1",
        port: int = 9002,
        clock: PacedClock | None = None,
    ) -> None:
        self.session = session
        self.clock = clock if clock is not None else PacedClock(None)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((bind, port))
        except OSError:
            self._sock.close()
            raise
        self._stop = False
        self._last_reply: bytes | None = None
        self._last_reply_wall_s = 0.0
        self._anchored = False

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound (port 0 picks a free one)."""
        host, port = self._sock.getsockname()[:2]
        return host, port

    def announce(self) -> None:
        """Print the line launchers and tests parse (stdout), then a hint for ArduPilot."""
        host, port = self.address
        print(f"sim: listening on udp:{host}:{port}", file=sys.stdout, flush=True)
        print(
            f"sim: start ArduPilot with --model JSON:{host} (it sends to port {port})",
            file=sys.stderr,
            flush=True,
        )

    def stop(self) -> None:
        """Ask `serve_forever` to return (safe from a signal handler)."""
        self._stop = True

    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM end `serve_forever` cleanly."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop())

    def serve_forever(self) -> None:
        """Answer servo packets until `stop()`; closes the socket and prints the counters."""
        try:
            while not self._stop:
                ready, _, _ = select.select([self._sock], [], [], POLL_S)
                if ready:
                    self._serve_one()
        finally:
            self._sock.close()
            print(f"sim: json: {self.session.stats.summary()}", file=sys.stderr, flush=True)

    def _serve_one(self) -> None:
        try:
            data, addr = self._sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # e.g. ICMP port unreachable from a client that went away
        session = self.session
        resets_before = session.stats.resets
        reply = session.handle(data)
        now = time.monotonic()
        if reply is None:
            if (
                session.last_event == "duplicate"
                and self._last_reply is not None
                and now - self._last_reply_wall_s >= RESEND_AFTER_S
            ):
                session.stats.resent += 1
                self._send(self._last_reply, addr, now)
            return
        sim_us = int(round(session.time_s * 1e6))
        if not self._anchored or session.stats.resets != resets_before:
            self.clock.reanchor(sim_us)
            self._anchored = True
        delay = self.clock.delay_s(sim_us)
        if delay > 0.0:
            time.sleep(delay)
        self._send(reply, addr, time.monotonic())

    def _send(self, reply: bytes, addr, now: float) -> None:
        try:
            self._sock.sendto(reply, addr)
        except OSError:
            return
        self._last_reply = reply
        self._last_reply_wall_s = now


def cmd_json(args) -> int:
    """`sim json`: build the model and serve ArduPilot's JSON interface until SIGINT/SIGTERM."""
    from sim.cli import _fail, _load_airframe
    from sim.physics import EnvironmentConfig, VehicleModel

    try:
        airframe = _load_airframe(args.airframe, args.force_airframe)
    except SystemExit as exc:
        print(exc, file=sys.stderr, flush=True)
        return 2
    try:
        model = VehicleModel(
            airframe,
            environment=EnvironmentConfig(home_alt_amsl_m=float(args.home.alt_amsl_m)),
            seed=args.seed,
            spawn_alt_m=args.spawn_alt,
            physics_rate_hz=args.physics_rate,
        )
        session = JsonLockstep(
            model,
            spawn_alt_m=args.spawn_alt,
            spawn_motors_stopped=args.spawn_motors == "stopped",
        )
    except ValueError as exc:
        return _fail(str(exc))
    try:
        server = JsonServer(
            session,
            bind=args.bind,
            port=args.port,
            clock=PacedClock(args.speed),
        )
    except OSError as exc:
        return _fail(f"cannot listen on udp {args.bind}:{args.port}: {exc.strerror or exc}")
    server.install_signal_handlers()
    home = args.home
    print(
        f"sim: json: airframe {airframe.name}, physics <= {args.physics_rate:g} Hz sub-steps, "
        f"speed {'max' if args.speed is None else args.speed}, home "
        f"{home.lat_deg:.7f},{home.lon_deg:.7f},{home.alt_amsl_m:g} "
        f"(give ArduPilot the same --home; hover throttle {model.hover_throttle():.3f})",
        file=sys.stderr,
        flush=True,
    )
    if not math.isfinite(model.hover_throttle()):
        print("sim: warning: this airframe cannot hover", file=sys.stderr, flush=True)
    server.announce()
    server.serve_forever()
    return 0
