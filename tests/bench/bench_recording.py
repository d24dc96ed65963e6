"""What recording costs the stack (issue 6: <= 10 % of the real-time factor), measured two ways.

(a) In process, through the fcu's own `RecordingTap` and a real `FlightRecorder` (worker process
    backend): a synthetic frame stream shaped like the fcu's at 400 Hz (HIL both directions,
    the sim's 100 Hz truth/ESC messages, GCS telemetry on three links). Figures: caller-thread
    CPU per frame (`time.thread_time`, what the flight loop pays), recording-process CPU per frame
    (caller plus the recorder's helper thread), the cost per control cycle of `RecordingTap.cycle`
    (internals at 50 Hz; the 100 Hz truth the worker builds from the HIL frames, so the worker
    figures include it), and a run paced at the 25x real-time frame rate:
    frames/s the worker sustains (from its CPU time) and what it shed.
(b) The two-process stack (launcher `--speed max`, the scripted flight of `bench_stack`),
    interleaved A/B pairs with and without recording, the order alternating per pair: wall RTF
    (sim s per wall s) and, far less noisy on a loaded machine, CPU seconds per sim second of
    the fcu process (from /proc/<pid>/stat), of its main (flight-loop) thread and of the
    recorder worker.

Figures are printed, not asserted (they depend on the machine and its load). `QUADSITL_BENCH_PAIRS`
sets the number of A/B pairs (default 3).
"""

from __future__ import annotations

import contextlib
import os
import socket
import statistics
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fcu.app import RecordingTap
from fcu.core.autopilot import Autopilot
from fcu.core.params import ParameterStore
from fcu.core.sensors import ImuSample, SensorFrame, TruthSample
from fcu.link.hil import TRUTH_GROUPS
from logs.reader import open_recording
from logs.recorder import FlightRecorder
from tests.bench.bench_stack import FLIGHT_SIM_S, TAKEOFF_ALT_M, UdpSink
from tests.e2e.stack import Stack, free_port

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]

LOOP_HZ = 400
TARGET_RTF = 25.0  # the stack's speed target: the frame rate the recorder must keep up with
_CLK_TCK = os.sysconf("SC_CLK_TCK")
_SIM_PEER = "127.0.0.1:4560"
_GCS_PEERS = {"udp0": "127.0.0.1:14550", "udp1": "127.0.0.1:14540", "tcp": "127.0.0.1:40112"}


