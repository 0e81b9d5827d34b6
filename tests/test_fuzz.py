"""Never silent: the fast part of the fuzz harness (benchmarks/fuzz.py).

Parameter validation over thousands of fuzzed cars (the harness's own generator, fixed seeds,
plus hypothesis derandomized): every car is either valid, with finite derived quantities and
a finite packed parameter vector, or a ParameterError that names a changed field; never
another exception. Every numeric field at NaN, +-inf, 1e300, 1e-300, 0, negative, 10**400 or
a non-number is a ParameterError naming the field, the value and the allowed range. The
harness attributes a crash and a hang to their case.

The simulation part (a few hundred fuzzed cars, each ending in a clear error or a result
that passes the energy audit) is in tests/test_fuzz_kernel.py.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mvm_env import CarParams, ParameterError
from mvm_env.params import UNITS, Range, Table, allowed_ranges

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
import fuzz  # noqa: E402  (benchmarks/fuzz.py)

SCALARS, TABLES, CHOICES = fuzz.fields_cached()
SCALAR_PATHS = [p for p, _ in SCALARS]


def _finite_car(car):
    from mvm_env.physics import pack

    assert math.isfinite(car.m0) and car.m0 > 0
    assert math.isfinite(car.max_current()) and car.max_current() > 0
    assert all(math.isfinite(v) and v > 0 for v in car.static_normal_loads())
    p, tab = pack(car)
    assert np.all(np.isfinite(p))
    assert np.all(np.isfinite(tab[:, 1:]))          # tab[:, 0] is +inf-padded by design


# --- the fuzz generator over validation ----------------------------------------------------------

def test_fuzzed_cars_are_valid_or_name_a_changed_field():
    """3000 cars of the harness's generator (1e-3x..1e3x, extremes, tables, model forms)."""
    n_ok = n_err = 0
    for i in range(3000):
        changes, _ = fuzz.draw_car(np.random.default_rng([12345, i]))
        try:
            car = fuzz.build_car(changes)
        except ParameterError as e:
            msg = str(e)
            assert msg.strip()
            assert fuzz.names_changed(msg, {"changes": changes}), (changes, msg)
            n_err += 1
            continue
        _finite_car(car)
        n_ok += 1
    assert n_ok > 100 and n_err > 1000        # both sides of the boundary are exercised


def test_mild_cars_are_mostly_valid():
    cars = [fuzz.draw_car(np.random.default_rng([7, i]), "mild")[0] for i in range(300)]
    n_ok = 0
    for changes in cars:
        try:
            _finite_car(fuzz.build_car(changes))
            n_ok += 1
        except ParameterError as e:
            assert fuzz.names_changed(str(e), {"changes": changes})
    assert n_ok >= 270


@settings(derandomize=True, max_examples=400, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(SCALAR_PATHS),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(min_value=-10 ** 400, max_value=10 ** 400),
                       st.floats(min_value=-1e4, max_value=1e4)))
def test_any_value_of_any_field_is_valid_or_named(path, value):
    try:
        car = CarParams().replace(**{path: value})
    except ParameterError as e:
        assert path.split(".")[1] in str(e), str(e)
        return
    rng, _ = allowed_ranges()[path]
    assert float(value) in rng
    _finite_car(car)


# --- every field at every extreme ------------------------------------------------------------

EXTREMES = [math.nan, math.inf, -math.inf, 1e300, 10 ** 400, "1.0", True, None, [1.0]]


@pytest.mark.parametrize("path", SCALAR_PATHS)
def test_every_field_refuses_non_finite_huge_and_non_numbers(path):
    for value in EXTREMES:
        with pytest.raises(ParameterError) as e:
            CarParams().replace(**{path: value})
        msg = str(e.value)
        assert path in msg, msg
        assert "allowed range" in msg or "friction curve" in msg, msg
        if isinstance(value, float):
            assert str(value) in msg, msg
        assert len(msg) < 600, msg                 # 10**400 is shortened


@pytest.mark.parametrize("path", SCALAR_PATHS)
def test_every_field_refuses_values_outside_its_range(path):
    rng, unit = allowed_ranges()[path]
    default = dict(SCALARS)[path]
    below = rng.lo if rng.lo_open else (rng.lo - max(1.0, abs(rng.lo)) if rng.lo <= 0
                                        else rng.lo / 2)
    for value in (below, rng.hi * 2 if rng.hi > 0 else rng.hi + 1.0, -abs(default) - 1.0):
        if value in rng:
            continue
        with pytest.raises(ParameterError) as e:
            CarParams().replace(**{path: value})
        msg = str(e.value)
        assert path in msg and str(value) in msg, msg
        assert str(rng) in msg or "friction curve" in msg, msg


