"""Assemble one fcu: parameter store, control core, HIL link, GCS links, protocols, recorder.

`build_fcu(config)` returns a ready `FcuRuntime`; `fcu.cli` parses the command line into an
`FcuConfig` and runs it. Everything the process does per packet is wired here once, so the
packet path itself has no lookups by name.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from fcu.core.autopilot import Autopilot
from fcu.core.estimator.geodesy import lla_to_ne_m
from fcu.core.params import ParameterStore
from fcu.core.sensors import SensorFrame
from fcu.link.commands import CommandProtocol
from fcu.link.ftp import FtpServer
from fcu.link.gcs import GcsEndpoint
from fcu.link.heartbeat import HeartbeatProtocol
from fcu.link.hil import decode_truth_array
from fcu.link.hil_transport import HilClientLink
from fcu.link.home_position import HomeAnnouncer  # GCS link issue (D3)
from fcu.link.link_health import LinkHealthReporter  # GCS link issue (D3)
from fcu.link.manual_control import ManualControlProtocol  # missions issue (C2)
from fcu.link.mission_commands import MissionCommands  # missions issue (C2)
from fcu.link.mission_telemetry import MissionTelemetrySource  # missions issue (C2)
from fcu.link.missions import MissionProtocol  # missions issue (C2)
from fcu.link.modes_protocol import ModesProtocol  # GCS link issue (D3)
from fcu.link.motor_test import MotorTest  # GCS link issue (D3)
from fcu.link.offboard import OffboardProtocol  # missions issue (C2)
from fcu.link.params import ParamProtocol
from fcu.link.plan_storage import PlanStorage, plans_file_for, restore_plans
from fcu.link.preflight_commands import PreflightCommands  # GCS link issue (D3)
from fcu.link.signing import SigningKeyFile, SigningProtocol, key_file_for  # signing (9)
from fcu.link.streams import StreamsProtocol
from fcu.link.timesync import TimesyncProtocol  # GCS link issue (D3)
from fcu.link.transports import Link, TcpServerLink, UdpOutLink
from fcu.link.vehicle_commands import VehicleCommands
from fcu.runtime import HIL_WAIT_S, FcuRuntime

INTERNALS_PERIOD_US = 20_000  # controller internals to the log at 50 Hz of sim time
# what `refresh` hands `RecordingTap.cycle` for "a truth array came" when the recorder builds
# /sim/truth from the HIL frames itself (the values are not read then)
_TRUTH_CAME = (0, ())


@dataclass
class FcuConfig:
    sim: tuple[str, int] | str = ("127.0.0.1", 4560)  # (host, port) over TCP, or a Unix socket
    outs: list[tuple[str, int]] = field(
        default_factory=lambda: [("127.0.0.1", 14550), ("127.0.0.1", 14540)]
    )
    tcp_port: int | None = 5760
    bind_host: str = "127.0.0.1"
    sysid: int = 1
    frame: str = "X"
    params_path: Path | None = None
    preset: str | None = None
    record_path: Path | None = None
    flights_dir: Path | None = None  # record into a file named by start time in this folder
    foxglove: tuple[str, int] | None = None  # serve the Foxglove channels live (WebSocket)


class RecordingTap:
    """Feeds the flight recorder from the links and the control loop (sim time stamps).

    `frame` runs for every MAVLink frame on every link (tens of thousands per wall second at
    25x real time): with a `FlightRecorder` it is the recorder's own `frame_writer` (a dict
    lookup, a header pack and a list append, ~0.5 µs), otherwise one call into `mavlink`.
    `cycle` runs every control cycle and does its work at the rates of the records only:
    truth when the sim sent one (100 Hz), internals every `INTERNALS_PERIOD_US` of sim time,
    the recorder's `tick` (shipping, when due) every `TICK_EVERY_CYCLES` cycles.

    A `FlightRecorder` builds /sim/truth itself from the HIL link's frames, which it records
    anyway (`truth_from_link`: the sim's TRUTH array and HIL_STATE_QUATERNION); then `cycle`
    only announces home. Internals go as one snapshot (`internals`: one orjson call, split
    into topics by the recorder's worker). A `RecorderTee` (--foxglove) has neither, and gets
    truth and per-topic internals from here as before.
    """

    #: the recorder's shipping clock is read every this many control cycles (`tick` reads the
    #: wall clock): 8 cycles are 20 ms of sim time, under 1 ms of wall time at 25x real time,
    #: against a 50 ms ship interval
    TICK_EVERY_CYCLES = 8

    def __init__(self, recorder, runtime_time, hil_link: str = "hil") -> None:
        from fcu.link.hil import TRUTH_ARRAY_NAME, TRUTH_GROUPS  # the truth array layout

        self.recorder = recorder
        self._mavlink = recorder.mavlink
        self._now_us = runtime_time
        self._next_internals_us = 0
        self._ticks_left = 1  # control cycles to the next `tick` (the first cycle ticks)
        self._truth_origin: tuple[float, float, float] | None = None
        self.errors = 0
        self.last_error = ""
        layout, at = [], 0
        for name, size in TRUTH_GROUPS:
            layout.append((name, at, at + size if size > 1 else None))
            at += size
        self._truth_layout = tuple(layout)
        self._truth_len = at
        # What the recorder offers (a RecorderTee or another recorder may lack each of them).
        writer = getattr(recorder, "frame_writer", None)
        self._tick = getattr(recorder, "tick", None) if writer is not None else None
        if writer is not None:
            self.frame = writer(runtime_time, self._failed)  # type: ignore[method-assign]
        self._internals = getattr(recorder, "internals", None)
        # one snapshot for all internals topics when the recorder takes it (a RecorderTee does
        # not: then one `controller` call per topic)
        self._controllers = getattr(recorder, "controllers", None)
        self._truth_by_recorder = False
        truth_from_link = getattr(recorder, "truth_from_link", None)
        if truth_from_link is not None:
            truth_from_link(hil_link, TRUTH_GROUPS, TRUTH_ARRAY_NAME)
            self._truth_by_recorder = True

    @property
    def truth_by_recorder(self) -> bool:
        """True when the recorder builds /sim/truth from the HIL frames: `cycle` then needs to
        know only whether a truth array came, not its values."""
        return self._truth_by_recorder

    def _truth_values(self, data) -> dict[str, object]:
        """The sim's truth array split into named groups, as `decode_truth_array` does, with
        slices instead of per-element float() (a list of floats from pymavlink: ~3x cheaper)."""
        if type(data) is not list or len(data) < self._truth_len:
            return decode_truth_array(data)
        values = {name: data[a] if b is None else data[a:b] for name, a, b in self._truth_layout}
        values["on_ground"] = bool(values["on_ground"])
        return values

    def _failed(self, exc: Exception) -> None:
        self.errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"

    def frame(self, link: str, direction: str, peer: str, raw: bytes) -> None:
        try:
            self._mavlink(self._now_us(), link, direction, peer, raw)
        except Exception as exc:  # the recorder must never take the autopilot down
            self._failed(exc)

    def cycle(self, frame: SensorFrame, autopilot, esc_rpm, truth_array=None) -> None:
        """Once per control cycle: ship what is queued when due (the clock is read every
        `TICK_EVERY_CYCLES` cycles only), truth when the sim sent one, internals every
        `INTERNALS_PERIOD_US` of sim time. Most cycles do only the two comparisons."""
        t = frame.time_us
        try:
            ticks_left = self._ticks_left - 1
            if ticks_left <= 0:
                ticks_left = self.TICK_EVERY_CYCLES
                if self._tick is not None:
                    self._tick()  # ships the frames `frame_writer` queued, when due
            self._ticks_left = ticks_left
            if truth_array is not None or frame.truth is not None:
                self._record_truth(frame, esc_rpm, truth_array)
            if t >= self._next_internals_us:
                self._next_internals_us = t + INTERNALS_PERIOD_US
                self._record_internals(t, autopilot)
        except Exception as exc:
            self._failed(exc)

    def _record_truth(self, frame: SensorFrame, esc_rpm, truth_array) -> None:
        """Home at the first truth sample; /sim/truth unless the recorder builds it itself."""
        truth = frame.truth
        if truth is not None and self._truth_origin is None:
            self._truth_origin = (truth.lat_deg, truth.lon_deg, truth.alt_amsl_m)
            self.recorder.set_home(*self._truth_origin)
        if truth_array is not None:
            # The sim's full truth (forces, moments, rotor speeds) when it sends it; the
            # recorder may take it from the HIL frames itself.
            if not self._truth_by_recorder:
                values = self._truth_values(truth_array[1])
                if truth is not None:
                    values.update(lat_deg=truth.lat_deg, lon_deg=truth.lon_deg,
                                  alt_amsl_m=truth.alt_amsl_m)  # fmt: skip
                self.recorder.truth(truth_array[0], values)
        elif truth is not None:
            lat0, lon0, alt0 = self._truth_origin
            n, e = lla_to_ne_m(truth.lat_deg, truth.lon_deg, lat0, lon0)
            values = {
                "pos_ned_m": (n, e, alt0 - truth.alt_amsl_m),
                "vel_ned_m_s": truth.vel_ned_m_s,
                "q_wxyz": truth.q_wxyz,
                "omega_frd_rad_s": truth.omega_frd_rad_s,
                "accel_frd_m_s2": truth.accel_frd_m_s2,
                "lat_deg": truth.lat_deg,
                "lon_deg": truth.lon_deg,
                "alt_amsl_m": truth.alt_amsl_m,
            }
            if esc_rpm is not None:
                values["motor_omega_rad_s"] = tuple(r * math.pi / 30.0 for r in esc_rpm)
            self.recorder.truth(frame.time_us, values)

    def _record_internals(self, t: int, autopilot) -> None:
        """One internals snapshot at sim time `t` (us): one JSON object for a recorder that
        splits it (`internals`), else one record per /fcu/<topic>."""
        if self._internals is not None:
            # plain dicts: the same JSON as internals()' records, ~3x cheaper to encode
            self._internals(t, autopilot.internals_plain())
            return
        topics = _internals_topics(autopilot.internals())
        if self._controllers is not None:
            self._controllers(t, topics)
        else:
            for name, values in topics.items():
                self.recorder.controller(t, name, values)


def _internals_topics(internals: dict) -> dict[str, object]:
    """Split Autopilot.internals() into /fcu/<controller> topics: each dataclass or dict value
    is its own topic, the scalars and tuples together are /fcu/state.

    The values are handed over as they are (dataclasses included): the recorder snapshots
    them to JSON in C (orjson). Converting them here to plain dicts field by field in Python
    cost several hundred microseconds per call on the flight loop (issue 6 profile).
    Enum members would be recorded by value; `internals()` gives mode/spool names as str.
    """
    out: dict[str, object] = {}
    scalars: dict[str, object] = {}
    for key, value in internals.items():
        if isinstance(value, dict) or hasattr(value, "__dataclass_fields__"):
            out[key] = value
        else:
            scalars[key] = value
    out["state"] = scalars
    return out


def _make_recorder(cfg: FcuConfig):
    if cfg.record_path is None and cfg.flights_dir is None:
        return None
    from logs.recorder import FlightRecorder  # imported only when recording

    meta = {"vehicle": "quadsitl", "sysid": str(cfg.sysid), "frame": cfg.frame}
    start_epoch_us = time.time_ns() // 1000
    if cfg.record_path is not None:
        return FlightRecorder(cfg.record_path, start_epoch_us=start_epoch_us, metadata=meta)
    return FlightRecorder.in_folder(
        str(cfg.flights_dir), start_epoch_us=start_epoch_us, metadata=meta
    )


def _load_params(cfg: FcuConfig) -> ParameterStore:
    """The parameter store from the file (defaults where it is missing or bad)."""
    params = ParameterStore(cfg.params_path)
    for err in params.load_errors:
        print(f"fcu: {err}", file=sys.stderr, flush=True)
    return params


def build_fcu(cfg: FcuConfig, *, on_ready=None) -> tuple[FcuRuntime, object]:
    """Build the runtime (and the recorder, or None) for `cfg`.

    Links, the sim connection and the recorder are made once; the parameter store, the core and
    every protocol are made by `assemble`, which the runtime calls again to reboot
    (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): parameters reloaded from the file, a fresh core.
    """
    params = _load_params(cfg)
    if cfg.preset:
        from fcu.core.presets import apply_preset

        apply_preset(params, cfg.preset)

    recorder = _make_recorder(cfg)
    if cfg.foxglove is not None:
        from logs.live import LiveView, LiveViewError, RecorderTee  # only for --foxglove

        try:
            live = LiveView(cfg.foxglove[0], cfg.foxglove[1])
        except LiveViewError as exc:
            raise ValueError(str(exc)) from None
        print(f"fcu: Foxglove live view on ws://{live.host}:{live.port}", flush=True)
        recorder = RecorderTee(recorder, live)
    runtime_ref: list[FcuRuntime] = []

    def now_us() -> int:
        return runtime_ref[0].sim_time_us if runtime_ref else 0

    tap = RecordingTap(recorder, now_us) if recorder is not None else None
    frame_tap = tap.frame if tap is not None else None

    hil = HilClientLink("hil", cfg.sim, cfg.sysid, 1, tap=frame_tap, recv_timeout_s=HIL_WAIT_S)
    links: list[Link] = []
    for i, out in enumerate(cfg.outs):
        links.append(
            UdpOutLink(f"udp{i}", out, cfg.sysid, 1, bind=(cfg.bind_host, 0), tap=frame_tap)
        )
    if cfg.tcp_port is not None:
        links.append(
            TcpServerLink("tcp", (cfg.bind_host, cfg.tcp_port), cfg.sysid, 1, tap=frame_tap)
        )

    def request_reboot() -> bool:
        return runtime_ref[0].request_reboot() if runtime_ref else False

    def assemble(params: ParameterStore):
        """Core + GCS endpoint + protocols over the shared links (at boot and at each reboot)."""
        if params.get("SYSID_THISMAV") != cfg.sysid:
            params.set("SYSID_THISMAV", cfg.sysid, save=False)
        autopilot = Autopilot(params, frame=cfg.frame)
        gcs = GcsEndpoint(links, cfg.sysid)
        telemetry = MissionTelemetrySource(autopilot, sysid=cfg.sysid, pid_mask=_pid_mask(params))
        # the last cycle's arming state and mode object, and the mode number recorded last
        last_state: list = [False, None, -1]
        truth_by_recorder = tap is not None and tap.truth_by_recorder

        # what a telemetry message built later reads: this runtime's last answer and the HIL
        # decoder's latest ESC rpm (the decoder is replaced on a reconnect: looked up each time)
        telemetry.outputs_of = lambda: runtime_ref[0].last_outputs
        telemetry.esc_rpm_of = lambda: runtime_ref[0].decoder.esc_rpm

        def refresh(frame: SensorFrame) -> None:
            # With a recorder only (see below). Registered before the protocols, so they all
            # see this cycle's data.
            telemetry.on_frame(frame)
            decoder = runtime_ref[0].decoder
            esc_rpm = decoder.esc_rpm
            if truth_by_recorder:
                # the recorder takes the values from the HIL frames: only whether one came
                # matters, so the array is not unpacked here (`tap.cycle` does not read it)
                truth_array = _TRUTH_CAME if decoder.has_truth_array else None
            else:
                truth_array = decoder.truth_array
            tap.cycle(frame, autopilot, esc_rpm, truth_array)
            decoder.truth_array = None
            armed, mode_object = autopilot.armed, autopilot.mode
            if armed is last_state[0] and mode_object is last_state[1]:
                return  # the same objects as last cycle: no arm or mode event
            mode = int(mode_object.number)
            if armed != last_state[0]:
                recorder.event(frame.time_us, "arm" if armed else "disarm", {"mode": mode})
            if mode != last_state[2]:
                recorder.event(frame.time_us, "mode", {"mode": mode, "name": mode_object.name})
            last_state[:] = (armed, mode_object, mode)

        # without a recorder only the telemetry queue is fed every cycle: its own method
        gcs.on_each_cycle(refresh if tap is not None else telemetry.on_frame)
        on_text = None
        if recorder is not None:

            def on_text(severity: int, text: str) -> None:
                recorder.statustext(now_us(), severity, text)

        heartbeat = HeartbeatProtocol(
            gcs, autopilot, frame_name=f"QUAD/{cfg.frame}", on_text=on_text
        )
        streams = StreamsProtocol(gcs, telemetry.builders())
        commands = CommandProtocol(gcs)
        vehicle_commands = VehicleCommands(gcs, commands, autopilot, telemetry, streams)
        params_protocol = ParamProtocol(gcs, params, sim_forward=hil.send)
        FtpServer(gcs)
        # --- missions issue (C2): mission/fence/rally protocol, mission commands, offboard, sticks
        plan_storage = PlanStorage(plans_file_for(cfg.params_path))
        for err in restore_plans(autopilot, plan_storage):
            print(f"fcu: {err}", file=sys.stderr, flush=True)
        missions = MissionProtocol(gcs, autopilot, storage=plan_storage,
                                   send_text=heartbeat.send_text)  # fmt: skip
        MissionCommands(gcs, commands, autopilot)
        offboard = OffboardProtocol(gcs, autopilot)
        manual = ManualControlProtocol(gcs, autopilot)
        # --- end C2
        # --- GCS link issue (D3): identity, timesync, health counters, ground commands
        ModesProtocol(gcs, autopilot, vehicle_commands, streams)
        HomeAnnouncer(gcs, autopilot, telemetry.home_position)
        TimesyncProtocol(gcs, now_us)
        LinkHealthReporter(gcs, commands)
        streams.on_stream_request.append(heartbeat.greet)
        vehicle_commands.on_autopilot_version.append(heartbeat.resend_banner)
        motor_test = MotorTest(cfg.frame)
        PreflightCommands(commands, autopilot, heartbeat.send_text, request_reboot, now_us,
                          motor_test)  # fmt: skip
        # --- end D3
        # --- signing (issue 9): key beside the parameter file, loaded at boot and each reboot
        signing = SigningProtocol(
            gcs, SigningKeyFile(key_file_for(cfg.params_path)), send_text=heartbeat.send_text
        )
        if signing.last_error:
            print(f"fcu: {signing.last_error}", file=sys.stderr, flush=True)
        # --- end signing
        protocols = {  # kept for tests and counters
            "heartbeat": heartbeat,
            "streams": streams,
            "commands": commands,
            "params": params_protocol,
            "telemetry": telemetry,
            "recording": tap,
            "missions": missions,  # C2
            "offboard": offboard,  # C2
            "manual_control": manual,  # C2
            "motor_test": motor_test,  # D3
            "signing": signing,  # issue 9
        }
        return autopilot, gcs, protocols, [motor_test.apply]

    autopilot, gcs, protocols, filters = assemble(params)
    runtime = FcuRuntime(autopilot, hil, gcs, on_ready=on_ready)
    runtime_ref.append(runtime)
    runtime.install(autopilot, gcs, protocols, filters)
    runtime.rebooter = lambda: runtime.install(*assemble(_load_params(cfg)))
    return runtime, recorder


def _pid_mask(params: ParameterStore):
    """GCS_PID_MASK reader (0 = no PID_TUNING, ArduCopter's default, while it is undeclared)."""

    def read() -> int:
        return int(params.get("GCS_PID_MASK")) if "GCS_PID_MASK" in params else 0

    return read
