"""The launcher's CPU placement: one CPU per lockstep sim/fcu pair, the recorder elsewhere."""

import os
import subprocess
import sys

import pytest

from gcs.launcher import build_parser, pair_cpus
from logs.recorder_worker import RECORDER_CPUS_ENV


def test_pairs_go_round_robin_over_the_allowed_cpus():
    assert pair_cpus(3, {4, 1}) == [1, 4, 1]
    assert pair_cpus(1, {0, 1}) == [0]


def test_nothing_is_pinned_without_affinity_support_or_with_one_cpu():
    assert pair_cpus(2, None) == [None, None]
    assert pair_cpus(2, {3}) == [None, None]


def test_cpu_pin_option_defaults_to_auto_and_refuses_other_words(capsys):
    assert build_parser().parse_args([]).cpu_pin == "auto"
    assert build_parser().parse_args(["--cpu-pin", "off"]).cpu_pin == "off"
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--cpu-pin", "fast"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def _affinity_in_child(env_value: str | None, pin_parent: set[int]) -> set[int]:
    code = (
        "import os, sys\n"
        "from logs.recorder_worker import move_to_recorder_cpus\n"
        "move_to_recorder_cpus()\n"
        "print(','.join(str(c) for c in sorted(os.sched_getaffinity(0))))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != RECORDER_CPUS_ENV}
    if env_value is not None:
        env[RECORDER_CPUS_ENV] = env_value
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, pin_parent),  # inherited, as from the fcu
    )  # fmt: skip
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    return {int(c) for c in out.strip().split(",")}


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux CPU affinity API")
def test_recorder_worker_moves_to_the_cpus_the_launcher_named():
    allowed = os.sched_getaffinity(0)
    first = min(allowed)
    rest = allowed - {first}
    if rest:  # a 2+ CPU machine: the worker leaves the pair's CPU
        named = ",".join(str(c) for c in sorted(rest))
        assert _affinity_in_child(named, {first}) == rest
    # unset or garbage: the worker stays on what it inherited
    assert _affinity_in_child(None, {first}) == {first}
    assert _affinity_in_child("x,y", {first}) == {first}
