"""tlog conversion, replay scheduling and UDP replay, flight info, plots, CLI commands."""

from __future__ import annotations

import argparse
import socket
import threading

import pytest
from pymavlink import mavutil

from gcs import log_commands
from logs import replay
from logs.info import summarize
from logs.plots import plot_recording
from logs.reader import open_recording
from logs.recorder import FlightRecorder
from logs.tlog import mcap_to_tlog, tlog_to_mcap

from .conftest import START_EPOCH_US, truth_sample


@pytest.fixture
def recording(tmp_path, frames):
    path = tmp_path / "flight.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        rec.set_home(47.4, 8.5, 400.0)
        for t_us, link, direction, raw in frames:
            rec.mavlink(t_us, link, direction, "127.0.0.1:14550", raw)
        for i in range(300):
            rec.truth(i * 10_000, truth_sample(i * 10_000))
            if i % 4 == 0:
                rec.controller(
                    i * 10_000,
                    "rate",
                    {"rate_sp_frd_rad_s": [0.1, 0.0, 0.0], "i_term": [0.0, 0.01 * i, 0.0]},
                )
        rec.event(1_000_000, "mode", {"mode": "GUIDED"})
    return path


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="gcs")
    sub = parser.add_subparsers(dest="command")
    log_commands.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_tlog_output_reads_in_pymavlink_with_the_same_messages(recording, frames, tmp_path):
    tlog = tmp_path / "flight.tlog"
    n = mcap_to_tlog(recording, tlog)
    assert n == len(frames)
    conn = mavutil.mavlink_connection(str(tlog))
    got = []
    while (msg := conn.recv_msg()) is not None:
        got.append((round(msg._timestamp * 1e6), bytes(msg.get_msgbuf())))
    conn.close()
    want = sorted((START_EPOCH_US + t, raw) for t, _l, _d, raw in frames)
    assert [raw for _t, raw in got] == [raw for _t, raw in want]
    assert all(abs(a[0] - b[0]) <= 1 for a, b in zip(got, want, strict=True))


def test_tlog_to_mcap_round_trip_keeps_frames_and_splits_directions(recording, frames, tmp_path):
    tlog = tmp_path / "flight.tlog"
    mcap_to_tlog(recording, tlog, links=["gcs"])
    back = tmp_path / "back.mcap"
    tlog_to_mcap(tlog, back)
    rec = open_recording(back)
    counts = rec.message_counts()
    gcs_frames = [f for f in frames if f[1] == "gcs"]
    assert counts["/mavlink/tlog/rx"] == sum(1 for f in gcs_frames if f[2] == "rx")
    assert counts["/mavlink/tlog/tx"] == sum(1 for f in gcs_frames if f[2] == "tx")
    raws = sorted(d for ch, _t, d in rec.messages() if ch.message_encoding == "mavlink")
    assert raws == sorted(f[3] for f in gcs_frames)
    assert counts["/mavlink/decoded/ATTITUDE"] == 150


def test_schedule_follows_recorded_timing_within_five_percent_with_injected_clock():
    frames = [(1_000_000_000 + i * 20_000_000, bytes([i])) for i in range(100)]  # 50 Hz, 2 s
    sched = replay.build_schedule(frames, speed=4.0)
    assert sched[-1].offset_s == pytest.approx(99 * 0.02 / 4.0)
    now = [0.0]
    sent: list[tuple[float, bytes]] = []

    def sleep(dt: float) -> None:
        now[0] += dt * 1.03  # a sleep that overshoots by 3 %

    stats = replay.run_schedule(
        sched, lambda raw: sent.append((now[0], raw)), clock=lambda: now[0], sleep=sleep
    )
    assert [raw for _t, raw in sent] == [bytes([i]) for i in range(100)]
    for (t, _raw), item in zip(sent, sched, strict=True):
        assert t == pytest.approx(item.offset_s, rel=0.05, abs=1e-9)
    assert stats.frames == 100 and stats.duration_s == pytest.approx(0.495, rel=0.05)


