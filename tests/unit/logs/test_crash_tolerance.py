"""Killed writers, truncated and corrupt files: readable, little lost, clear errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from logs.reader import RecordingError, open_recording
from logs.recorder import FlightRecorder
from logs.recover import recover

from .conftest import START_EPOCH_US, vehicle_frames

ROOT = Path(__file__).resolve().parents[3]

CHILD = textwrap.dedent("""
    import sys, time
    from pymavlink.dialects.v20 import ardupilotmega as mavlink
    from logs.recorder import FlightRecorder
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rec = FlightRecorder(sys.argv[1], start_epoch_us=0, flush_interval_s=0.25,
                         backend=sys.argv[2])
    print("started", flush=True)
    while True:  # one frame per ms, stamped with wall time so loss can be measured
        now_us = time.time_ns() // 1000
        rec.mavlink(now_us, "gcs", "tx", "127.0.0.1:14550",
                    bytes(mavlink.MAVLink_system_time_message(now_us, 0).pack(mav)))
        time.sleep(0.001)
""")


def _run_and_kill(path: Path, backend: str, *, whole_group: bool) -> float:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), backend],
        stdout=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
    try:
        assert proc.stdout.readline().strip() == b"started"
        time.sleep(1.5)  # several flushes happen
        killed_at = time.time()
        if whole_group:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()
    return killed_at


def _wait_for_footer(path: Path, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.stat().st_size > 16 and path.read_bytes()[-8:] == b"\x89MCAP0\r\n":
            return
        time.sleep(0.05)


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_sigkilled_writer_leaves_a_readable_file_losing_at_most_one_second(tmp_path, backend):
    path = tmp_path / "killed.mcap"
    killed_at = _run_and_kill(path, backend, whole_group=True)
    rec = open_recording(path)
    assert not rec.complete and not rec.indexed
    times = [t for ch, t, _ in rec.messages(topics=["/mavlink/gcs/tx"])]
    assert len(times) > 500
    lost_s = killed_at - times[-1] / 1e9
    assert 0 <= lost_s <= 1.0
    decoded = rec.message_counts()["/mavlink/decoded/SYSTEM_TIME"]
    assert decoded == len(times)


def test_killing_only_the_recording_process_lets_the_worker_finish_the_file(tmp_path):
    path = tmp_path / "parent_killed.mcap"
    killed_at = _run_and_kill(path, "process", whole_group=False)
    _wait_for_footer(path)
    rec = open_recording(path)
    assert rec.complete and rec.indexed
    last = max(t for _c, t, _ in rec.messages(topics=["/mavlink/gcs/tx"]))
    assert killed_at - last / 1e9 <= 1.0


def _records(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of the top-level records of a complete MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data) - 8:
        out.append((pos, data[pos]))
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    return out


@pytest.fixture(scope="module")
def complete_file(tmp_path_factory) -> tuple[Path, list[bytes]]:
    path = tmp_path_factory.mktemp("logs") / "ref.mcap"
    frames = vehicle_frames(n_s=4.0)
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for i, (t_us, link, direction, raw) in enumerate(frames):
            rec.mavlink(t_us, link, direction, "p", raw)
            if i % 150 == 149:
                rec.flush()  # several chunks, like a real 1 Hz-flushed run
    return path, [raw for *_x, raw in sorted(frames)]


def test_truncated_files_salvage_every_complete_chunk(complete_file):
    path, originals = complete_file
    data = path.read_bytes()
    original_set = set(originals)
    rng = np.random.default_rng(6)
    previous = -1
    for cut in sorted(rng.integers(9, len(data) - 1, size=25)):
        cut_path = path.with_name(f"cut{cut}.mcap")
        cut_path.write_bytes(data[:cut])
        rec = open_recording(cut_path)
        raws = [d for ch, _t, d in rec.messages() if ch.message_encoding == "mavlink"]
        assert set(raws) <= original_set  # nothing invented, every frame byte-exact
        assert len(raws) >= previous  # a longer prefix never yields less
        previous = len(raws)
        assert not rec.complete and rec.summary_lines()
    # the last cut before the summary still holds (nearly) all frames
    assert previous >= len(originals) - 150


def test_truncated_mid_chunk_keeps_the_complete_messages_inside_it(tmp_path):
    # zstd decodes block by block (128 KiB), so a big chunk is partly salvageable
    path = tmp_path / "one_chunk.mcap"
    frames = vehicle_frames(n_s=2.0, rate_hz=500)
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for t_us, link, direction, raw in frames:
            rec.mavlink(t_us, link, direction, "p", raw)
    data = path.read_bytes()
    chunk_at = next(off for off, op in _records(data) if op == 0x06)
    cut = path.with_name("mid.mcap")
    cut.write_bytes(data[: chunk_at + (len(data) - chunk_at) // 3])
    rec = open_recording(cut)
    kept = [d for ch, _t, d in rec.messages() if ch.message_encoding == "mavlink"]
    assert 0 < len(kept) < len(frames)
    assert any("truncated chunk" in line for line in rec.summary_lines())


def test_corrupt_middle_chunk_is_skipped_and_later_chunks_are_read(complete_file, tmp_path):
    path, originals = complete_file
    data = bytearray(path.read_bytes())
    chunks = [off for off, op in _records(bytes(data)) if op == 0x06]
    first_chunk, second = chunks[0], chunks[1]
    for i in range(first_chunk + 40, first_chunk + 400):
        data[i] ^= 0x5A
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data[:-100]))  # and no footer
    rec = open_recording(bad)
    raws = [d for ch, _t, d in rec.messages() if ch.message_encoding == "mavlink"]
    assert set(raws) <= set(originals)
    assert len(raws) > len(originals) // 2
    assert rec.damage and second > first_chunk


def test_a_zeroed_chunk_header_behind_an_intact_index_is_damage_not_an_empty_chunk(
    complete_file, tmp_path
):
    """Zeroing a chunk's header from its sizes on (compression "", size 0, CRC 0) leaves a
    chunk that would check out as an empty, uncompressed one: it must be found at open."""
    path, originals = complete_file
    data = bytearray(path.read_bytes())
    chunk_at = [off for off, op in _records(bytes(data)) if op == 0x06][1]
    data[chunk_at + 25 : chunk_at + 400] = bytes(375)  # uncompressed size onwards
    bad = tmp_path / "zeroed_header.mcap"
    bad.write_bytes(bytes(data))
    rec = open_recording(bad)
    assert not rec.indexed and rec.damage  # read linearly, the loss listed
    raws = [d for ch, _t, d in rec.messages() if ch.message_encoding == "mavlink"]
    assert set(raws) <= set(originals)
    assert 0 < len(raws) < len(originals)
    assert len(raws) == sum(
        n for topic, n in rec.message_counts().items() if not topic.startswith("/mavlink/decoded")
    )


def test_non_mcap_and_empty_files_raise_recording_error(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(RecordingError, match="not an MCAP file"):
        open_recording(junk)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        open_recording(empty)
    with pytest.raises(RecordingError, match="cannot open"):
        open_recording(tmp_path / "missing.mcap")
    garbage_after_magic = tmp_path / "g.mcap"
    garbage_after_magic.write_bytes(b"\x89MCAP0\r\n" + np.random.default_rng(2).bytes(3000))
    rec = open_recording(garbage_after_magic)
    assert list(rec.messages()) == [] and rec.damage


def test_recover_rewrites_a_killed_file_whole(complete_file, tmp_path):
    path, _originals = complete_file
    data = path.read_bytes()
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[: len(data) * 2 // 3])
    before = [d for ch, _t, d in open_recording(killed).messages()]
    report = recover(killed)
    assert report.backup is not None and report.backup.exists()
    rec = open_recording(killed)
    assert rec.complete and rec.indexed
    after = [d for ch, _t, d in rec.messages()]
    assert after == before and report.messages == len(before)
    assert rec.metadata["quadsitl"]["start_epoch_us"] == str(START_EPOCH_US)
