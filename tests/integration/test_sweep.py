"""Batch sweeps for real: small sweeps flown serially, in 2 worker processes and as Ray tasks,
and the `gcs sweep` CLI end to end.

Ray 2.61 removed `ray.init(local_mode=True)` (it raises "local_mode is no longer supported"),
so the Ray test starts a real local Ray instance (a head on this machine, 2 CPUs, no dashboard)
once for the module and shuts it down at the end.
"""

import csv
import json
import math
import threading
from pathlib import Path

import pytest

from gcs.cli import main as gcs_main
from gcs.sweep.flight import run_flight
from gcs.sweep.runner import run_sweep
from gcs.sweep.spec import FlightSpec, MissionPlan, RunSpec, parse_spec
from sim.geo import CMAC_HOME

pytestmark = pytest.mark.filterwarnings("ignore:airframe")

# 2 points x 2 seeds, 8 s flights: a 10 m/s east gust for 2 s once the vehicle hovers at 3 m
GUST = """
[sweep]
name = "gust"
seeds = 2
[flight]
script = "takeoff"
alt_m = 3.0
duration_s = 8.0
[fixed]
gust_start_s = 5.0
gust_duration_s = 2.0
[grid]
gust_e_m_s = [0.0, 10.0]
"""


def same(results_a, results_b) -> bool:
    """Bit-exact equality of every metric (repr is exact for floats and makes NaN == NaN)."""
    return [(r.run_id, r.seed, r.params, repr(r.metrics), r.error) for r in results_a] == [
        (r.run_id, r.seed, r.params, repr(r.metrics), r.error) for r in results_b
    ]


@pytest.fixture(scope="module")
def gust_spec():
    return parse_spec(GUST)


@pytest.fixture(scope="module")
def serial(gust_spec):
    return run_sweep(gust_spec, workers=1)


@pytest.fixture(scope="module")
def ray_session():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_small_sweep_flies_every_run_without_error(serial):
    assert [r.run_id for r in serial] == [0, 1, 2, 3]
    assert [r.seed for r in serial] == [0, 1, 0, 1]
    for r in serial:
        assert r.error == "" and r.metrics["crash"] is False, (r.error, r.metrics)
        assert 7.0 < r.metrics["flight_time_s"] <= 8.0
        assert r.metrics["track_rms_vert_m"] < 0.2
        assert 3000.0 < r.metrics["energy_j"] < 8000.0  # ~600 W for 8 s on the 2.5 kg default
        assert r.metrics["overshoot_pct"] < 10.0


@pytest.mark.parametrize("extra_thread", [False, True], ids=["fork", "forkserver"])
def test_two_worker_processes_give_the_serial_metrics_bit_for_bit(gust_spec, serial,
                                                                  extra_thread):  # fmt: skip
    # a second thread in this process makes the local backend use forkserver instead of fork
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    if extra_thread:
        thread.start()
    try:
        parallel = run_sweep(gust_spec, workers=2)
    finally:
        stop.set()
    assert same(parallel, serial)


def test_a_gust_raises_tracking_error_and_tilt_for_every_seed(serial):
    calm = {r.seed: r.metrics for r in serial if r.param("gust_e_m_s") == 0.0}
    gust = {r.seed: r.metrics for r in serial if r.param("gust_e_m_s") == 10.0}
    for seed in (0, 1):
        print(f"seed {seed}: rms {calm[seed]['track_rms_3d_m']:.3f} -> "
              f"{gust[seed]['track_rms_3d_m']:.3f} m, tilt {calm[seed]['max_tilt_deg']:.1f} -> "
              f"{gust[seed]['max_tilt_deg']:.1f} deg")  # fmt: skip
        assert gust[seed]["track_rms_3d_m"] > 1.3 * calm[seed]["track_rms_3d_m"]
        assert gust[seed]["max_tilt_deg"] > calm[seed]["max_tilt_deg"] + 5.0


def test_ray_tasks_give_the_serial_metrics_bit_for_bit(gust_spec, serial, ray_session):
    seen = []
    results = run_sweep(gust_spec, ray="local", progress=lambda d, n, r: seen.append((d, n)))
    assert ray_session.is_initialized()  # the module's session was used, not shut down
    assert same(results, serial)
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_hopeless_roll_rate_damping_crashes():
    """D = 0.5 on roll and pitch turns sensor noise into bang-bang motor commands. The mixer
    keeps the average thrust fraction, but rotors that cannot follow lose thrust (T ~ omega^2):
    it falls. (With D = 0.5 on roll alone it survived the jerk-limited takeoff, though badly.)"""
    hopeless = "ATC_RAT_RLL_D = 0.5\nATC_RAT_PIT_D = 0.5"
    spec = parse_spec(GUST.replace("[grid]\ngust_e_m_s = [0.0, 10.0]", hopeless))
    r = run_flight(spec.runs()[0])
    print(r.metrics)
    assert r.metrics["crash"] is True
    assert "tilt" in r.metrics["crash_reason"] or "impact" in r.metrics["crash_reason"]
    assert r.metrics["max_tilt_deg"] > 60.0 or r.metrics["max_speed_m_s"] > 5.0
    assert r.metrics["flight_time_s"] < 7.9  # the run stops at the crash, before the 8 s end


