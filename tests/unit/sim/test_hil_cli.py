"""`sim` command line: help, argument errors exit 2 with a reason."""

from __future__ import annotations

import pytest

from sim.cli import build_parser, main


@pytest.mark.parametrize(
    "argv",
    [
        ["--port", "70000"],
        ["--speed", "-3"],
        ["--speed", "fast"],
        ["--home", "1,2"],
        ["--home", "95,0,0"],
        ["--spawn-alt", "-1"],
        ["--physics-rate", "0"],
        ["--rig", "sideways"],
        ["--gust", "5,0,1"],
        ["--stop-at", "-1"],
        ["--stop-at", "soon"],
        ["--stop-at", "40000"],
        ["serve", "--no-such-option"],
        ["frobnicate"],
    ],
)
def test_bad_arguments_exit_2_with_a_reason(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["serve", "--help"], ["linearize", "--help"]])
def test_help_everywhere_exits_0(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    assert "usage: sim" in capsys.readouterr().out


def test_serve_is_the_default_subcommand_and_defaults_are_sane():
    args = build_parser().parse_args(["serve"])
    assert (args.port, args.bind, args.speed, args.sensor_rate) == (4560, "127.0.0.1", 1.0, 400.0)
    assert args.home.lat_deg == pytest.approx(-35.363261)
    speed_max = build_parser().parse_args(["serve", "--speed", "max"])
    assert speed_max.speed is None
    assert args.stop_at == 0.0
    assert build_parser().parse_args(["serve", "--stop-at", "12.5"]).stop_at == 12.5


def test_help_documents_stop_at_as_a_pause(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    top = capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    serve = capsys.readouterr().out
    for text in (top, serve):
        assert "--stop-at" in text and "Gazebo's pause" in text


def test_unknown_airframe_exits_2(capsys):
    assert main(["serve", "--airframe", "no_such_frame", "--port", "0"]) == 2
    assert "airframe" in capsys.readouterr().err


def test_airframes_lists_presets_with_mass_and_hover_throttle(capsys):
    assert main(["airframes"]) == 0
    out = capsys.readouterr().out
    iris = next(line for line in out.splitlines() if line.startswith("iris "))
    mass, hover = (float(v) for v in iris.split()[2:4])
    assert mass == 1.5
    assert 0.3 < hover < 0.7
    assert "needs --force-airframe" in out  # the literal paper preset


def test_linearize_prints_a_b_and_the_impulse_comparison(capsys, tmp_path):
    png = tmp_path / "impulse.png"
    argv = ["linearize", "--airframe", "iris", "--duration", "0.3", "--out", str(png)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "A (16x16)" in out and "B (16x4)" in out
    assert "roll impulse" in out
    assert png.stat().st_size > 10_000


def test_unix_path_that_is_not_a_socket_exits_2_and_is_left_alone(tmp_path, capsys):
    path = tmp_path / "flight.mcap"
    path.write_bytes(b"precious")
    assert main(["serve", "--port", "0", "--unix", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--unix" in err and "is not a socket" in err
    assert path.read_bytes() == b"precious"
    assert build_parser().parse_args(["serve"]).unix is None
