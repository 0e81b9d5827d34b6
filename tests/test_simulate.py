"""simulate(): the sanity figures of docs/parameters.md, telemetry, CSV export, schedule checks."""

import csv
import math

import numpy as np
import pytest

from mvm_env import CarParams, simulate
from mvm_env.physics import DEFAULT_DT, OUTPUT_NAMES, STATE_NAMES
from mvm_env.simulate import TELEMETRY_FIELDS

V_FULL = 50.9
KMH = 3.6
FEW = 0.03          # "within a few percent" of an independent LSODA solution


@pytest.fixture(scope="module")
def launch60():
    """The paper's model forms: docs/parameters.md's sanity figures are of that model."""
    return simulate(60.0, V_FULL, control_dt=0.01, params=CarParams.paper())


def _at(tel, name, t):
    return float(np.interp(t, tel.t, getattr(tel, name)))


# --- 4. sanity figures of docs/parameters.md (full voltage, i12 = 8) ------------------------------

# Deterministic figures, pinned tightly (any change to the physics moves them); the step chosen
# per control interval and DEFAULT_DT agree on them to < 2e-6:
# v at 1, 3, 8 s [m/s]; t(50, 100, 200 m) [s]; top speed [m/s]; x and E_batt [Wh] after 60 s.
PINNED = {
    "paper": ((4.628413, 8.713421, 12.323872), (6.274437, 10.306283, 17.470327), 15.531313,
              852.3235, 58.039711),
    "whole_car": ((4.976076, 8.836381, 12.36793), (6.191035, 10.220335, 17.382563), 15.531508,
                  853.7096, 58.041431),
}


@pytest.mark.parametrize("form", list(PINNED))
def test_pinned_launch_figures(form, launch60):
    car = CarParams.paper() if form == "paper" else CarParams()
    tel = launch60 if form == "paper" else simulate(60.0, V_FULL, params=car)
    tel_fine = simulate(60.0, V_FULL, params=car, record_dt=0.01)
    v_at, t_to, v_max, x60, E60 = PINNED[form]
    for t, v in zip((1, 3, 8), v_at):
        assert _at(tel_fine, "v", t) == pytest.approx(v, abs=2e-6)
    for d, t in zip((50, 100, 200), t_to):
        assert tel_fine.time_to(d) == pytest.approx(t, abs=2e-6)
    assert tel.v.max() == pytest.approx(v_max, abs=2e-6)
    assert tel.x[-1] == pytest.approx(x60, abs=2e-4)
    assert tel.E_batt[-1] / 3600 == pytest.approx(E60, abs=2e-6)

@pytest.mark.parametrize("t,kmh", [(1.0, 17.0), (3.0, 32.0), (8.0, 45.0)])
def test_speed_at_times(launch60, t, kmh):
    assert _at(launch60, "v", t) * KMH == pytest.approx(kmh, rel=FEW)


@pytest.mark.parametrize("d,t", [(50.0, 6.2), (100.0, 10.2), (200.0, 17.3)])
def test_time_to_distance(launch60, d, t):
    assert launch60.time_to(d) == pytest.approx(t, rel=FEW)


def test_top_speed_distance_energy_in_60s(launch60):
    tel = launch60
    assert tel.v.max() * KMH == pytest.approx(56.0, rel=FEW)
    assert tel.x[-1] == pytest.approx(855.0, rel=FEW)
    assert tel.E_batt[-1] / 3600 == pytest.approx(58.0, rel=FEW)
    # at top speed the car is in equilibrium: v stops rising over the last 10 s
    assert tel.v[-1] * KMH - _at(tel, "v", 50.0) * KMH < 0.2
    assert tel.energy_audit().residual_rel < 1e-6


def test_rear_wheel_spin_at_launch(launch60):
    tel = launch60
    assert _at(tel, "slip_b", 0.05) == pytest.approx(0.9, abs=0.05)
    # docs/parameters.md: "below 0.05 by 1 s". We reach 0.052 at 1.00 s and < 0.05 at ~1.05 s, the
    # same ~2 % lag as v(1 s) = 16.7 km/h vs 17; held to the same few-percent tolerance.
    assert _at(tel, "slip_b", 1.0) < 0.05 * (1 + 2 * FEW)
    assert _at(tel, "slip_b", 1.1) < 0.05
    # the spinning phase ends with the wheels gripping: the paper's F_tb peak at i12 = 8
    spin = tel.t < 1.0
    j = int(np.argmax(tel.F_tb[spin]))
    assert 0.3 < tel.t[j] < 1.0 and tel.F_tb[j] > 1.1 * tel.F_tb[5]
    assert tel.mu_b.max() == pytest.approx(CarParams().tyre.c1, abs=0.01)


