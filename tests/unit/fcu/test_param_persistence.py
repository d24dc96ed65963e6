"""Parameter saves survive SIGKILL at any moment: the file is always a whole old or new snapshot.

A child process saves generation after generation (three parameters that all encode the same
generation number g, so a torn or mixed file shows) and reports each g after `save` returns; it
is killed at seeded random moments. After every kill the file must load with no error, hold every
parameter, be one consistent generation, and be the last reported one or the one in flight.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fcu.core.param_defs import PARAM_DEFS
from fcu.core.params import ParameterStore, ParamSaveError, read_param_file

REPO = Path(__file__).resolve().parents[3]
KILLS = 30

CHILD = r"""
import sys
from fcu.core.params import ParameterStore
store = ParameterStore(sys.argv[1])
assert not store.load_errors, store.load_errors
g = int(store.get("ARMING_CHECK"))
print(f"start {g}", flush=True)
while True:
    g += 1
    store.set_many([("ARMING_CHECK", g), ("BATT_CAPACITY", g % 100001),
                    ("RTL_LOIT_TIME", g % 60001)])
    print(g, flush=True)
"""


def _generation(entries: list[tuple[str, float]]) -> int:
    values = dict(entries)
    g = int(values["ARMING_CHECK"])
    assert values["BATT_CAPACITY"] == g % 100001, "torn file: generations mixed"
    assert values["RTL_LOIT_TIME"] == g % 60001, "torn file: generations mixed"
    return g


def _kill_loop(path: Path, kills: int, seed: int) -> list[int]:
    """Start, let it save for a random while, SIGKILL, check the file; returns saves per run."""
    rng = np.random.default_rng(seed)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    saves_per_run: list[int] = []
    for k in range(kills):
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("start "), proc.stderr.read() if proc.stderr else first
        start_g = int(first.split()[1])
        time.sleep(float(rng.uniform(0.0, 0.05)))  # anywhere in write/fsync/replace
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        reported = [int(x) for x in out.split()]
        last = reported[-1] if reported else start_g
        saves_per_run.append(last - start_g)

        assert path.stat().st_size > 0, f"kill {k}: empty file"
        entries = read_param_file(path)  # raises on a corrupt file
        assert {n for n, _ in entries} == {d.name for d in PARAM_DEFS}, f"kill {k}: incomplete"
        g = _generation(entries)
        assert g in (last, last + 1), f"kill {k}: file has generation {g}, last saved {last}"
        store = ParameterStore(path)
        assert store.load_errors == [] and store.get("ARMING_CHECK") == g
    return saves_per_run


@pytest.mark.parametrize("suffix", [".parm", ".json"])
def test_sigkill_during_saves_never_leaves_a_corrupt_or_empty_file(tmp_path, suffix):
    path = tmp_path / f"params{suffix}"
    ParameterStore().save(path)  # generation 1 (ARMING_CHECK default) on disk before the first kill
    saves = _kill_loop(path, KILLS if suffix == ".parm" else KILLS // 3, seed=9)
    print(
        f"{suffix}: {len(saves)} kills survived, {sum(saves)} saves, "
        f"{sum(1 for s in saves if s == 0)} runs killed before their first save returned"
    )
    assert sum(saves) > len(saves), "the child hardly saved: the test did not exercise anything"
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != path.name]
    assert len(leftovers) <= 1, f"stale temporary files pile up: {leftovers}"


def test_a_failed_save_leaves_the_old_file_applies_in_memory_and_says_why(tmp_path):
    path = tmp_path / "params.parm"
    store = ParameterStore(path)
    store.set("BATT_CAPACITY", 4321)
    before = path.read_bytes()
    blocker = tmp_path / f".params.parm.tmp{os.getpid()}"
    blocker.mkdir()  # the temporary file cannot be created (stands in for EROFS/ENOSPC)
    with pytest.raises(ParamSaveError, match="cannot save parameters"):
        store.set("BATT_CAPACITY", 1234)
    assert path.read_bytes() == before
    assert store.get("BATT_CAPACITY") == 1234
    assert ParameterStore(path).get("BATT_CAPACITY") == 4321
