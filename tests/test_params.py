"""CarParams: defaults against docs/parameters.md, TOML files, and validation messages."""

import math

import numpy as np
import pytest

from mvm_env import CarParams, ParameterError, PhysicsError, simulate
from mvm_env.params import Table

I_GRID = (10, 25, 50, 75, 104, 150, 200, 250, 300, 400, 500)
OMEGA_NOM = 2800 * 2 * math.pi / 60           # rad/s, nameplate speed


# --- defaults = docs/parameters.md ----------------------------------------------------------------

def test_default_scalars_match_parameters_md():
    p = CarParams()
    expected = {
        ("motor", "R_s"): 0.023, ("motor", "R_r"): 0.040, ("motor", "J_r"): 0.02,
        ("battery", "V_batt"): 50.9, ("battery", "R_batt"): 0.040, ("battery", "R_wire"): 0.004,
        ("powertrain", "i12"): 8.0, ("powertrain", "eta"): 0.96,
        ("front_wheels", "m_f"): 3.5, ("front_wheels", "J_f"): 0.142,
        ("rear_wheels", "m_b"): 5.0, ("rear_wheels", "J_b"): 0.213,
        ("body", "m_car"): 176.2, ("body", "m_driver"): 75.0, ("body", "l_f"): 0.95,
        ("body", "l_b"): 0.75, ("body", "w"): 0.30, ("body", "g"): 9.81,
        ("tyre", "R"): 0.25, ("tyre", "c1"): 0.9, ("tyre", "c2"): 1.4, ("tyre", "c3"): 7.936,
        ("tyre", "c4"): -10.0, ("air", "C"): 0.5, ("air", "A"): 0.9, ("air", "rho"): 1.20,
        ("air", "v_wind"): 0.0, ("brakes", "M_brake_max"): 550.0, ("brakes", "balance"): 0.6,
    }
    for (unit, name), value in expected.items():
        assert getattr(getattr(p, unit), name) == pytest.approx(value, rel=1e-12), f"{unit}.{name}"


def test_derived_values_match_parameters_md():
    p = CarParams()
    assert p.m0 == pytest.approx(234.2, abs=1e-9)                 # 251.2 - 2*3.5 - 2*5.0
    assert p.m_total == pytest.approx(251.2, abs=1e-9)
    # R_s + R_r from the nominal power balance, 14.7 N*m taken as electromagnetic torque
    R_m = p.motor.R_s + p.motor.R_r
    assert R_m == pytest.approx(0.063, abs=1e-12)
    assert R_m == pytest.approx((48 * 104 - 14.7 * OMEGA_NOM) / 104 ** 2, rel=0.01)
    assert p.motor.L_sr(104.0) == pytest.approx(1.359e-3, rel=1e-9)
    assert p.motor.L_sr(104.0) == pytest.approx(14.7 / 104 ** 2, rel=1e-3)
    assert p.motor.M_res(293.2) == pytest.approx(1.06, abs=1e-12)
    assert p.motor.M_res(OMEGA_NOM) == pytest.approx(14.7 - 4000 / OMEGA_NOM, abs=0.01)
    # J = 0.65 m R^2 (+0.01 at the rear)
    assert p.front_wheels.J_f == pytest.approx(0.65 * 3.5 * 0.25 ** 2, abs=1e-3)
    assert p.rear_wheels.J_b == pytest.approx(0.65 * 5.0 * 0.25 ** 2 + 0.01, abs=1e-3)
    # 1.70 m wheelbase, 56 % of the static body load on the rear
    N_f, N_b = p.static_normal_loads()
    assert p.body.l_f + p.body.l_b == pytest.approx(1.70)
    assert N_b / (N_f + N_b) == pytest.approx(0.56, abs=0.005)


def test_default_tables_match_parameters_md():
    m = CarParams().motor
    n = len(I_GRID)           # docs/parameters.md's knots; past 500 A the analytic forms continue
    assert m.L_sr.x[:n] == I_GRID and m.L_s.x[:n] == I_GRID and m.L_r.x[:n] == I_GRID
    assert m.L_sr.x[-1] >= 2000 and m.M_res.x[-1] >= 2000
    assert np.allclose(m.L_sr.y[:n], np.array([1.568, 1.556, 1.514, 1.451, 1.359, 1.196, 1.024,
                                           0.877, 0.757, 0.583, 0.470]) * 1e-3, rtol=0, atol=1e-9)
    assert np.allclose(m.L_s.y[:n], np.array([0.324, 0.319, 0.302, 0.276, 0.243, 0.193, 0.153,
                                          0.128, 0.114, 0.102, 0.099]) * 1e-3, rtol=0, atol=1e-9)
    assert np.allclose(m.L_r.y[:n], np.array([0.174, 0.172, 0.162, 0.149, 0.131, 0.104, 0.082,
                                          0.069, 0.061, 0.055, 0.053]) * 1e-3, rtol=0, atol=1e-9)
    assert m.M_res.x[:9] == (0, 50, 100, 150, 200, 293.2, 400, 500, 600)
    assert m.M_res.y[:9] == (0.30, 0.38, 0.49, 0.61, 0.75, 1.06, 1.49, 1.98, 2.53)
    t = CarParams().tyre.mu_roll
    assert t.x == (200, 400, 600, 800, 1000) and t.y == (0.013, 0.014, 0.015, 0.016, 0.017)