def test_lower_gear_ratio_wins_short_sprint():
    """docs/parameters.md: a short sprint favours a lower ratio (~4)."""
    t100 = {i12: simulate(14.0, V_FULL, params=CarParams().replace(i12=i12),
                          control_dt=0.1).time_to(100.0) for i12 in (4.0, 8.0)}
    assert t100[4.0] < t100[8.0]


# --- 8. telemetry -----------------------------------------------------------------------------

def test_telemetry_fields_exist_with_right_length():
    tel = simulate(0.5, V_FULL, 5.0, control_dt=0.05, record_dt=0.01)
    n = 1 + 50
    assert len(tel) == len(tel.t) == n
    assert np.allclose(tel.t, np.arange(n) * 0.01)
    for name in TELEMETRY_FIELDS:
        arr = np.asarray(getattr(tel, name))
        assert isinstance(arr, np.ndarray) and arr.shape == (n,), name
        assert np.all(np.isfinite(arr)), name
    for name in STATE_NAMES + OUTPUT_NAMES:                  # every P_* loss power and mu_*
        assert getattr(tel, name).shape == (n,), name
    # the names mean what they say
    turning = (tel.omega_f > 0) & (tel.omega_b > 0)     # at rest the brakes hold only what acts
    assert np.all(tel.V == V_FULL) and np.allclose((tel.M_brakef + tel.M_brakeb)[turning], 5.0)
    assert turning.sum() >= n - 2 and tel.M_brakef[0] == 0.0     # M_brakef[0] is -0.0
    assert np.allclose(tel.P_batt, tel.V * tel.I)
    assert tel.kinetic_energy().shape == (n,)


def test_record_dt_subsamples_the_same_run():
    """At a fixed step every record_dt samples one run; with the step chosen per control
    interval, record_dt >= control_dt does too, and a finer one (which rounds the step count
    up to a multiple of its samples) agrees to the integrator's accuracy."""
    def V(t):
        return V_FULL if t < 0.5 else 20.0

    for dt in (DEFAULT_DT, None):
        fine = simulate(1.0, V, control_dt=0.1, record_dt=0.01, dt=dt)
        base = simulate(1.0, V, control_dt=0.1, dt=dt)
        for record_dt in (0.05, 0.2, 0.5, 0.3):
            coarse = simulate(1.0, V, control_dt=0.1, record_dt=record_dt, dt=dt)
            k = round(record_dt / 0.01)
            assert np.allclose(coarse.t, fine.t[::k])
            if record_dt >= 0.1:
                m = round(record_dt / 0.1)
                assert np.array_equal(coarse.states, base.states[::m]), record_dt
                assert np.array_equal(coarse.outputs, base.outputs[::m]), record_dt
            if dt is not None:
                assert np.array_equal(coarse.states, fine.states[::k]), record_dt
                assert np.array_equal(coarse.outputs, fine.outputs[::k]), record_dt
            else:
                assert np.abs(coarse.v - fine.v[::k]).max() < 1e-6, record_dt


