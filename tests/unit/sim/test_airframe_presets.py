"""Airframe presets and validation: every preset loads, bad files name the field."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from sim.physics import AirframeError, VehicleModel, list_airframes, load_airframe
from sim.physics.airframe import AIRFRAME_DIR

PRESETS = ["crazyflie", "iris", "kisilowski2020", "kisilowski2020_literal", "racer5", "x500"]
REALISTIC = ["crazyflie", "iris", "kisilowski2020", "racer5", "x500"]


def _load(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_airframe(name)


def test_all_presets_are_listed():
    assert list_airframes() == PRESETS


@pytest.mark.parametrize("name", REALISTIC)
def test_realistic_presets_load_and_hover_at_a_sensible_throttle(name):
    af = _load(name)
    assert af.name == name
    assert af.rotor.figure_of_merit < 1.0
    hover = VehicleModel(af).hover_throttle()
    assert 0.3 < hover < 0.7, hover
    # full command at full battery reaches omega_max within a few percent
    assert VehicleModel(af).throttle_for_rotor_speeds([af.rotor.omega_max_rad_s] * 4)[
        0
    ] == pytest.approx(1.0, abs=0.03)


def test_default_preset_warns_about_its_thrust_coefficient():
    with pytest.warns(UserWarning, match=r"C_T = 0\.43"):
        af = load_airframe("kisilowski2020")
    assert af.rotor.thrust_coefficient == pytest.approx(0.434, abs=1e-3)
    assert af.rotor.figure_of_merit == pytest.approx(0.70, abs=0.01)
    assert af.frame == "+"
    assert (af.mass_kg, af.arm_length_m, af.rotor_height_m) == (2.5, 0.122, 0.005)
    assert (af.paper_kp, af.paper_ki) == (1.0, 0.3)


def test_literal_paper_preset_is_refused_unless_forced():
    with pytest.raises(AirframeError, match="figure of merit"):
        load_airframe("kisilowski2020_literal")
    with pytest.warns(UserWarning, match="forced"):
        af = load_airframe("kisilowski2020_literal", force=True)
    assert af.rotor.figure_of_merit == pytest.approx(8.0, abs=0.1)
    assert af.hover_rotor_speed_rad_s == pytest.approx(2.0, abs=0.05)
    assert any("figure of merit" in w for w in af.warnings)


def test_forced_literal_preset_is_refused_by_the_integrator_with_a_clear_error():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe("kisilowski2020_literal", force=True)
    model = VehicleModel(af, spawn_alt_m=10.0)  # constructing and trimming still work
    assert model.hover_throttle() > 1.0  # the 4S-sized motors cannot turn a b = 1.5 rotor
    with pytest.raises(ValueError, match="too stiff"):
        model.advance([0.5] * 4, 1.0)


def test_quad_x_motor_order_and_spin_follow_arducopter():
    af = _load("iris")
    pos = af.rotor_positions_frd_m
    # 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
    assert np.all(np.sign(pos[:, :2]) == [[1, 1], [-1, -1], [1, -1], [-1, 1]])
    assert af.spin_directions.tolist() == [1, 1, -1, -1]
    assert np.allclose(np.hypot(pos[:, 0], pos[:, 1]), af.arm_length_m)
    assert np.allclose(pos[:, 2], -af.rotor_height_m)


def test_plus_motor_order_follows_arducopter():
    af = _load("kisilowski2020")
    pos = af.rotor_positions_frd_m
    # 1 right CCW, 2 left CCW, 3 front CW, 4 back CW
    expected = np.array([[0, 1], [0, -1], [1, 0], [-1, 0]]) * af.arm_length_m
    assert np.allclose(pos[:, :2], expected, atol=1e-12)
    assert af.spin_directions.tolist() == [1, 1, -1, -1]


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (AIRFRAME_DIR / "x500.toml").read_text()
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("mass_kg = 2.0", "", "body.mass_kg"),
        ("mass_kg = 2.0", 'mass_kg = "heavy"', "body.mass_kg"),
        ("mass_kg = 2.0", "mass_kg = -2.0", "body.mass_kg"),
        ("mass_kg = 2.0", "mass_kg = 0", "body.mass_kg"),
        ("inertia_kg_m2 = [0.02166666666666667,", "inertia_kg_m2 = [0.0,", "body.inertia_kg_m2"),
        ("inertia_kg_m2 = [0.02166666666666667,", "inertia_kg_m2 = [", "body.inertia_kg_m2"),
        ('frame = "X"', 'frame = "H"', "frame"),
        ("radius_m = 0.127", "radius_m = true", "rotor.radius_m"),
        ('model = "dc"', 'model = "steam"', "motor.model"),
        ("cells = 4", "cells = 2.5", "battery.cells"),
        ("[ground]", "[grund]", "ground"),
        ("thrust_coeff_n_s2 = 8.549e-6", "thrust_coeff_n_s2 = 0.3", "rotor"),
        ("omega_max_rad_s = 1000.0", "omega_max_rad_s = 600.0", "rotor.omega_max_rad_s"),
    ],
)
def test_validation_errors_name_the_field(tmp_path, old, new, field):
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(AirframeError) as info:
        load_airframe(path)
    assert field in str(info.value)


def test_unknown_preset_and_missing_file_and_bad_toml_are_clear_errors(tmp_path):
    with pytest.raises(AirframeError, match="unknown airframe 'nope'"):
        load_airframe("nope")
    with pytest.raises(AirframeError, match="not found"):
        load_airframe(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(bad)
    with pytest.raises(AirframeError):
        load_airframe(42)  # type: ignore[arg-type]


def test_a_copied_preset_file_loads_from_a_path(tmp_path):
    path = _write_variant(tmp_path, 'name = "x500"', 'name = "my_x500"')
    af = load_airframe(str(path))
    assert af.name == "my_x500"
    assert af.source == str(path)


def test_battery_open_circuit_voltage_curve():
    bat = _load("x500").battery
    assert bat.full_voltage_v == pytest.approx(16.8)
    assert bat.open_circuit_voltage_v(0.0) == pytest.approx(4 * 3.27)
    assert bat.open_circuit_voltage_v(0.45) == pytest.approx(4 * (3.79 + 3.82) / 2)
    assert math.isfinite(bat.capacity_ah)
