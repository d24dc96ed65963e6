"""Fuzz the MCAP reader with damaged copies of real recordings made by the real recorder.

Every damaged file either opens (salvage: every remaining message iterates, counts and summary
work, JSON channels decode) or raises `RecordingError`; no other exception ever escapes.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from logs.reader import RecordingError, open_recording
from logs.recorder import FlightRecorder
from tests.fuzz.mutators import damage, scaled
from tests.unit.logs.conftest import START_EPOCH_US, truth_sample, vehicle_frames

FILES = 1000  # damaged copies, x QUADSITL_FUZZ_SCALE
silent_losses: list[str] = []  # opened as complete, fewer messages than the index says


@pytest.fixture(scope="module")
def recording_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("rec") / "flight.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for i, (t_us, link, direction, raw) in enumerate(vehicle_frames(n_s=2.0)):
            rec.mavlink(t_us, link, direction, "127.0.0.1:14550", raw)
            if i % 10 == 0:
                rec.truth(t_us, truth_sample(t_us))
                rec.event(t_us, "mode", {"mode": "GUIDED"})
        rec.statustext(2_000_000, 6, "fuzz me")
    data = path.read_bytes()
    assert open_recording(path).complete
    return data


def _read_everything(path) -> int:
    rec = open_recording(path)
    n = sum(1 for _ in rec.messages())
    if n != sum(rec.message_counts().values()) and not rec.damage:
        silent_losses.append(str(path))
    sum(1 for _ in rec.json_messages())
    rec.summary_lines()
    rec.topics()
    return n


def test_damaged_recordings_open_with_salvage_or_raise_recording_error(tmp_path, recording_bytes):
    rng = np.random.default_rng(5)
    full = _read_everything_bytes(tmp_path, recording_bytes)
    kinds: Counter[str] = Counter()
    outcome: Counter[str] = Counter()
    salvaged = 0
    path = tmp_path / "damaged.mcap"
    n = scaled(FILES)
    for i in range(n):
        kind, data = damage(recording_bytes, rng)
        kinds[kind] += 1
        path.write_bytes(data)
        try:
            got = _read_everything(path)
        except RecordingError:
            outcome["RecordingError"] += 1
            continue
        except Exception as exc:  # the invariant under test
            pytest.fail(f"file {i} ({kind}, {len(data)} bytes): {type(exc).__name__}: {exc}")
        outcome["opened"] += 1
        salvaged += got
    per_file = salvaged / max(1, outcome["opened"])
    print(f"\nMCAP fuzz: {n} damaged files {dict(kinds)} -> {dict(outcome)}; "
          f"{per_file:.0f} of {full} messages salvaged per opened file")  # fmt: skip
    print(f"opened as complete but silently short: {len(silent_losses)}")
    assert outcome["opened"] > 0 and outcome["RecordingError"] > 0


def test_zeroed_chunk_behind_an_intact_index_is_reported_as_damage(tmp_path, recording_bytes):
    rng = np.random.default_rng(5)
    path = tmp_path / "zeroed.mcap"
    silent_losses.clear()
    tried = short = listed_at_open = 0
    for _ in range(200):
        kind, data = damage(recording_bytes, rng)
        if kind != "zeroed":
            continue
        tried += 1
        path.write_bytes(data)
        try:
            rec = open_recording(path)
            damage_at_open = list(rec.damage)
            _read_everything(path)
        except RecordingError:
            continue
        listed_at_open += bool(damage_at_open)
        short += sum(1 for _ in rec.messages()) != sum(rec.message_counts().values())
    assert tried > 10
    assert silent_losses == [], f"{len(silent_losses)} zeroed files read as complete but short"
    assert short == 0, f"{short} zeroed files yield fewer messages than their counts say"
    # the chunk CRCs catch the zeroing when the file is opened, not after a short read
    assert listed_at_open >= tried * 0.8, f"only {listed_at_open} of {tried} listed damage at open"


def _read_everything_bytes(tmp_path, data: bytes) -> int:
    p = tmp_path / "intact.mcap"
    p.write_bytes(data)
    return _read_everything(p)