def test_tables_follow_their_stated_formulas():
    """psi = L_sr I = 0.2355 tanh(I/150); L_s + L_r = 0.5e-3 (0.3 + 0.7/cosh^2(I/150)), 65:35;
    M_res = 0.30 + 1.5e-3 w + 3.7e-6 w^2."""
    m = CarParams().motor
    I = np.array(m.L_sr.x, float)
    assert np.allclose(np.array(m.L_sr.y) * I, 0.2355 * np.tanh(I / 150), rtol=5e-3)
    L = 0.5e-3 * (0.3 + 0.7 / np.cosh(I / 150) ** 2)
    assert np.allclose(np.array(m.L_s.y) + np.array(m.L_r.y), L, rtol=0.01)
    assert np.allclose(np.array(m.L_s.y) / L, 0.65, atol=0.01)
    w = np.array(m.M_res.x, float)
    assert np.allclose(m.M_res.y, 0.30 + 1.5e-3 * w + 3.7e-6 * w ** 2, atol=0.011)
    assert np.all(np.diff(np.array(m.L_sr.y) * I) >= 0)      # the flux saturates, never falls


def test_a_car_that_can_leave_its_current_table_is_refused():
    """The current can reach V_batt / R (stall); past the last knot the flux would grow
    linearly (+75 % torque at 150 V with the paper's 500 A table)."""
    short = {"x": list(I_GRID), "y": list(CarParams().motor.L_sr.y[:len(I_GRID)])}
    CarParams().replace(L_sr=short)                        # 476 A < 500 A: fine
    with pytest.raises(ParameterError, match=r"motor\.L_sr\.x ends at 500 A.*1401\.9 A"):
        CarParams().replace(V_batt=150.0, L_sr=short)
    assert CarParams().replace(V_batt=150.0).max_current() == pytest.approx(150 / 0.107)
    # a buck chopper with R_batt > R_m drives more than V_batt / R at a duty below 1
    car = CarParams().replace(R_batt=0.2)
    R_m = 0.023 + 0.040 + 0.004
    assert car.max_current() == pytest.approx(50.9 / (2 * np.sqrt(R_m * 0.2)))
    assert CarParams.paper(R_batt=0.2).max_current() == pytest.approx(50.9 / (0.2 + R_m))


@pytest.mark.parametrize("changes, at", [({"c2": 2.421}, "c2 = 2.421"), ({"c4": 1.5}, "c4 = 1.5"),
                                         ({"c2": 3.5, "c4": 0.0}, "c2 = 3.5")])
def test_pacejka_curves_that_are_no_friction_curves_are_refused(changes, at):
    """c2 > 2 or c4 > 1 make mu(s) change sign: a sliding tyre would push the way it slides
    (the fuzzed c2 = 2.421 created 243 kJ from nothing)."""
    with pytest.raises(ParameterError, match=rf"tyre\.{at}.*not a friction curve.*slip s = "):
        CarParams().replace(**changes)
    CarParams().replace(c2=2.0, c4=1.0)                     # the edge is still a friction curve


def test_model_forms_are_choices():
    assert CarParams().model.body == "whole_car" and CarParams().model.battery == "buck"
    assert CarParams.paper().model.body == "paper" and CarParams.paper().model.battery == "paper"
    with pytest.raises(ParameterError,
                       match=r"model\.body = 'IX': must be one of 'whole_car', 'paper'"):
        CarParams().replace(body="IX")
    with pytest.raises(ParameterError, match=r"model\.battery = 1: must be one of"):
        CarParams().replace(battery=1)


def test_every_field_has_unit_and_provenance():
    from dataclasses import fields

    from mvm_env.params import UNITS
    for cls in UNITS.values():
        for f in fields(cls):
            assert f.metadata["unit"], f"{cls.__name__}.{f.name}"
            assert f.metadata["source"] in ("paper", "derived", "estimate"), f.name