# -- (a) in process ----------------------------------------------------------------------------
def frame_schedule(n_cycles: int) -> list[list[tuple[str, str, str, bytes]]]:
    """Per 400 Hz cycle, the (link, direction, peer, raw) frames the fcu records: HIL_SENSOR in
    and HIL_ACTUATOR_CONTROLS out every cycle, truth/state/ESC in at 100 Hz, one GCS telemetry
    frame per cycle round-robin over udp0/udp1/tcp plus one more every other cycle (~4.25 frames
    per cycle, ~42k frames per wall second at 25x real time). Real pymavlink frames."""
    sim = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    fcu = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    links = list(_GCS_PEERS)
    cycles = []
    for i in range(n_cycles):
        t_us = i * 2500
        out = [
            ("hil", "rx", _SIM_PEER, bytes(mavlink.MAVLink_hil_sensor_message(
                t_us, 0.1, 0.2, -9.8, 0.01 * (i % 7), 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0,
                12.0, 25.0, 0x1FFF, 0).pack(sim))),
            ("hil", "tx", _SIM_PEER, bytes(mavlink.MAVLink_hil_actuator_controls_message(
                t_us, [0.5 + 0.001 * (i % 9)] * 4 + [0.0] * 12, 0, 1).pack(fcu))),
        ]  # fmt: skip
        if i % 4 == 0:
            n_truth = sum(n for _name, n in TRUTH_GROUPS)
            out += [
                ("hil", "rx", _SIM_PEER, bytes(mavlink.MAVLink_hil_state_quaternion_message(
                    t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.1, 473977418, 85455938, 500000, 0, 0,
                    0, 0, 0, 0, 0, 0).pack(sim))),
                ("hil", "rx", _SIM_PEER, bytes(mavlink.MAVLink_debug_float_array_message(
                    t_us, b"TRUTH", 1, [0.01 * (i % 5)] * n_truth + [0.0] * (58 - n_truth)
                ).pack(sim))),
                ("hil", "rx", _SIM_PEER, bytes(mavlink.MAVLink_esc_telemetry_1_to_4_message(
                    [25] * 4, [1200] * 4, [300] * 4, [500] * 4, [7500] * 4, [10] * 4).pack(sim))),
            ]  # fmt: skip
        link = links[i % 3]
        out.append((link, "tx", _GCS_PEERS[link], bytes(mavlink.MAVLink_attitude_message(
            t_us // 1000, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0).pack(fcu))))  # fmt: skip
        if i % 2 == 0:
            link = links[(i // 2) % 3]
            out.append((link, "tx", _GCS_PEERS[link], bytes(
                mavlink.MAVLink_global_position_int_message(
                    t_us // 1000, 473977418, 85455938, 500000, 10000, 0, 0, 0, 9000
                ).pack(fcu))))  # fmt: skip
        cycles.append(out)
    return cycles


def _proc_cpu_s(pid: int, tid: int | None = None) -> float:
    """utime + stime of a process (or one of its threads), seconds."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    with open(path) as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def _truth_sample(t_us: int) -> TruthSample:
    return TruthSample(t_us, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1), 47.3977418, 8.5455938,
                       500.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))  # fmt: skip


class _Clock:
    """The runtime's sim clock, as `RecordingTap` reads it."""

    def __init__(self) -> None:
        self.time_us = 0

    def __call__(self) -> int:
        return self.time_us


def test_recording_tap_caller_cost_per_frame_and_worker_throughput(tmp_path):
    n_cycles = 8 * LOOP_HZ  # 8 s of sim time
    cycles = frame_schedule(n_cycles)
    n_frames = sum(len(c) for c in cycles)
    clock = _Clock()
    rec = FlightRecorder(tmp_path / "caller.mcap", start_epoch_us=0)
    tap = RecordingTap(rec, clock)
    rec.flush()  # answered once the worker is up: its start-up is not part of the cost
    frame = tap.frame
    tick = rec.tick  # what `RecordingTap.cycle` calls once per control cycle: ships when due
    worker0 = _proc_cpu_s(rec._proc.pid)

    # frames alone, as fast as the caller can: what the flight loop pays per frame, shipping to
    # the worker included (each round ends with a flush, so no queued frame is left uncounted;
    # rounds of 8 s of sim time keep the worker's backlog under its shedding threshold)
    rounds = 3
    thread0, cpu0 = time.thread_time(), time.process_time()
    for r in range(rounds):
        for i, cyc in enumerate(cycles):
            clock.time_us = (r * n_cycles + i) * 2500
            for link, direction, peer, raw in cyc:
                frame(link, direction, peer, raw)
            tick()
        rec.flush()
    caller_us = (time.thread_time() - thread0) / (rounds * n_frames) * 1e6
    process_us = (time.process_time() - cpu0) / (rounds * n_frames) * 1e6
    # the worker has written and decoded all of them (no shedding)
    decode_us = (_proc_cpu_s(rec._proc.pid) - worker0) / (rounds * n_frames) * 1e6
    assert rec.stats["shed"].get("decoded_frames", 0) == 0

    # the control-cycle side: truth at 100 Hz (the sim's truth array), internals at 50 Hz
    autopilot = Autopilot(ParameterStore(None), frame="X")
    imu = ImuSample(0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    n_truth = sum(n for _name, n in TRUTH_GROUPS)
    inputs = []  # built before timing: only RecordingTap.cycle is measured
    t_base = rounds * n_cycles * 2500
    for i in range(n_cycles):
        t_us = t_base + i * 2500
        has_truth = i % 4 == 0
        sensors = SensorFrame(t_us, imu, truth=_truth_sample(t_us) if has_truth else None)
        truth_array = (t_us, [0.01] * n_truth + [0.0] * (58 - n_truth)) if has_truth else None
        inputs.append((sensors, truth_array))
    esc_rpm = (9000.0,) * 4
    cycle = tap.cycle
    thread0 = time.thread_time()
    for sensors, truth_array in inputs:
        cycle(sensors, autopilot, esc_rpm, truth_array)
    cycle_us = (time.thread_time() - thread0) / n_cycles * 1e6
    rec.close()
    assert tap.errors == 0, tap.last_error
    counts = open_recording(rec.path).message_counts()
    raw_total = sum(
        n for t, n in counts.items() if t.startswith("/mavlink/") and "decoded" not in t
    )
    assert raw_total == rounds * n_frames

    # paced at the 25x frame rate for 2 s of wall time: does the worker keep up, what is shed?
    rec = FlightRecorder(tmp_path / "paced.mcap", start_epoch_us=0)
    tap = RecordingTap(rec, clock)
    frame = tap.frame
    rec.flush()
    worker_pid = rec._proc.pid
    worker0 = _proc_cpu_s(worker_pid)
    cycle_s = 1.0 / (LOOP_HZ * TARGET_RTF)
    sent = 0
    wall0 = time.perf_counter()
    i = 0
    while time.perf_counter() - wall0 < 2.0:
        due = int((time.perf_counter() - wall0) / cycle_s)
        while i < due:
            clock.time_us = i * 2500
            for link, direction, peer, raw in cycles[i % n_cycles]:
                frame(link, direction, peer, raw)
                sent += 1
            rec.tick()
            i += 1
        time.sleep(0.001)
    paced_wall_s = time.perf_counter() - wall0
    rec.flush()  # everything through the worker
    worker_s = _proc_cpu_s(worker_pid) - worker0
    drained_wall_s = time.perf_counter() - wall0
    rec.close()
    shed = rec.stats["shed"]
    print(f"\nrecorder caller side, synthetic fcu stream ({n_frames / n_cycles:.2f} frames per "
          "400 Hz cycle), RecordingTap -> FlightRecorder(process):")  # fmt: skip
    print(f"  caller thread CPU    {caller_us:6.2f} us/frame  (budget ~1 us at 25x real time)")
    print(f"  recording process    {process_us:6.2f} us/frame  (caller + helper thread)")
    print(f"  RecordingTap.cycle   {cycle_us:6.2f} us/cycle  (internals 50 Hz; truth 100 Hz is "
          "built by the worker from the HIL frames)")  # fmt: skip
    print(f"  per 400 Hz cycle     {caller_us * n_frames / n_cycles + cycle_us:6.2f} us "
          f"(of a ~100 us cycle at 25x)")  # fmt: skip
    print(f"  worker, decoding all {decode_us:6.2f} us/frame -> sustains {1e6 / decode_us:,.0f} "
          "frames/s with every frame decoded")  # fmt: skip
    print(f"paced {sent / paced_wall_s:,.0f} frames/s (25x real time) for {paced_wall_s:.1f} s: "
          f"worker CPU {worker_s / sent * 1e6:.1f} us/frame, {worker_s / paced_wall_s:.2f} cores; "
          f"drained {drained_wall_s - paced_wall_s:.2f} s after; shed {shed} of {sent} "
          "frames")  # fmt: skip
    assert caller_us > 0 and sent > 0


# -- (b) the two-process stack -----------------------------------------------------------------
def _children(ppid: int) -> list[tuple[int, str]]:
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if int(stat.rpartition(")")[2].split()[1]) == ppid:
            out.append((int(entry.name), cmd))
    return out


def _child(ppid: int, needle: str) -> int | None:
    return next((pid for pid, cmd in _children(ppid) if needle in cmd), None)


class CpuProbe:
    """CPU seconds of the fcu process, its main thread and its recorder worker (if any)."""

    def __init__(self, launcher_pid: int) -> None:
        self.fcu = _child(launcher_pid, "-m fcu")
        assert self.fcu is not None, "no fcu child of the launcher"
        self.worker = _child(self.fcu, "logs.recorder_worker")
        self.sim = _child(launcher_pid, "-m sim")

    def read(self) -> dict[str, float]:
        out = {"fcu": _proc_cpu_s(self.fcu), "fcu_main": _proc_cpu_s(self.fcu, self.fcu)}
        out["worker"] = _proc_cpu_s(self.worker) if self.worker else 0.0
        out["sim"] = _proc_cpu_s(self.sim) if self.sim else 0.0
        return out


def flight_with_cpu(workdir: Path, record: bool) -> dict[str, float]:
    """`bench_stack.scripted_flight` (arm, takeoff 10 m, hold, land; 60 s of sim time) with the
    CPU time of the fcu process, its main thread, its recorder worker and the sim."""
    port = free_port(socket.SOCK_DGRAM)
    sink = UdpSink(port)
    stack = Stack(workdir, record=record, gcs_udp_port=port).start()
    v = stack.connect()
    try:
        v.wait_armable()
        probe = CpuProbe(stack.proc.pid)
        sim0, wall0, cpu0 = v.sim_time_s, time.perf_counter(), probe.read()
        assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(TAKEOFF_ALT_M) == 0
        v.wait_rel_alt_m(TAKEOFF_ALT_M - 0.5, TAKEOFF_ALT_M + 0.5, minimum_duration_s=2.0)
        v.run_for(max(0.0, sim0 + FLIGHT_SIM_S - 25.0 - v.sim_time_s))  # hold
        assert v.set_mode("LAND") == 0
        v.wait_disarmed(timeout_sim_s=40.0)
        if v.sim_time_s < sim0 + FLIGHT_SIM_S:
            v.run_for(sim0 + FLIGHT_SIM_S - v.sim_time_s)
        sim_s, wall_s, cpu1 = v.sim_time_s - sim0, time.perf_counter() - wall0, probe.read()
    finally:
        v.close()
        stack.stop()
        sink.close()
    out = {"sim_s": sim_s, "wall_s": wall_s, "rtf": sim_s / wall_s}
    for key in cpu1:
        out[f"{key}_cpu_per_sim_s"] = (cpu1[key] - cpu0[key]) / sim_s
    if record:
        rec = open_recording(stack.record_path)
        out["frames"] = sum(
            n for t, n in rec.message_counts().items() if t.startswith("/mavlink/")
            and not t.startswith("/mavlink/decoded/")
        )  # fmt: skip
        out["shed"] = rec.metadata.get("quadsitl.recorder", {})
    return out


@pytest.mark.timeout(1800)
def test_stack_recording_cost_interleaved_pairs(tmp_path):
    pairs = int(os.environ.get("QUADSITL_BENCH_PAIRS", "3"))
    rows = []
    for p in range(pairs):
        order = (True, False) if p % 2 == 0 else (False, True)
        pair = {}
        for record in order:
            d = tmp_path / f"pair{p}-{'rec' if record else 'norec'}"
            d.mkdir()
            pair[record] = flight_with_cpu(d, record)
        rows.append(pair)
    print(f"\nlockstep stack, --speed max, scripted {FLIGHT_SIM_S:.0f} s flight; interleaved pairs "
          "(order alternates); CPU in ms per sim s")  # fmt: skip
    print(
        f"{'pair':<5}{'RTF on':>8}{'RTF off':>9}{'on/off':>8}{'fcu on':>8}{'fcu off':>9}"
        f"{'cpu ratio':>10}{'main on':>9}{'main off':>9}{'worker':>8}{'frames/sim s':>13}"
    )
    rtf_ratios, cpu_ratios, main_ratios = [], [], []
    for p, pair in enumerate(rows):
        on, off = pair[True], pair[False]
        rtf_ratios.append(on["rtf"] / off["rtf"])
        cpu_ratios.append(on["fcu_cpu_per_sim_s"] / off["fcu_cpu_per_sim_s"])
        main_ratios.append(on["fcu_main_cpu_per_sim_s"] / off["fcu_main_cpu_per_sim_s"])
        print(f"{p:<5}{on['rtf']:>8.2f}{off['rtf']:>9.2f}{rtf_ratios[-1]:>8.3f}"
              f"{on['fcu_cpu_per_sim_s'] * 1e3:>8.0f}{off['fcu_cpu_per_sim_s'] * 1e3:>9.0f}"
              f"{cpu_ratios[-1]:>10.3f}{on['fcu_main_cpu_per_sim_s'] * 1e3:>9.0f}"
              f"{off['fcu_main_cpu_per_sim_s'] * 1e3:>9.0f}"
              f"{on['worker_cpu_per_sim_s'] * 1e3:>8.0f}{on['frames'] / on['sim_s']:>13.0f}"
              f"  shed {on['shed']}")  # fmt: skip
    rtf = statistics.median(rtf_ratios)
    cpu = statistics.median(cpu_ratios)
    main = statistics.median(main_ratios)
    print(f"median RTF on/off {rtf:.3f} -> recording costs {100 * (1 - rtf):.1f} % of the RTF; "
          f"fcu CPU per sim s on/off {cpu:.3f} (+{100 * (cpu - 1):.1f} %), main thread "
          f"{main:.3f} (+{100 * (main - 1):.1f} %)  (issue 6 target <= 10 %)")  # fmt: skip
    assert all(r > 0 for r in rtf_ratios)


# -- (c) in process, by part -------------------------------------------------------------------
# A stand-in worker that reads and unpickles the batches and answers flushes but writes nothing:
# the recording process's side of recording without the worker's CPU on the other core.
_DISCARDING_WORKER = r"""
import os, pickle, struct, sys
L, buf, first = struct.Struct("<I"), bytearray(), True
reply = pickle.dumps({"messages": {}, "total_messages": 0, "decode_errors": 0, "bytes": 0})
while chunk := os.read(0, 1 << 20):
    buf += chunk
    while len(buf) >= 4 and len(buf) >= 4 + L.unpack_from(buf)[0]:
        n = L.unpack_from(buf)[0]
        ops, buf[:] = buf[4:4 + n], buf[4 + n:]
        if first:
            first = False
        elif any(op[0] in (8, 9) for op in pickle.loads(ops)):  # OP_FLUSH, OP_STATS
            os.write(1, L.pack(len(reply)) + reply)
os.write(1, L.pack(len(reply)) + reply)
"""


def _discarding_worker(config):
    import fcntl
    import pickle
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", _DISCARDING_WORKER], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE)  # fmt: skip
    blob = pickle.dumps(config)
    proc.stdin.write(len(blob).to_bytes(4, "little") + blob)
    proc.stdin.flush()
    fcntl.fcntl(proc.stdin.fileno(), 1031, 1 << 20)  # F_SETPIPE_SZ, as the recorder asks
    os.set_blocking(proc.stdin.fileno(), False)
    return proc


def _no_op_tap(link: str, direction: str, peer: str, raw: bytes) -> None:
    """A frame tap that records nothing."""


def test_fcu_recording_cost_by_part_in_process(tmp_path, monkeypatch):
    """Where recording's cost in the fcu's flight loop is: the fcu's whole runtime on a GUIDED
    hover with the sim in process (bench_hil's `_InProcessSim`), this process pinned to CPU 0
    and each recorder worker to CPU 1, as the launcher pins them. Several runtimes side by side,
    blocks of 1 s of sim time run in shuffled order: thread CPU per 400 Hz cycle (sim excluded)
    of each, minus that of the runtime without recording in the same round (median over the
    rounds, and its quartiles). Parts: everything; a worker that reads and discards (no worker
    CPU on the sibling core); frame taps that do nothing (what the links pay to tap: a call and
    a copy per frame); no frame taps (links without tap: nothing for the worker either); no
    internals snapshot. Each recording block ends by shipping what it queued and waiting for
    the worker (outside the timing), so no block pays for another's. Rounds:
    QUADSITL_BENCH_ROUNDS (default 60)."""
    import random

    from fcu.app import FcuConfig, build_fcu
    from fcu.core import CopterMode
    from tests.bench.bench_hil import _attach_in_process_sim, _free_udp_port, _run_cycles

    rounds = int(os.environ.get("QUADSITL_BENCH_ROUNDS", "60"))
    parts = ("off", "all", "discarding worker", "no-op frame taps", "no frame taps",
             "no internals")  # fmt: skip
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, {0})
    setups = {}
    for i, part in enumerate(parts):
        sinks = [_free_udp_port() for _ in range(2)]
        cfg = FcuConfig(sim=("127.0.0.1", 9), outs=[s.getsockname()[:2] for s in sinks],
                        tcp_port=None, params_path=tmp_path / f"fcu{i}.parm",
                        record_path=None if part == "off" else tmp_path / f"{i}.mcap")  # fmt: skip
        with monkeypatch.context() as m:
            if part == "discarding worker":
                m.setattr(FlightRecorder, "_start_worker", staticmethod(_discarding_worker))
            runtime, recorder = build_fcu(cfg)
        if recorder is not None:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(recorder._proc.pid, {1})
        tap = runtime.protocols["recording"]
        if part in ("no frame taps", "no-op frame taps"):
            for link in [runtime.hil, *runtime.gcs.links]:
                link.tap = None if part == "no frame taps" else _no_op_tap
        if part == "no internals":
            tap._next_internals_us = 1 << 62
        setups[part] = (runtime, recorder, _attach_in_process_sim(runtime), sinks)

    run = _run_cycles

    for runtime, _rec, _sim, sinks in setups.values():
        ap = runtime.autopilot
        armable = lambda ap=ap: not ap.prearm_failures() and ap.status.health.horiz_pos_ok  # noqa: E731
        run(runtime, sinks, 400 * 60, armable)
        assert (ap.set_mode(CopterMode.GUIDED), ap.arm(), ap.takeoff(10.0)) == (0, 0, 0)
        run(runtime, sinks, 400 * 6)
    per_cycle_us: dict[str, list[float]] = {part: [] for part in parts}
    order = list(parts)
    shuffle = random.Random(0).shuffle
    for _ in range(rounds):
        shuffle(order)
        for part in order:
            runtime, recorder, sim, sinks = setups[part]
            sim.sim_s = 0.0
            c0, t0 = runtime.cycles, time.thread_time()
            run(runtime, sinks, LOOP_HZ)
            if recorder is not None:
                with recorder._lock:  # what this block queued, shipped inside its timing
                    recorder._pump(time.monotonic())
            cpu_s = time.thread_time() - t0 - sim.sim_s
            per_cycle_us[part].append(cpu_s / (runtime.cycles - c0) * 1e6)
            if recorder is not None:
                recorder.flush()  # the worker done before the next block (outside the timing)
    off = per_cycle_us["off"]
    print(f"\nfcu flight loop, GUIDED hover, recording cost by part (thread CPU us per 400 Hz "
          f"cycle, sim excluded; {rounds} rounds of 1 s sim time, shuffled): without recording "
          f"{statistics.median(off):.1f} (min {min(off):.1f})")  # fmt: skip
    for part in parts[1:]:
        d = [a - b for a, b in zip(per_cycle_us[part], off, strict=True)]
        q1, _q2, q3 = statistics.quantiles(d, n=4)
        print(f"  {part:<20} +{statistics.median(d):5.1f} us/cycle  (quartiles {q1:+.1f} .. "
              f"{q3:+.1f})")  # fmt: skip
    for runtime, recorder, sim, sinks in setups.values():
        if recorder is not None:
            recorder.close()
        sim.close()
        for s in sinks:
            s.close()
        for link in runtime.gcs.links:
            link.close()
    assert all(v > 0 for v in off)
