"""The launcher's --pace-quantum-ms: handed to every sim of the fleet, checked before any start."""

from __future__ import annotations

import pytest

from gcs import launcher
from gcs.launcher import _sim_cmd, build_parser, plan_fleet
from sim.cli import build_parser as sim_parser


def _sim_cmds(*argv: str) -> list[list[str]]:
    args = build_parser().parse_args(["--no-record", *argv])
    return [_sim_cmd(args, plan) for plan in plan_fleet(args)]


def test_default_leaves_one_vehicle_the_sims_own_quantum_and_gives_a_fleet_the_fleet_one():
    (cmd,) = _sim_cmds()
    assert "--pace-quantum-ms" not in cmd
    for cmd in _sim_cmds("-n", "2"):
        assert float(cmd[cmd.index("--pace-quantum-ms") + 1]) == launcher.FLEET_PACE_QUANTUM_MS


def test_an_explicit_quantum_wins_for_a_fleet_too():
    for cmd in _sim_cmds("-n", "2", "--pace-quantum-ms", "0"):
        assert float(cmd[cmd.index("--pace-quantum-ms") + 1]) == 0.0


def test_quantum_reaches_every_sim_and_the_sim_accepts_it():
    cmds = _sim_cmds("-n", "3", "--pace-quantum-ms", "50")
    assert len(cmds) == 3
    for cmd in cmds:
        value = cmd[cmd.index("--pace-quantum-ms") + 1]
        sim_args = sim_parser().parse_args(["serve", "--pace-quantum-ms", value])
        assert sim_args.pace_quantum_ms == 50.0


@pytest.mark.parametrize("bad", ["-1", "nan", "inf", "5000"])
def test_bad_quantum_is_an_argument_error_before_anything_starts(bad, capsys):
    with pytest.raises(SystemExit) as exc:
        launcher.main(["--no-record", "--quiet", f"--pace-quantum-ms={bad}"])
    assert exc.value.code == 2
    assert "--pace-quantum-ms" in capsys.readouterr().err
