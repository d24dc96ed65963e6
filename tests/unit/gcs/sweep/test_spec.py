"""Sweep specs: TOML -> SweepSpec -> runs; bad specs name the offending key."""

import json
from pathlib import Path

import pytest

from gcs.sweep.spec import SpecError, load_spec, parse_spec

GRID = """
[sweep]
name = "gains"
seeds = 2
[flight]
script = "step"
alt_m = 4.0
step_ned_m = [1.0, 0.0, 0.0]
[fixed]
airframe = "iris"
wind_n_m_s = 3.0
[grid]
ATC_RAT_RLL_P = [0.1, 0.15, 0.2]
wind_n_m_s = [0.0, 5.0]
"""

MC = """
[sweep]
seed = 7
seeds = [4, 9]
[flight]
script = "takeoff"
[monte_carlo]
samples = 5
mass_scale = { uniform = [0.9, 1.1] }
wind_e_m_s = { normal = [0.0, 2.0] }
airframe = { choice = ["iris", "x500"] }
PSC_POSZ_P = { loguniform = [0.5, 2.0] }
"""


def test_grid_expands_to_the_cartesian_product_times_seeds():
    spec = parse_spec(GRID)
    runs = spec.runs()
    assert spec.n_points == 6 and len(runs) == 12
    assert [r.run_id for r in runs] == list(range(12))
    assert [r.seed for r in runs[:4]] == [0, 1, 0, 1]
    assert spec.swept == ("ATC_RAT_RLL_P", "wind_n_m_s")
    first, last = runs[0], runs[-1]
    assert first.param("ATC_RAT_RLL_P") == 0.1 and first.param("wind_n_m_s") == 0.0
    assert last.param("ATC_RAT_RLL_P") == 0.2 and last.param("wind_n_m_s") == 5.0
    assert first.param("airframe") == "iris"
    # a swept parameter overrides the fixed value instead of appearing twice
    assert [k for k, _ in first.params].count("wind_n_m_s") == 1
    assert first.flight.step_ned_m == (1.0, 0.0, 0.0) and first.flight.alt_m == 4.0


def test_monte_carlo_is_seeded_and_repeats_exactly():
    a, b = parse_spec(MC).runs(), parse_spec(MC).runs()
    assert len(a) == 10
    assert a == b
    scales = [r.param("mass_scale") for r in a]
    assert all(0.9 <= s <= 1.1 for s in scales)
    assert len(set(scales)) == 5  # one draw per sample, shared by its two seeds
    assert {r.param("airframe") for r in a} <= {"iris", "x500"}
    assert all(0.5 <= r.param("PSC_POSZ_P") <= 2.0 for r in a)
    assert [r.seed for r in a[:2]] == [4, 9]
    other = parse_spec(MC.replace("seed = 7", "seed = 8")).runs()
    assert [r.param("mass_scale") for r in other] != scales


def test_no_sweep_table_gives_one_point_per_seed():
    spec = parse_spec('[sweep]\nseeds = 3\n[flight]\nscript = "takeoff"\n')
    assert [r.seed for r in spec.runs()] == [0, 1, 2]
    assert spec.runs()[0].params == ()