def test_schedule_window_and_bad_requests():
    frames = [(i * 1_000_000_000, bytes([i])) for i in range(10)]
    window = replay.build_schedule(frames, speed=1.0, start_s=2.0, end_s=5.0)
    assert [f.raw for f in window] == [b"\x02", b"\x03", b"\x04"]
    assert window[0].offset_s == 0.0 and window[-1].offset_s == 2.0
    assert all(f.offset_s == 0 for f in replay.build_schedule(frames, speed=float("inf")))
    with pytest.raises(replay.ReplayError, match="speed"):
        replay.build_schedule(frames, speed=0)
    with pytest.raises(replay.ReplayError, match="empty replay window"):
        replay.build_schedule(frames, start_s=5, end_s=2)
    with pytest.raises(replay.ReplayError, match="udpout"):
        replay.parse_target("127.0.0.1")
    assert replay.parse_target("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)


def test_udp_replay_reproduces_the_vehicle_message_sequence(recording, frames):
    rec = open_recording(recording)
    link = replay.choose_link(rec)
    assert link == "gcs"
    sched = replay.build_schedule(replay.tx_frames(rec, link), speed=50.0)
    listener = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="ardupilotmega")
    port = listener.port.getsockname()[1]
    received: list[str] = []
    expected = [raw for t, lk, d, raw in sorted(frames) if lk == "gcs" and d == "tx"]

    def listen() -> None:
        while len(received) < len(expected):
            msg = listener.recv_match(blocking=True, timeout=5)
            if msg is None:
                return
            received.append(bytes(msg.get_msgbuf()))

    thread = threading.Thread(target=listen)
    thread.start()
    replay.replay_to_udp(sched, f"udpout:127.0.0.1:{port}")
    thread.join(timeout=10)
    listener.close()
    assert received == expected


def test_info_reports_modes_altitude_and_distance(recording):
    info = summarize(open_recording(recording))
    assert [m for _t, m in info.modes] == ["STABILIZE", "GUIDED", "LAND"]
    assert [t for t, _m in info.modes] == pytest.approx([0.0, 1.0, 2.0], abs=1e-3)
    assert [a for _t, a in info.arming] == [False, True]
    assert info.max_altitude_m == pytest.approx(1.5 * 2.99)
    assert info.distance_m == pytest.approx(2.99 * (5**0.5))
    assert info.duration_s == pytest.approx(3.0, abs=0.01)


def test_plots_are_written_for_present_data_and_absent_data_is_reported(recording, tmp_path):
    report = plot_recording(open_recording(recording), tmp_path / "plots")
    names = {p.name for p in report.written}
    assert {
        "paper_angular_rates.png",
        "paper_position.png",
        "paper_attitude.png",
        "paper_rotor_speeds.png",
        "paper_forces_moments.png",
        "review_attitude.png",
        "fcu_rate.png",
    } <= names
    for path in report.written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000
    assert "review_battery" in report.skipped and "review_vibration" in report.skipped


def test_cli_commands_run_and_fail_cleanly(recording, tmp_path, capsys):
    assert _cli(["log", "info", str(recording)]) == 0
    out = capsys.readouterr().out
    assert "GUIDED" in out and "/mavlink/gcs/tx" in out
    tlog = tmp_path / "x.tlog"
    assert _cli(["log", "convert", str(recording), str(tlog)]) == 0
    assert _cli(["log", "convert", str(tlog), str(tmp_path / "y.mcap")]) == 0
    assert _cli(["log", "recover", str(recording), "--out", str(tmp_path / "r.mcap")]) == 0
    assert _cli(["plot", str(recording), "--out", str(tmp_path / "p")]) == 0
    capsys.readouterr()
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap")
    assert _cli(["log", "info", str(junk)]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
    assert _cli(["replay", str(recording), "--out", "tcp:1.2.3.4:5"]) == 1
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    assert (
        _cli(
            [
                "replay",
                str(recording),
                "--out",
                f"udpout:127.0.0.1:{port}",
                "--speed",
                "max",
                "--start",
                "1",
                "--end",
                "2",
            ]
        )
        == 0
    )
    sock.settimeout(2)
    assert sock.recv(300)
    sock.close()