# --- editing and files -----------------------------------------------------------------------

def test_toml_round_trip(tmp_path):
    p = CarParams().replace(i12=5.5, m_driver=68.0, v_wind=-1.5)
    path = tmp_path / "car.toml"
    p.to_toml(path)
    q = CarParams.from_toml(path)
    assert q == p
    assert isinstance(q.motor.L_sr, Table)          # tables come back as tables, not dicts
    assert q.motor.L_sr.y == p.motor.L_sr.y
    assert CarParams.from_toml(path).to_toml_string() == p.to_toml_string()


def test_replace_changes_only_that_value():
    p = CarParams()
    q = p.replace(i12=6)
    assert q.powertrain.i12 == 6.0 and p.powertrain.i12 == 8.0
    assert q.powertrain.eta == p.powertrain.eta
    for unit in ("motor", "battery", "front_wheels", "rear_wheels", "body", "tyre", "air",
                 "brakes"):
        assert getattr(q, unit) == getattr(p, unit), unit
    assert q != p
    assert p.replace(**{"body.w": 0.25}).body.w == 0.25


def test_toml_missing_keys_keep_defaults(tmp_path):
    path = tmp_path / "partial.toml"
    path.write_text("[powertrain]\ni12 = 6\n\n[body]\nm_driver = 60.0\n")
    q = CarParams.from_toml(path)
    assert q == CarParams().replace(i12=6.0, m_driver=60.0)
    assert q.powertrain.eta == 0.96 and q.body.m_car == 176.2
    assert q.motor == CarParams().motor


def test_toml_table_can_be_replaced(tmp_path):
    path = tmp_path / "roll.toml"
    path.write_text("[tyre.mu_roll]\nx = [100, 1000]\ny = [0.01, 0.02]\n")
    q = CarParams.from_toml(path)
    assert q.tyre.mu_roll == Table((100.0, 1000.0), (0.01, 0.02))
    assert q.tyre.R == 0.25


# --- bad input: message names field, value and what is allowed -------------------------------

def _raises(match_all, **changes):
    with pytest.raises(ParameterError) as e:
        CarParams().replace(**changes)
    msg = str(e.value)
    for part in match_all:
        assert part in msg, f"{part!r} not in {msg!r}"
    return msg


@pytest.mark.parametrize("name,unit,value", [
    ("m_f", "front_wheels.m_f", 0.0), ("m_b", "rear_wheels.m_b", -5.0),
    ("m_car", "body.m_car", -1.0), ("R", "tyre.R", 0.0), ("R", "tyre.R", -0.25),
    ("J_r", "motor.J_r", 0.0), ("J_f", "front_wheels.J_f", -0.1),
    ("J_b", "rear_wheels.J_b", 0.0), ("l_f", "body.l_f", 0.0), ("l_b", "body.l_b", -0.75),
])
def test_non_positive_mass_radius_inertia(name, unit, value):
    _raises([unit, str(value), "> 0"], **{name: value})


@pytest.mark.parametrize("value", [0.0, 1.2, -0.5])
def test_eta_outside_unit_interval(value):
    _raises(["powertrain.eta", str(value), "(0, 1]"], eta=value)


def test_eta_one_is_allowed():
    assert CarParams().replace(eta=1.0).powertrain.eta == 1.0


@pytest.mark.parametrize("value", [0.0, -3.0, 1000.0])
def test_impossible_gear_ratio(value):
    _raises(["powertrain.i12", str(value), "[0.5, 50]"], i12=value)


@pytest.mark.parametrize("name,value", [("i12", math.nan), ("V_batt", math.inf),
                                        ("c4", -math.inf), ("w", math.nan)])
def test_nan_inf_rejected(name, value):
    _raises([name, str(value), "finite"], **{name: value})


def test_not_a_number_rejected():
    _raises(["powertrain.i12", "'8'", "number"], i12="8")
    _raises(["battery.V_batt", "True", "number"], V_batt=True)


def test_table_x_not_strictly_increasing():
    _raises(["motor.L_sr.x", "strictly increasing", "2.0"],
            L_sr=Table((1.0, 2.0, 2.0), (1e-3, 1e-3, 1e-3)))
    _raises(["motor.M_res.x", "strictly increasing"],
            M_res=Table((0.0, 50.0, 10.0), (0.3, 0.4, 0.5)))


def test_table_unequal_lengths():
    _raises(["motor.M_res", "x has 2 values, y has 1", "equal"], M_res=Table((0.0, 1.0), (0.3,)))