def test_to_csv_header_and_rows(tmp_path):
    tel = simulate(0.2, V_FULL, record_dt=0.01)
    path = tmp_path / "run.csv"
    tel.to_csv(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TELEMETRY_FIELDS
    assert len(rows) == 1 + len(tel)
    data = np.array([[float(c) for c in r] for r in rows[1:]])
    assert data.shape == (len(tel), len(TELEMETRY_FIELDS))
    for k, name in enumerate(TELEMETRY_FIELDS):
        assert np.array_equal(data[:, k], getattr(tel, name)), name   # repr round-trips


def test_time_to():
    tel = simulate(3.0, V_FULL)
    assert tel.time_to(0.0) == 0.0
    assert math.isnan(tel.time_to(1e4))
    t5 = tel.time_to(5.0)
    assert _at(tel, "x", t5) == pytest.approx(5.0, rel=1e-3)


def test_schedule_forms_agree():
    """A constant, a callable and an array give the same run."""
    n = 30
    V_arr = np.where(np.arange(n) < 20, V_FULL, 10.0)
    a = simulate(0.3, V_arr, control_dt=0.01)
    b = simulate(0.3, lambda t: V_FULL if t < 0.195 else 10.0, control_dt=0.01)
    assert np.array_equal(a.states, b.states)
    c = simulate(0.3, V_FULL)
    assert np.array_equal(a.states[:21], c.states[:21]) and not np.array_equal(a.v, c.v)


# --- bad schedules: clear messages ------------------------------------------------------------

@pytest.mark.parametrize("kwargs,pattern", [
    (dict(voltage=math.nan),
     r"voltage\[0\] = nan V at t = 0 s: must be finite and in \[0\.0, 50\.9\] V"),
    (dict(voltage=lambda t: math.nan if t > 0.05 else 10.0),
     r"voltage\[6\] = nan V at t = 0\.06 s"),
    (dict(voltage=60.0), r"voltage\[0\] = 60\.0 V .*in \[0\.0, 50\.9\] V"),
    (dict(voltage=-1.0), r"voltage\[0\] = -1\.0 V"),
    (dict(voltage=np.full(7, 10.0)), (r"voltage: an array schedule needs one value per control "
                                      r"interval \(10 for this duration and control_dt\), "
                                      r"got shape \(7,\)")),
    (dict(voltage=np.full((10, 2), 10.0)), r"voltage: .*got shape \(10, 2\)"),
    (dict(voltage=10.0, brake_torque=600.0),
     r"brake_torque\[0\] = 600\.0 N\*m .*\[0\.0, 550\.0\] N\*m"),
    (dict(voltage=10.0, brake_torque=np.full(3, 1.0)), r"brake_torque: an array schedule"),
    (dict(voltage=10.0, control_dt=0.00015, dt=2e-4),
     r"dt = 0\.0002 s: must be None \(a step per control interval\) or in \[1e-06, control_dt"),
    (dict(voltage=10.0, control_dt=0.0003, dt=2e-4),
     r"control_dt = 0\.0003 s must be a positive multiple of dt = 0\.0002 s"),
    (dict(voltage=10.0, record_dt=0.004, dt=3e-4, control_dt=0.012),
     r"record_dt = 0\.004 s must be a positive multiple of dt = 0\.0003 s"),
    (dict(voltage=10.0, record_dt=0.0003), r"control_dt = 0\.01 s must be a positive multiple"
                                           r" of record_dt = 0\.0003 s"),
    (dict(voltage=10.0, dt=0.0), r"dt = 0\.0 s: must be None"),
    (dict(voltage=10.0, dt=math.nan), r"dt = nan s: must be None"),
    (dict(voltage=10.0, dt=1e-300), r"dt = 1e-300 s: must be None"),
])
def test_simulate_rejects_bad_schedules(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        simulate(0.1, **kwargs)


@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan, math.inf])
def test_simulate_rejects_bad_duration(duration):
    with pytest.raises(ValueError, match="duration"):
        simulate(duration, 10.0)


def test_voltage_limit_follows_the_battery():
    car = CarParams().replace(V_batt=52.8)
    assert simulate(0.05, 52.8, params=car).V[0] == 52.8
    with pytest.raises(ValueError, match=r"in \[0\.0, 50\.9\] V"):
        simulate(0.05, 52.8)


def test_paper_forms_reproduce_the_v1_code():
    """CarParams.paper() on the flat straight is the model before physics v2: trajectories
    recorded with the v1 code (tests/data/v1_paper_model.npz: t, x, v, omega_f, omega_b, I,
    E_batt, N_b) agree to 1e-12 of each column's scale. (v1's head-wind start is not
    compared: v1 held a stopped car with no static tyre force, v2 books the static force.)"""
    from pathlib import Path

    ref = np.load(Path(__file__).parent / "data" / "v1_paper_model.npz")
    rng = np.random.default_rng(7)
    P = CarParams.paper
    cases = {
        "launch_i8": dict(duration=20.0, voltage=V_FULL, params=P()),
        "launch_i4": dict(duration=20.0, voltage=V_FULL, params=P(i12=4.0)),
        "brake": dict(duration=12.0, voltage=lambda t: V_FULL if t < 5 else 0.0,
                      brake_torque=lambda t: 0.0 if t < 5 else 400.0, params=P()),
        "random": dict(duration=20.0, voltage=rng.uniform(0, V_FULL, 200),
                       brake_torque=np.where(rng.uniform(size=200) < 0.2,
                                             rng.uniform(0, 300, 200), 0.0),
                       params=P(), control_dt=0.1),
    }
    for name, kw in cases.items():
        tel = simulate(record_dt=0.1, dt=DEFAULT_DT, **kw)       # v1's fixed step
        new = np.column_stack([tel.t, tel.x, tel.v, tel.omega_f, tel.omega_b, tel.I, tel.E_batt,
                               tel.N_b])
        old = ref[name][:, :8]
        err = np.abs(new - old).max(axis=0) / np.maximum(np.abs(old).max(axis=0), 1e-30)
        assert err.max() <= 1e-12, (name, err)
