"""Data safety: a full disk while recording, and no command overwrites a file without --force.

Full disk: a 2 MB tmpfs (root) or, where mounting is refused, RLIMIT_FSIZE in the child (writes
past 2 MB fail with EFBIG). A child records through `logs.recorder.FlightRecorder` and flushes
every 0.5 s of sim time until the recorder reports the failure; the file must then be readable
by `logs.reader.open_recording` up to the last flush that returned.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from logs.reader import open_recording

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e
START_EPOCH_US = 1_700_000_000_000_000
FULL_DISK_BYTES = 2 * 1024 * 1024

RECORD_UNTIL_FULL = r"""
import resource, signal, sys
import numpy as np
from logs.recorder import FlightRecorder, RecorderError
if sys.argv[3] != "0":  # no tmpfs: the file size limit stands in for the full disk
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), int(sys.argv[3])))
rng = np.random.default_rng(3)
rec = FlightRecorder(sys.argv[1], start_epoch_us=START_EPOCH_US, backend=sys.argv[2])
t = 0
try:
    for _ in range(10_000):
        for _ in range(200):
            t += 2500
            rec.truth(t, {"pos_ned_m": rng.normal(size=3), "q": rng.normal(size=4)})
            raw = bytes(rng.integers(0, 256, 60, dtype=np.uint8))
            rec.mavlink(t, "gcs", "tx", "127.0.0.1:14550", raw)
        rec.flush()
        print("flushed", t, flush=True)
except RecorderError as exc:
    print(f"recorder: {exc}", file=sys.stderr)
    try:
        rec.close()
    except RecorderError:
        pass
    sys.exit(3)