@pytest.mark.parametrize("path", SCALAR_PATHS)
def test_zero_and_tiny_values(path):
    """0 and 1e-300 are refused unless the range starts at 0 (then they are valid cars)."""
    rng, _ = allowed_ranges()[path]
    for value in (0.0, 1e-300):
        if value in rng:
            try:
                _finite_car(CarParams().replace(**{path: value}))
            except ParameterError as e:         # a whole-car rule may still object; names it
                assert path.split(".")[1] in str(e) or "tyre.c" in str(e), str(e)
        else:
            rule = "allowed range" if not rng.late else "allowed range|not a friction curve"
            with pytest.raises(ParameterError, match=rf"{path} = {value}.*({rule})"):
                CarParams().replace(**{path: value})


def test_ranges_cover_every_numeric_field_and_its_default():
    ranges = allowed_ranges()
    for unit, cls in UNITS.items():
        for f in cls.__dataclass_fields__.values():
            rule = f.metadata["rule"]
            if rule == "table":
                t = f.default_factory()
                assert all(y in f.metadata["y_range"] for y in t.y), f.name
                continue
            if isinstance(rule, tuple):
                continue
            assert isinstance(rule, Range), f.name
            assert f"{unit}.{f.name}" in ranges
            assert f.default in rule, f.name
            assert math.isfinite(rule.lo) and math.isfinite(rule.hi)


def test_documented_ranges_match_the_code():
    """The docstring's table lists each range as the code has it."""
    import mvm_env.params as P
    doc = P.__doc__
    for path, (rng, _) in allowed_ranges().items():
        if path.endswith(".y"):
            continue
        text = str(rng).replace("e-05", "e-5").replace("e-04", "e-4").replace("100000]", "1e5]")
        text = text.replace("0.0001", "1e-4").replace("0.001", "1e-3").replace("1e-05", "1e-5")
        assert text in doc, (path, text)


def test_existing_cars_stay_valid():
    from mvm_env.config import RANDOMIZE_FIELDS, RANDOMIZE_RANGES

    _finite_car(CarParams())
    _finite_car(CarParams.paper())
    for name, (lo, hi) in RANDOMIZE_RANGES.items():
        for v in (lo, hi):
            value = v * 50.9 if name == "V_batt_factor" else v
            _finite_car(CarParams().replace(**{RANDOMIZE_FIELDS[name]: value}))
    for changes in ({"l_b": 0.001}, {"l_f": 0.01, "l_b": 3.0}, {"l_f": 3.0, "l_b": 0.01},
                    {"R_s": 17.69}, {"w": 0.5, "l_f": 0.7, "l_b": 0.35},
                    {"i12": 5.0, "eta": 1.0, "J_r": 0.05}, {"balance": 0.1, "roll_scale": 2.0,
                                                            "v_wind": 2.0},
                    {"R_batt": 0.0, "R_wire": 0.0}, {"v_eps": 0.1}, {"V_batt": 150.0},
                    {"c2": 2.0, "c4": 1.0}, {"i12": 3.0}, {"i12": 10.0}):
        _finite_car(CarParams().replace(**changes))


# --- reproducers of past failures -----------------------------------------------------------------

@pytest.mark.parametrize("changes, names", [
    ({"V_batt": 1e6}, "battery.V_batt = 1000000.0 V: must be <= 1000; allowed range [1, 1000] V"),
    ({"c2": 2.421}, "tyre.c2 = 2.421"),
    ({"C": 1e300}, "air.C = 1e+300"),
    ({"A": 1e300}, "air.A = 1e+300"),
    ({"C": 1e150, "A": 1e150}, "air.C = 1e+150"),
    ({"M_brake_max": 10 ** 400}, "brakes.M_brake_max = 10000000... (401 digits)"),
    ({"i12": 10 ** 400}, "powertrain.i12 = 10000000..."),
    ({"m_driver": 5272.6}, "body.m_driver = 5272.6 kg: must be <= 200"),
    ({"g": 46.8}, "body.g = 46.8 m/s^2: must be <= 30"),
    ({"c3": 3701.8}, "tyre.c3 = 3701.8 -: must be <= 100"),
    ({"m_car": 13653.5}, "body.m_car = 13653.5 kg: must be <= 5000"),
    ({"R_s": 1e-300}, "motor.R_s = 1e-300 ohm: must be >= 0.0001"),
    ({"v_eps": 0.0}, "tyre.v_eps = 0.0 m/s: must be > 0"),
    ({"eta": 0.0}, "powertrain.eta = 0.0 -: must be > 0; allowed range (0, 1]"),
    ({"c4": -170.7}, "tyre.c4 = -170.7 -: must be >= -50"),
    ({"c2": 3.0, "c3": 0.3}, "tyre.c2 = 3.0 -: must be <= 2"),      # a friction curve, C > 2
])
def test_issue_reproducers_are_parameter_errors(changes, names):
    with pytest.raises(ParameterError) as e:
        CarParams().replace(**changes)
    assert names in str(e.value), str(e.value)