def test_mission_file_is_read_relative_to_the_spec(tmp_path: Path):
    plan = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": 3,
            "vehicleType": 2,
            "cruiseSpeed": 5,
            "hoverSpeed": 5,
            "plannedHomePosition": [-35.36, 149.16, 584.0],
            "items": [
                {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
                 "doJumpId": 1, "params": [0, 0, 0, None, 0, 0, 10]},
                {"type": "SimpleItem", "command": 21, "frame": 3, "autoContinue": True,
                 "doJumpId": 2, "params": [0, 0, 0, None, 0, 0, 0]},
            ],
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }  # fmt: skip
    (tmp_path / "m.plan").write_text(json.dumps(plan))
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('[flight]\nscript = "mission"\nmission = "m.plan"\n')
    mission = load_spec(spec_file).flight.mission
    assert mission is not None
    assert [i[0] for i in mission.items] == [22, 21]
    assert mission.home == (-35.36, 149.16, 584.0)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('[flight]\nscript = "loop"\n', "flight.script"),
        ("[sweep]\nseeds = 2\n", "flight: missing"),
        ('[flight]\nscript = "takeoff"\nalt_m = -3\n', "flight.alt_m"),
        ('[flight]\nscript = "takeoff"\naltitude = 3\n', "flight.altitude"),
        ('[flight]\nscript = "takeoff"\n[grid]\nATC_RAT_RLL_P = 0.1\n', "grid.ATC_RAT_RLL_P"),
        ('[flight]\nscript = "takeoff"\n[grid]\nATC_RAT_RLL_P = [0.1, 9.0]\n',
         "grid.ATC_RAT_RLL_P"),
        ('[flight]\nscript = "takeoff"\n[grid]\nNOT_A_PARAM = [1.0]\n', "grid.NOT_A_PARAM"),
        ('[flight]\nscript = "takeoff"\n[fixed]\nwindspeed = 3.0\n', "fixed.windspeed"),
        ('[flight]\nscript = "takeoff"\n[fixed]\nairframe = "no_such_frame"\n',
         "fixed.airframe"),
        ('[flight]\nscript = "takeoff"\n[fixed]\nmass_scale = "big"\n', "fixed.mass_scale"),
        ('[flight]\nscript = "takeoff"\n[monte_carlo]\nsamples = 0\nmass_scale = '
         "{ uniform = [1, 2] }\n", "monte_carlo.samples"),
        ('[flight]\nscript = "takeoff"\n[monte_carlo]\nsamples = 3\nmass_scale = '
         "{ gamma = [1, 2] }\n", "monte_carlo.mass_scale"),
        ('[flight]\nscript = "takeoff"\n[monte_carlo]\nsamples = 3\nmass_scale = '
         "{ uniform = [2, 1] }\n", "monte_carlo.mass_scale.uniform"),
        ('[flight]\nscript = "takeoff"\n[grid]\nmass_kg = [1.0]\n[monte_carlo]\nsamples = 2\n',
         "grid, monte_carlo"),
        ('[sweep]\nseeds = 0\n[flight]\nscript = "takeoff"\n', "sweep.seeds"),
        ('[sweep]\nseeds = [1, 1]\n[flight]\nscript = "takeoff"\n', "sweep.seeds"),
        ('[flight]\nscript = "step"\nstep_ned_m = [1, 2]\n', "flight.step_ned_m"),
        ('[flight]\nscript = "mission"\n', "flight.mission"),
        ('[flight]\nscript = "mission"\nmission = "missing.plan"\n', "flight.mission"),
        ('[flight]\nscript = "takeoff"\n[fixed]\nmass_kg = 2.0\nmass_scale = 1.1\n',
         "mass_scale"),
        ('[flight]\nscript = "takeoff"\n[grid]\nseed = [1, 2]\n', "grid.seed"),
        ('[fight]\nscript = "takeoff"\n', "fight"),
    ],
)  # fmt: skip
def test_bad_spec_is_refused_with_the_key_named(text: str, key: str, tmp_path: Path):
    with pytest.raises(SpecError) as info:
        parse_spec(text, base_dir=tmp_path)
    assert str(info.value).startswith(key), str(info.value)


def test_broken_toml_says_so():
    with pytest.raises(SpecError, match="not valid TOML"):
        parse_spec('[flight\nscript = "takeoff"\n')


def test_missing_file_is_a_spec_error(tmp_path: Path):
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "nope.toml")


def test_every_example_spec_is_valid():
    examples = sorted((Path(__file__).parents[4] / "examples" / "sweeps").glob("*.toml"))
    assert len(examples) >= 3
    for path in examples:
        assert load_spec(path).runs(), path