def test_table_nan_and_negative():
    _raises(["tyre.mu_roll", "finite", "nan"], mu_roll=Table((0.0, math.nan), (0.01, 0.02)))
    _raises(["tyre.mu_roll", "inf", "finite"], mu_roll=Table((0.0, 1.0), (0.01, math.inf)))
    _raises(["motor.L_s", "> 0"], L_s=Table((0.0, 1.0), (0.0, 1e-4)))


def test_replace_unknown_key_suggests_close_match():
    msg = _raises(["'i13'", "did you mean 'i12'"], i13=6)
    assert "valid:" in msg


def test_toml_misspelled_key_suggests_close_match(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("[powertrain]\ni21 = 6\n")
    with pytest.raises(ParameterError,
                       match=r"\[powertrain\] unknown key 'i21'; did you mean 'i12'"):
        CarParams.from_toml(path)
    path.write_text("[motr]\nR_s = 0.02\n")
    with pytest.raises(ParameterError, match=r"unknown key 'motr'; did you mean 'motor'"):
        CarParams.from_toml(path)
    path.write_text("[battery]\nflux_capacitor = 1.21\n")
    with pytest.raises(ParameterError, match=r"unknown key 'flux_capacitor' \(valid: V_batt"):
        CarParams.from_toml(path)


def test_toml_bad_value_names_file_field_and_rule(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[powertrain]\neta = 1.2\n")
    with pytest.raises(ParameterError, match=r"powertrain\.eta = 1\.2 .*\(0, 1\]"):
        CarParams.from_toml(path)
    path.write_text("[motor.L_sr]\nx = [1, 2]\nyy = [1e-3, 1e-3]\n")
    with pytest.raises(ParameterError, match=r"motor\.L_sr: a table needs exactly the keys"):
        CarParams.from_toml(path)


def test_corrupt_and_missing_toml_file(tmp_path):
    path = tmp_path / "corrupt.toml"
    path.write_text("[powertrain\ni12 = = 6\n")
    with pytest.raises(ParameterError, match="not valid TOML") as e:
        CarParams.from_toml(path)
    assert str(path) in str(e.value)
    with pytest.raises(ParameterError, match="not found"):
        CarParams.from_toml(tmp_path / "nope.toml")


def test_whole_car_checks():
    # the four wheels weigh more than car + driver: no body mass left
    with pytest.raises(ParameterError, match=r"body\.m_car = 10\.0 kg.*m0 = -7\.000 kg.*> 0"):
        CarParams().replace(m_car=10.0, m_driver=0.0)
    # CoG so high that the (a_s, N_b) loop has no solution
    with pytest.raises(ParameterError, match=r"body\.w = 2\.0 m: CoG too high"):
        CarParams().replace(w=2.0)


def test_static_loads_positive_for_any_valid_geometry():
    """l_f, l_b > 0 is enforced, so a wheel cannot lift at rest: the static check is unreachable
    and lifting is a dynamic event (see test_front_wheel_lift_under_acceleration_is_reported)."""
    for l_f, l_b in [(0.01, 3.0), (3.0, 0.01), (0.95, 0.75)]:
        N_f, N_b = CarParams().replace(l_f=l_f, l_b=l_b).static_normal_loads()
        assert N_f > 0 and N_b > 0


def test_front_wheel_lift_under_acceleration_is_reported():
    """CoG 0.2 m ahead of the rear shaft: at launch the motor reaction and load transfer lift the
    front (N_f < 0). simulate must report it, not clip it."""
    car = CarParams().replace(l_b=0.2)
    assert car.static_normal_loads()[0] > 0          # stands on four wheels
    lift = r"wheel lifts off .* at t = 0\.0\d+\.\.0\.0\d+ s .*F_nf = -\d+\.\d N"
    with pytest.raises(PhysicsError, match=lift):
        simulate(0.5, 50.9, params=car)
    simulate(0.5, 10.0, params=car)                  # a gentle launch keeps the front down
    # coarse recording must not hide it: the kernel checks every stage
    with pytest.raises(PhysicsError, match=lift):
        simulate(2.0, 50.9, params=car, record_dt=1.0)


def test_rear_wheel_lift_under_braking_is_reported():
    car = CarParams().replace(l_f=0.1)
    with pytest.raises(PhysicsError,
                       match=r"wheel lifts off .* at t = 5\.\d+\.\.5\.\d+ s .*F_nb = -\d+\.\d N"):
        simulate(7.0, lambda t: 50.9 if t < 5 else 0.0, lambda t: 0.0 if t < 5 else 550.0,
                 params=car)