def test_fuzz_found_errors_are_parameter_errors():
    """What the baseline fuzz (seed 0, 1500 cars) found outside ParameterError."""
    with pytest.raises(ParameterError, match=r"tyre\.mu_roll\.x = \('a', 'b'\): must be numbers"):
        CarParams().replace(mu_roll={"x": ["a", "b"], "y": [1, 2]})
    with pytest.raises(ParameterError, match=r"motor\.M_res: x and y must be flat sequences"):
        CarParams().replace(M_res={"x": [[1.0, 2.0]], "y": [[1.0, 2.0]]})
    with pytest.raises(ParameterError, match=r"motor\.L_sr: x and y must be sequences"):
        CarParams().replace(L_sr=Table(1.0, 2.0))
    with pytest.raises(ParameterError, match=r"tyre\.mu_roll\.y = .*2\.0 is out of the allowed "
                                             r"range \[0, 1\]"):
        CarParams().replace(mu_roll={"x": [1.0, 2.0], "y": [0.01, 2.0]})
    with pytest.raises(ParameterError, match=r"motor\.M_res: 10001 knots"):
        CarParams().replace(M_res={"x": list(range(10001)), "y": [1.0] * 10001})
    with pytest.raises(ParameterError, match=r"motor\.L_s\.x = .*must lie in \[-1e\+08, 1e\+08\]"):
        CarParams().replace(L_s={"x": [0.0, 1e9], "y": [1e-4, 1e-4]})


def test_whole_car_rules_name_every_field_involved():
    with pytest.raises(ParameterError, match=r"front_wheels\.J_f = 0\.142 .*front_wheels\.m_f = "
                                             r"3\.5 kg and tyre\.R = 0\.1 m.*at most m R\^2"):
        CarParams().replace(R=0.1)
    with pytest.raises(ParameterError, match=r"rear_wheels\.J_b = 2 .*rear_wheels\.m_b = 5 kg"):
        CarParams().replace(J_b=2.0)
    with pytest.raises(ParameterError, match=r"m0 = .*2 front_wheels\.m_f \+ 2 rear_wheels\.m_b"):
        CarParams().replace(m_f=100.0, m_b=30.0)
    with pytest.raises(ParameterError, match=r"body\.w = 0\.3 m: CoG too high.*body\.l_f \+ "
                                             r"body\.l_b = 0\.011 m"):
        CarParams().replace(l_f=0.01, l_b=0.001)
    with pytest.raises(ParameterError, match=r"motor\.L_sr\.x ends at .*motor\.R_s \+ motor\.R_r"):
        CarParams().replace(R_s=1e-4, R_r=1e-4, R_wire=0.0, R_batt=0.0)
    CarParams().replace(J_f=3.5 * 0.25 ** 2)           # a ring at the tyre radius: the edge


def test_numpy_numbers_are_numbers():
    car = CarParams().replace(i12=np.float32(6.0), m_driver=np.int64(70))
    assert car.powertrain.i12 == 6.0 and type(car.powertrain.i12) is float
    assert car.body.m_driver == 70.0 and type(car.body.m_driver) is float
    with pytest.raises(ParameterError, match="must be a number"):
        CarParams().replace(i12=np.bool_(True))


def test_toml_comments_state_the_ranges(tmp_path):
    text = CarParams().to_toml_string()
    assert "V_batt = 50.9  # V, estimate, allowed [1, 1000]" in text
    assert "eta = 0.96  # -, estimate, allowed (0, 1]" in text
    path = tmp_path / "big.toml"
    path.write_text("[powertrain]\ni12 = 1" + "0" * 400 + "\n")
    with pytest.raises(ParameterError, match=r"powertrain\.i12 = 1000000.*digits"):
        CarParams.from_toml(path)
    path.write_bytes(b"[powertrain]\ni12 = \xff\n")
    with pytest.raises(ParameterError, match="cannot read the parameter file|not valid TOML"):
        CarParams.from_toml(path)
    with pytest.raises(ParameterError, match="cannot read the parameter file"):
        CarParams.from_toml(tmp_path)