sys.exit(0)
""".replace("START_EPOCH_US", str(START_EPOCH_US))


@contextlib.contextmanager
def small_disk() -> Iterator[tuple[Path, int]]:
    """(folder, fsize limit for the child or 0): a 2 MB tmpfs if mountable, else a temp dir."""
    folder = Path(tempfile.mkdtemp(prefix="quadsitl-full-"))
    mounted = (
        os.geteuid() == 0
        and subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={FULL_DISK_BYTES}", "tmpfs", str(folder)],
            capture_output=True,
        ).returncode
        == 0
    )
    try:
        yield folder, 0 if mounted else FULL_DISK_BYTES
    finally:
        if mounted:
            subprocess.run(["umount", str(folder)], check=True)
        for p in folder.iterdir():
            p.unlink()
        folder.rmdir()


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_full_disk_while_recording_gives_a_clear_error_and_a_file_readable_to_the_last_flush(
    backend,
):
    with small_disk() as (folder, fsize):
        path = folder / f"{uuid.uuid4().hex}.mcap"
        run = subprocess.run(
            [sys.executable, "-c", RECORD_UNTIL_FULL, str(path), backend, str(fsize)],
            capture_output=True, text=True, timeout=120, cwd=REPO,
        )  # fmt: skip
        assert run.returncode == 3, f"did not stop on the full disk:\n{run.stderr[-2000:]}"
        flushed = [int(line.split()[1]) for line in run.stdout.splitlines()]
        assert flushed, f"nothing flushed before the disk was full:\n{run.stderr[-2000:]}"
        message = [line for line in run.stderr.splitlines() if line.startswith("recorder: ")]
        assert message and f"recording to {path} failed" in message[0]
        if backend == "thread":  # the reason reaches the user (process backend: see report)
            assert "No space left on device" in message[0] or "too large" in message[0]
        rec = open_recording(path)
        last_flush_ns = START_EPOCH_US * 1000 + flushed[-1] * 1000
        counts = rec.message_counts()
        print(
            f"{backend}: disk full after {path.stat().st_size} bytes, last flush at "
            f"{flushed[-1] / 1e6:.1f} s sim, readable {counts}, damage {len(rec.damage)}"
        )
        assert rec.end_ns >= last_flush_ns
        want = len(flushed) * 200  # every record before the last flush is there
        assert counts["/sim/truth"] >= want and counts["/mavlink/gcs/tx"] >= want
        times = [log_ns for ch, log_ns, _ in rec.messages() if ch.topic == "/sim/truth"]
        assert times == sorted(times) and times[want - 1] == last_flush_ns


# --- no command overwrites a user's file without --force ------------------------------------
SENTINEL = b"the user's own file\n"


def _run(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *argv], capture_output=True, text=True, timeout=120, cwd=cwd,
        env=dict(os.environ, PYTHONPATH=str(REPO)), stdin=subprocess.DEVNULL,
    )  # fmt: skip


def _assert_refused(run: subprocess.CompletedProcess[str], target: Path) -> None:
    lines = run.stderr.strip().splitlines()
    assert run.returncode in (1, 2), (run.returncode, run.stderr[-2000:])
    assert "Traceback" not in run.stderr
    assert str(target) in lines[-1] and "exists" in lines[-1] and "--force" in lines[-1], lines
    assert target.read_bytes() == SENTINEL, "the user's file was changed"


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A small complete MCAP with MAVLink traffic (heartbeats) and truth."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from logs.recorder import FlightRecorder

    path = tmp_path_factory.mktemp("rec") / "flight.mcap"
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for i in range(50):
            t = i * 100_000
            hb = mav.heartbeat_encode(2, 3, 0, 0, 3).pack(mav)
            rec.mavlink(t, "gcs", "tx", "127.0.0.1:14550", hb)
            rec.truth(t, {"pos_ned_m": [0.0, 0.0, -0.1 * i], "q": [1.0, 0.0, 0.0, 0.0]})
    return path


def _sentinel(path: Path) -> Path:
    path.write_bytes(SENTINEL)
    return path


def test_params_save_refuses_an_existing_file(tmp_path):
    target = _sentinel(tmp_path / "saved.parm")
    run = _run(
        "-m", "gcs", "params", "save", str(target), "--connect", "tcp:127.0.0.1:9", cwd=tmp_path
    )
    _assert_refused(run, target)


def test_mission_download_refuses_an_existing_file(tmp_path):
    for name in ("m.plan", "m.waypoints"):
        target = _sentinel(tmp_path / name)
        args = ["mission", "download", str(target), "--connect", "tcp:127.0.0.1:9"]
        _assert_refused(_run("-m", "gcs", *args, cwd=tmp_path), target)


def test_log_convert_refuses_an_existing_file_and_overwrites_with_force(tmp_path, recording):
    target = _sentinel(tmp_path / "out.tlog")
    _assert_refused(
        _run("-m", "gcs", "log", "convert", str(recording), str(target), cwd=tmp_path), target
    )
    run = _run("-m", "gcs", "log", "convert", str(recording), str(target), "--force", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert target.read_bytes() != SENTINEL and "50 MAVLink frames" in run.stdout


def test_log_recover_refuses_an_existing_out_or_backup_and_overwrites_with_force(
    tmp_path, recording
):
    target = _sentinel(tmp_path / "fixed.mcap")
    args = ["-m", "gcs", "log", "recover", str(recording), "--out", str(target)]
    _assert_refused(_run(*args, cwd=tmp_path), target)
    run = _run(*args, "--force", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert open_recording(target).message_counts()["/sim/truth"] == 50
    # in place: an older FILE.bak is the user's too
    src = tmp_path / "flight.mcap"
    src.write_bytes(recording.read_bytes())
    bak = _sentinel(tmp_path / "flight.mcap.bak")
    _assert_refused(_run("-m", "gcs", "log", "recover", str(src), cwd=tmp_path), bak)
    assert src.read_bytes() == recording.read_bytes()


def test_plot_refuses_a_folder_with_files_in_it(tmp_path, recording):
    out = tmp_path / "figs"
    out.mkdir()
    target = _sentinel(out / "notes.txt")
    run = _run("-m", "gcs", "plot", str(recording), "--out", str(out), cwd=tmp_path)
    assert run.returncode == 1 and str(out) in run.stderr and "--force" in run.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert target.read_bytes() == SENTINEL


def test_gesture_preview_and_record_refuse_existing_files(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for flag, name in (("--preview", "out.mp4"), ("--record", "out.mcap")):
        target = _sentinel(tmp_path / name)
        args = ["-m", "gcs", "gesture", "--images", str(frames), "--no-send", flag, str(target)]
        _assert_refused(_run(*args, cwd=tmp_path), target)


def test_launcher_and_fcu_record_refuse_an_existing_file(tmp_path):
    target = _sentinel(tmp_path / "flight.mcap")
    run = _run("-m", "gcs.launcher", "--record", str(target), "--sim-port", "0", cwd=tmp_path)
    _assert_refused(run, target)
    fleet = _sentinel(tmp_path / "fleet-v1.mcap")
    args = ["-m", "gcs.launcher", "-n", "2", "--record", str(tmp_path / "fleet.mcap")]
    _assert_refused(_run(*args, cwd=tmp_path), fleet)
    args = ["-m", "fcu", "--record", str(target), "--tcp", "-1", "--sim", "tcp:127.0.0.1:9"]
    _assert_refused(_run(*args, cwd=tmp_path), target)


# --- a GCS that vanishes and comes back resumes its streams ---------------------------------
def _udp_gcs(port: int):
    from pymavlink import mavutil

    from tests.e2e.stack import Vehicle

    gcs = Vehicle(mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250))
    gcs.wait_heartbeat()
    return gcs


def _rate_hz(v, kind: str, sim_s: float) -> float:
    """Messages of `kind` per second of sim time (their own time_boot_ms stamps)."""
    stamps: list[float] = []
    start = v.sim_time_s
    while v.sim_time_s - start < sim_s:
        msg = v.recv(2.0)
        if msg is not None and msg.get_type() == kind:
            stamps.append(v.sim_time_s)
    assert len(stamps) > 2, f"no {kind} stream"
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def test_a_gcs_that_vanishes_and_comes_back_gets_its_streams_at_the_rates_it_set(tmp_path):
    from pymavlink import mavutil

    from tests.e2e.stack import Stack

    _M = mavutil.mavlink
    stack = Stack(tmp_path).start()
    try:
        tcp = stack.connect()  # keeps sim time observable while the UDP GCS is away
        gcs = _udp_gcs(stack.gcs_udp_port)
        att, hud = _M.MAVLINK_MSG_ID_ATTITUDE, _M.MAVLINK_MSG_ID_VFR_HUD
        assert gcs.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 40_000) == _M.MAV_RESULT_ACCEPTED
        assert gcs.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, hud, 125_000) == _M.MAV_RESULT_ACCEPTED
        gcs.run_for(0.5)
        before = (_rate_hz(gcs, "ATTITUDE", 3.0), _rate_hz(gcs, "VFR_HUD", 3.0))
        gcs.close()  # vanish: the port is closed (ICMP port unreachable), no heartbeats
        tcp.run_for(10.0)
        gcs = _udp_gcs(stack.gcs_udp_port)  # back on the same port
        gcs.conn.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.run_for(0.5)
        after = (_rate_hz(gcs, "ATTITUDE", 3.0), _rate_hz(gcs, "VFR_HUD", 3.0))
        print(f"GCS away 10 s sim: ATTITUDE {before[0]:.2f} -> {after[0]:.2f} Hz, "
              f"VFR_HUD {before[1]:.2f} -> {after[1]:.2f} Hz")  # fmt: skip
        assert before[0] == pytest.approx(25.0, rel=0.05)
        assert before[1] == pytest.approx(8.0, rel=0.05)
        assert after[0] == pytest.approx(25.0, rel=0.05)
        assert after[1] == pytest.approx(8.0, rel=0.05)
        assert stack.proc is not None and stack.proc.poll() is None, "the stack fell over"
        gcs.close()
        tcp.close()
    finally:
        stack.stop()
    assert not any("Traceback" in line for line in stack.output), "\n".join(stack.output)