def test_step_script_records_series_and_ends_at_the_target():
    spec = parse_spec("""
[sweep]
record_series = true
[flight]
script = "step"
alt_m = 3.0
step_ned_m = [0.0, 0.0, -1.0]
duration_s = 11.0
[fixed]
sensor_noise_scale = 0.0
""")
    r = run_flight(spec.runs()[0])
    assert r.error == "" and r.series is not None
    s = r.series
    assert len(s["t_s"]) == 11 * 400 and s["pos_ned_m"].shape == (4400, 3)
    # target: nothing before the step at climb_s(3) = 5.2 s, then 4 m up
    assert math.isnan(s["target_ned_m"][0, 2]) and s["target_ned_m"][-1, 2] == -4.0
    print(r.metrics)
    assert abs(s["pos_ned_m"][-1, 2] + 4.0) < 0.1
    assert r.metrics["final_dist_m"] < 0.1
    assert 0.0 <= r.metrics["overshoot_pct"] < 15.0  # the fcu's altitude-step spec
    assert 0.5 < r.metrics["settling_time_s"] < 5.8


def _plan(path: Path) -> None:
    lat0, lon0, alt0 = CMAC_HOME
    lat1 = lat0 + math.degrees(8.0 / 6_378_137.0)

    def item(seq, cmd, lat, lon, alt):
        return {"type": "SimpleItem", "command": cmd, "frame": 3, "autoContinue": True,
                "doJumpId": seq, "params": [0, 0, 0, None, lat, lon, alt]}  # fmt: skip

    plan = {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "cruiseSpeed": 5,
                    "hoverSpeed": 5, "plannedHomePosition": [lat0, lon0, alt0],
                    "items": [item(1, 22, 0, 0, 3.0), item(2, 16, lat1, lon0, 3.0),
                              item(3, 21, 0, 0, 0)]},
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }  # fmt: skip
    path.write_text(json.dumps(plan))


def test_mission_script_flies_the_plan_and_stops_once_disarmed(tmp_path: Path):
    _plan(tmp_path / "hop.plan")
    spec_file = tmp_path / "m.toml"
    spec_file.write_text('[sweep]\nrecord_series = true\n[flight]\nscript = "mission"\n'
                         'mission = "hop.plan"\nduration_s = 60.0\n')  # fmt: skip
    from gcs.sweep.spec import load_spec

    r = run_flight(load_spec(spec_file).runs()[0])
    assert r.error == "" and r.series is not None, r.error
    pos = r.series["pos_ned_m"]
    print(r.metrics, r.series["t_s"][-1])
    assert r.series["t_s"][-1] < 59.0  # stopped at disarm, well before the 60 s limit
    assert abs(pos[-1, 0] - 8.0) < 1.0 and abs(pos[-1, 2]) < 0.2  # landed at the waypoint
    assert not r.metrics["crash"] and r.metrics["final_dist_m"] < 1.0


def test_a_refused_command_ends_the_run_with_the_reason():
    plan = MissionPlan("bad", ((9999, 3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0, True),), None)
    r = run_flight(RunSpec(0, 0, (), FlightSpec("mission", mission=plan)))
    assert "mission upload refused" in r.error and "start_mission refused" in r.error
    assert r.metrics["flight_time_s"] == 0.0 and r.metrics["crash"] is False


SMALL = """
[sweep]
name = "cli"
seeds = [3]
[flight]
script = "takeoff"
alt_m = 2.0
duration_s = 5.0
[grid]
mass_scale = [0.9, 1.2]
"""


def test_cli_writes_table_parquet_plots_and_spec(tmp_path: Path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SMALL)
    out = tmp_path / "out"
    code = gcs_main(["sweep", str(spec_file), "--out", str(out), "--workers", "1"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "2 runs (0 crashed, 0 with errors)" in captured.out
    for name in ("runs.csv", "runs.parquet", "summary.png", "param_mass_scale.png", "spec.toml"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "spec.toml").read_text() == SMALL
    with (out / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["mass_scale"]) for r in rows] == [0.9, 1.2]
    energy = [float(r["energy_j"]) for r in rows]
    assert energy[1] > energy[0] * 1.2  # 33 % more mass: ~1.33^1.5 = 1.5x the hover power
    direct = run_flight(parse_spec(SMALL).runs()[1])
    assert float(rows[1]["energy_j"]) == direct.metrics["energy_j"]  # CSV floats are exact
    import pyarrow.parquet as pq

    table = pq.read_table(out / "runs.parquet").to_pydict()
    assert table["energy_j"] == energy and table["crash"] == [False, False]
    # a second run into the same folder is refused without --force, accepted with it
    assert gcs_main(["sweep", str(spec_file), "--out", str(out), "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err


def test_cli_runs_the_sweep_as_ray_tasks(tmp_path: Path, capsys, ray_session, serial):
    spec_file = tmp_path / "gust.toml"
    spec_file.write_text(GUST.replace("[0.0, 10.0]", "[0.0]"))  # the calm half: runs 0, 1
    out = tmp_path / "ray"
    code = gcs_main(["sweep", str(spec_file), "--out", str(out), "--ray", "local", "--no-plots"])
    assert code == 0, capsys.readouterr().err
    with (out / "runs.csv").open() as f:
        energy = [float(r["energy_j"]) for r in csv.DictReader(f)]
    assert energy == [r.metrics["energy_j"] for r in serial[:2]]
    assert not (out / "summary.png").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sweep", "SPEC", "--out", "OUT", "--workers", "0"], "--workers"),
        (["sweep", "SPEC"], "--out"),
        (["sweep", "SPEC", "--out", "OUT", "--bogus"], "unrecognized"),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, message, tmp_path: Path, capsys):
    argv = [a.replace("SPEC", str(tmp_path / "s.toml")).replace("OUT", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as info:
        gcs_main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err.splitlines()[-1], err  # (top-level gcs parser errors add a usage line)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[flight\nscript = "takeoff"\n', "not valid TOML"),
        ('[flight]\nscript = "takeoff"\n[grid]\nATC_RAT_RLL_P = [7.0]\n', "grid.ATC_RAT_RLL_P"),
    ],
)
def test_cli_broken_or_invalid_spec_exits_2_naming_the_problem(text, message, tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(text)
    assert gcs_main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
