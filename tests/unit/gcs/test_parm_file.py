"""ArduPilot `.parm` files: both dialects, comments, float32-exact round trips, bad lines."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.param_client import same_value
from gcs.param_commands import diff_lines
from gcs.parm_file import ParmFileError, parse_parm, read_parm, write_parm


def test_reads_mission_planner_and_mavproxy_dialects_with_comments():
    text = (
        "# saved by Mission Planner\n"
        "ATC_RAT_RLL_P,0.135\n"
        "RTL_ALT 1500   # cm\n"
        "WPNAV_SPEED\t500\n"
        "\n"
        "sim_dist_fx,-2.5\n"
    )
    assert parse_parm(text) == [
        ("ATC_RAT_RLL_P", 0.135),
        ("RTL_ALT", 1500.0),
        ("WPNAV_SPEED", 500.0),
        ("SIM_DIST_FX", -2.5),
    ]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("RTL_ALT", "expected NAME,VALUE"),
        ("RTL_ALT,1,2", "expected NAME,VALUE"),
        ("RTL_ALT,abc", "bad value"),
        ("RTL-ALT,3", "bad parameter name"),
        ("A_NAME_LONGER_THAN_16,3", "bad parameter name"),
        ("RTL_ALT,nan", "finite"),
    ],
)
def test_bad_lines_name_file_and_line(line, message):
    with pytest.raises(ParmFileError, match=message) as err:
        parse_parm(f"# ok\n{line}\n", source="x.parm")
    assert str(err.value).startswith("x.parm:2:")


def test_write_then_read_is_exact_in_float32_and_sorted(tmp_path):
    values = {"B_FLOAT": float(np.float32(0.15)), "A_INT": 7.0, "C_SMALL": float(np.float32(1e-4))}
    path = write_parm(tmp_path / "p.parm", values, integers=["A_INT"], header="test")
    text = path.read_text()
    assert text.splitlines() == ["# test", "A_INT,7", "B_FLOAT,0.15", "C_SMALL,0.0001"]
    back = dict(read_parm(path))
    assert all(same_value(back[n], v, 9) for n, v in values.items())


def test_save_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "p.parm"
    write_parm(path, {"X": 1.0})
    with pytest.raises(ParmFileError, match="--force"):
        write_parm(path, {"X": 2.0})
    write_parm(path, {"X": 2.0}, force=True)
    assert read_parm(path) == [("X", 2.0)]


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParmFileError, match="no such file"):
        read_parm(tmp_path / "none.parm")


def test_same_value_compares_as_the_wire_does():
    assert same_value(0.15, float(np.float32(0.15)), 9)  # REAL32
    assert not same_value(0.15, 0.1501, 9)
    assert same_value(3.0, 3.0000001, 6)  # INT32
    assert not same_value(3.0, 4.0, 6)
    assert not same_value(float("nan"), float("nan"), 9)


def test_diff_lists_changed_and_one_sided_parameters():
    left = {"A": 1.0, "B": 2.0, "C": 3.0}
    right = {"A": 1.0, "B": 2.5, "D": 4.0}
    lines = diff_lines(left, right, {}, "file", "vehicle")
    assert [ln.split()[0] for ln in lines] == ["B", "C", "D"]
    assert "file: 2  vehicle: 2.5" in lines[0]
    assert "only in file: 3" in lines[1] and "only in vehicle: 4" in lines[2]
