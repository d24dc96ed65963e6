"""The launcher's sim/fcu HIL link: TCP, or one private Unix socket per pair (--sim-link)."""

from __future__ import annotations

import os

import pytest

from gcs import launcher
from gcs.launcher import _fcu_cmd, _sim_cmd, build_parser, plan_fleet, with_unix_paths


def _plans(*argv: str):
    args = build_parser().parse_args(["--no-record", *argv])
    return args, plan_fleet(args)


def test_default_link_is_the_documented_one_and_tcp_passes_no_socket():
    args, plans = _plans()
    assert args.sim_link == launcher.DEFAULT_SIM_LINK
    args, plans = _plans("--sim-link", "tcp")
    assert "--unix" not in _sim_cmd(args, plans[0])
    fcu = _fcu_cmd(args, plans[0], "4560", "X")
    assert fcu[fcu.index("--sim") + 1] == "tcp:127.0.0.1:4560"


def test_unix_link_gives_each_pair_its_own_socket_and_keeps_the_tcp_ports(tmp_path):
    args, plans = _plans("--sim-link", "unix", "-n", "3")
    plans = with_unix_paths(plans, str(tmp_path))
    paths = [p.unix_path for p in plans]
    assert paths == [str(tmp_path / f"sim{i}.sock") for i in range(3)]
    for i, plan in enumerate(plans):
        sim = _sim_cmd(args, plan)
        assert sim[sim.index("--unix") + 1] == paths[i]
        assert sim[sim.index("--port") + 1] == str(4560 + i)  # external autopilots: TCP 4560+i
        fcu = _fcu_cmd(args, plan, str(4560 + i), "X")
        assert fcu[fcu.index("--sim") + 1] == f"unix:{paths[i]}"
    single = with_unix_paths(_plans("--sim-link", "unix")[1], str(tmp_path))
    assert single[0].unix_path == str(tmp_path / "sim.sock")


def test_bad_sim_link_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--sim-link", "carrier-pigeon"])
    assert exc.value.code == 2
    assert "--sim-link" in capsys.readouterr().err


def test_private_socket_directory_is_removed_when_the_stack_fails(tmp_path, monkeypatch, capsys):
    made = []

    def mkdtemp(prefix: str = "") -> str:
        path = tmp_path / f"{prefix}x"
        path.mkdir(mode=0o700)
        made.append(path)
        return str(path)

    monkeypatch.setattr(launcher.tempfile, "mkdtemp", mkdtemp)
    rc = launcher.main(
        ["--sim-link", "unix", "--no-record", "--quiet", "--sim-port", "0", "--tcp", "-1",
         "--airframe", "no_such_airframe"]
    )  # fmt: skip
    assert rc == 1
    assert "the sim did not start" in capsys.readouterr().err
    assert made and not os.path.exists(made[0])
