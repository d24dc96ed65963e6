"""ParameterStore: declarations, ranges, NaN, callbacks, atomic persistence, corrupt files."""

import json
import math

import pytest

from fcu.core.param_defs import PARAM_DEFS, ParamType
from fcu.core.params import ParamError, ParameterStore

ARDUCOPTER_NAMES = [
    "ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D", "ATC_RAT_RLL_FF", "ATC_RAT_RLL_FLTD",
    "ATC_RAT_RLL_IMAX", "ATC_RAT_PIT_P", "ATC_RAT_YAW_P", "ATC_ANG_RLL_P", "ATC_ANG_PIT_P",
    "ATC_ANG_YAW_P", "ATC_ACCEL_R_MAX", "ANGLE_MAX", "PSC_POSZ_P", "PSC_VELZ_P", "PSC_ACCZ_P",
    "PSC_ACCZ_I", "PSC_ACCZ_D", "PSC_POSXY_P", "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D",
    "WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_RADIUS", "WPNAV_ACCEL",
    "PILOT_SPEED_UP", "PILOT_SPEED_DN", "RTL_ALT", "RTL_ALT_FINAL", "RTL_SPEED", "RTL_LOIT_TIME",
    "LAND_SPEED", "LAND_SPEED_HIGH", "LAND_ALT_LOW", "DISARM_DELAY", "ARMING_CHECK",
    "SYSID_THISMAV", "SYSID_MYGCS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "BATT_LOW_VOLT",
    "BATT_CRT_VOLT", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "BATT_LOW_TIMER", "BATT_ARM_VOLT",
    "MOT_SPIN_ARM", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_THST_EXPO", "MOT_THST_HOVER",
    "MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MIN", "FRAME_CLASS", "FRAME_TYPE", "AHRS_EKF_TYPE",
    "FENCE_ENABLE",
]  # fmt: skip


def test_declarations_are_unique_short_and_defaults_in_range():
    names = [d.name for d in PARAM_DEFS]
    assert len(names) == len(set(names))
    for d in PARAM_DEFS:
        assert len(d.name) <= 16, d.name
        assert d.min <= d.default <= d.max, d.name
        assert d.doc, d.name


def test_arducopter_names_exist():
    store = ParameterStore()
    missing = [n for n in ARDUCOPTER_NAMES if n not in store]
    assert missing == []


def test_index_order_is_stable_and_round_trips():
    store = ParameterStore()
    assert store.name_at(0) == "SYSID_THISMAV"
    for i, d in enumerate(PARAM_DEFS):
        assert store.index_of(d.name) == i
    with pytest.raises(ParamError, match="out of range"):
        store.name_at(len(PARAM_DEFS))


def test_out_of_range_and_nan_are_refused_with_reason():
    store = ParameterStore()
    with pytest.raises(ParamError, match=r"ANGLE_MAX: 9000 out of range \[1000, 8000\] cdeg"):
        store.set("ANGLE_MAX", 9000)
    with pytest.raises(ParamError, match="NaN refused"):
        store.set("PSC_POSZ_P", math.nan)
    with pytest.raises(ParamError, match="unknown parameter"):
        store.set("NOPE", 1)
    with pytest.raises(ParamError, match="not an integer"):
        store.set("DISARM_DELAY", 2.5)
    assert store.get("ANGLE_MAX") == 3000


def test_float_values_are_stored_as_float32_and_ints_as_int():
    store = ParameterStore()
    v = store.set("PSC_POSZ_P", 1.1)
    assert v != 1.1 and v == pytest.approx(1.1, rel=1e-7)
    assert isinstance(store.set("DISARM_DELAY", 5.0), int)
    assert all(t in ParamType for t in (d.type for d in PARAM_DEFS))


def test_change_callbacks_fire_once_per_accepted_change():
    store = ParameterStore()
    seen = []
    store.subscribe(lambda n, v: seen.append((n, v)))
    store.set("RTL_ALT", 2000)
    store.set("RTL_ALT", 2000)  # unchanged -> no callback
    with pytest.raises(ParamError):
        store.set("RTL_ALT", -5)
    assert seen == [("RTL_ALT", 2000.0)]


@pytest.mark.parametrize("suffix", [".parm", ".json"])
def test_values_persist_across_instances(tmp_path, suffix):
    path = tmp_path / f"params{suffix}"
    a = ParameterStore(path)
    a.set("RTL_ALT", 2500)
    a.set("ATC_RAT_RLL_P", 0.125)
    b = ParameterStore(path)
    assert b.get("RTL_ALT") == 2500
    assert b.get("ATC_RAT_RLL_P") == 0.125
    assert b.load_errors == []
    assert not list(tmp_path.glob(".*tmp*"))  # atomic write left no temp file


def test_corrupt_file_keeps_defaults_and_reports_why(tmp_path):
    path = tmp_path / "params.json"
    path.write_text('{"RTL_ALT": 25')
    store = ParameterStore(path)
    assert store.get("RTL_ALT") == 1500
    assert store.load_errors and "corrupt parameter file" in store.load_errors[0]
    bin_path = tmp_path / "params.parm"
    bin_path.write_bytes(b"\xff\xfe\x00garbage")
    store = ParameterStore(bin_path)
    assert store.load_errors and "cannot read" in store.load_errors[0]


def test_bad_entries_are_skipped_and_good_ones_applied(tmp_path):
    path = tmp_path / "p.parm"
    path.write_text("# comment\nRTL_ALT,3000\nANGLE_MAX,99999\nUNKNOWN_X,1\nLAND_SPEED 40\n")
    store = ParameterStore(path)
    assert store.get("RTL_ALT") == 3000 and store.get("LAND_SPEED") == 40
    assert store.get("ANGLE_MAX") == 3000
    assert len(store.load_errors) == 2
    path.write_text("RTL_ALT,3000,7\n")
    store = ParameterStore(path)
    assert "expected NAME,VALUE" in store.load_errors[0]


def test_json_file_holds_plain_numbers(tmp_path):
    path = tmp_path / "p.json"
    store = ParameterStore(path)
    store.set("RTL_ALT", 1800)
    data = json.loads(path.read_text())
    assert data["RTL_ALT"] == 1800 and len(data) == len(PARAM_DEFS)