# --- the harness itself ----------------------------------------------------------------------

def test_case_specs_are_deterministic():
    a = [fuzz.car_case(0, i) for i in range(200)] + [fuzz.env_case(0, j) for j in range(20)]
    b = [fuzz.car_case(0, i) for i in range(200)] + [fuzz.env_case(0, j) for j in range(20)]
    assert repr(a) == repr(b)
    assert repr(a) != repr([fuzz.car_case(1, i) for i in range(200)])
    kinds = {s["kind"] for s in a}
    assert kinds == {"sim", "sim_cfg", "env_cfg", "env"}


def test_classification_of_known_cases():
    ok = {"id": "t-ok", "kind": "sim", "changes": {}, "sim": {
        "duration": 1.0, "control_dt": 0.1, "dt": None, "record_dt": None, "y0": None,
        "track": None, "segments": [(6, 1.0, 0.0), (4, 0.0, 0.5)], "schedule": "segments"}}
    r = fuzz.run_case(ok)
    assert r["cls"] == "ok", r
    assert r["residual_rel"] <= 1e-6
    bad = dict(ok, id="t-bad", changes={"tyre.c1": math.nan})
    r = fuzz.run_case(bad)
    assert r["cls"] == "clear_error" and r["stage"] == "car" and "tyre.c1" in r["msg"], r
    nan_v = dict(ok, id="t-nanV", sim=dict(ok["sim"], schedule="nan_V"))
    r = fuzz.run_case(nan_v)
    assert r["cls"] == "clear_error" and "voltage[5]" in r["msg"], r
    assert not fuzz.names_something("cannot convert float NaN to integer", ok)
    assert fuzz.names_something("config['physics_dt'] = nan s: must be finite", ok)


def test_audit_check():
    from mvm_env.simulate import EnergyAudit
    good = EnergyAudit(1000.0, 600.0, 0.0, {"aero": 100.0, "brakes": 300.0}, 1e-4)
    assert fuzz.audit_problems(good, 0.0) == []
    assert fuzz.audit_problems(EnergyAudit(1000.0, 600.0, 0.0, {"aero": 100.0}, 0.5), 0.0)
    neg = EnergyAudit(1000.0, 1100.0, 0.0, {"aero": -100.0}, 0.0)
    assert fuzz.audit_problems(neg, 0.0) == ["negative loss aero = -100 J"]
    assert fuzz.audit_problems(neg, -3.0) == []          # a tail wind feeds energy in
    assert fuzz.audit_problems(EnergyAudit(math.nan, 0, 0, {}, 0.0), 0.0)


def test_env_case_counts_steps_and_refuses_nan_actions():
    spec = fuzz.env_case(0, 0, steps=300)
    spec.update(seed=0, env=dict(spec["env"], nan_prob=0.05, format="Sprint", vec=0,
                                 config={"randomize": True}))
    r = fuzz.run_case(spec)
    assert r["cls"] in ("ok", "clear_error"), r
    assert r["steps"] + r["nan_actions"] == 300     # a refused action is no step
    assert r["nan_actions"] > 0 and r["counts"]["nan_action_refused"] == r["nan_actions"]


@pytest.mark.parametrize("case", fuzz.INPUT_CASES, ids=[c[0] for c in fuzz.INPUT_CASES])
def test_fixed_inputs_end_in_an_error_naming_them_or_are_accepted(case):
    """The harness's INPUT_CASES (tests/test_inputs.py has each case in detail)."""
    r = fuzz.run_input(case)
    assert r["cls"] == "ok", r


def test_pool_attributes_crashes_and_hangs_to_their_case():
    specs = [{"id": f"self-{i}", "kind": "selftest", "action": a, "timeout": 3.0 if a == "hang"
              else None} for i, a in enumerate(("ok", "segv", "ok", "hang", "exit", "ok"))]
    res = fuzz.run_pool(specs, workers=2, timeout=60.0)
    assert {k: v["cls"] for k, v in res.items()} == {
        "self-0": "ok", "self-1": "segfault", "self-2": "ok", "self-3": "timeout",
        "self-4": "crash", "self-5": "ok"}
    assert "SIGSEGV" in res["self-1"]["msg"]
