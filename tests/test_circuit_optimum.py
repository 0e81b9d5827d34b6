"""The circuit optimum: quasi-steady model, DP, distance-domain NLP and its replay (small grids)."""

import math

import numpy as np
import pytest

from mvm_env import CarParams
from agents.optimal.circuit_spec import CircuitRace, CircuitSpecError
from agents.optimal.course import course
from agents.optimal.cruise import cruise_baseline
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import (C_CAIR, C_ETA, C_FNB, C_FNF, C_I12, C_J_R, C_R, C_R_B,
                                         C_R_M, C_V_B, QSCar, drive, spin_up_energy)

FLAT = dict(track="straight")


def _hand_cruise_power(params, v):
    """Battery power of a steady cruise at v on the flat, without slip, by hand."""
    p = params
    N_f, N_b = p.static_normal_loads()
    F_nf = N_f + 2 * p.front_wheels.m_f * p.body.g
    F_nb = N_b + 2 * p.rear_wheels.m_b * p.body.g
    mu = p.tyre.mu_roll
    F = (np.interp(F_nf / 2, mu.x, mu.y) * F_nf + np.interp(F_nb / 2, mu.x, mu.y) * F_nb
         + 0.5 * p.air.C * p.air.A * p.air.rho * v * v)
    R, i12, eta = p.tyre.R, p.powertrain.i12, p.powertrain.eta
    om = i12 * v / R
    M_em = F * R / (eta * i12) + np.interp(om, p.motor.M_res.x, p.motor.M_res.y)
    from scipy.optimize import brentq
    Lsr = p.motor.L_sr
    I = brentq(lambda I: np.interp(I, Lsr.x, Lsr.y) * I * I - M_em, 1e-6, 400.0, xtol=1e-12)
    c = p.motor.R_s + p.motor.R_r + p.battery.R_wire + 0.0
    emf = np.interp(I, Lsr.x, Lsr.y) * I * om
    Vb, Rb = p.battery.V_batt, p.battery.R_batt
    # V = (R_m + R_b (V/Vb)^2) I + emf
    V = brentq(lambda V: (c + Rb * (V / Vb) ** 2) * I + emf - V, 0.0, Vb)
    return V * I


def test_flat_cruise_matches_hand_derivation_and_dp_cannot_beat_it_by_much():
    params = CarParams()
    car = QSCar.from_params(params, slip=False)
    v = 7.0
    spec = CircuitRace("flat", lap_length=300.0, time_limit=300.0 / v, start="flying", **FLAT)
    E_c, _ = cruise_baseline(spec, car)
    E_hand = _hand_cruise_power(params, v) * 300.0 / v
    assert E_c == pytest.approx(E_hand, rel=1e-6)
    res = DP(spec, car, dv=0.1, ds=2.0).solve()
    assert res.T <= spec.time_limit + 1e-9
    assert res.v[0] == pytest.approx(res.v[-1])
    # the coupled car on the flat: steady driving is (nearly) optimal, and never worse
    assert res.E <= E_c * (1 + 1e-9)
    assert res.E >= E_c * (1 - 2e-3)


def test_quasi_steady_step_agrees_with_the_casadi_step():
    from agents.optimal.circuit import step_function
    car = QSCar.from_params()
    F = step_function(car)
    rng = np.random.default_rng(3)
    n_drive = 0
    for _ in range(40):
        v0 = rng.uniform(2, 12)
        v1 = v0 + rng.uniform(-0.05, 0.3)
        ds, grade, kappa = rng.uniform(0.5, 2), rng.uniform(-0.01, 0.01), rng.uniform(0, 0.04)
        a = (v1 ** 2 - v0 ** 2) / (2 * ds)
        P, I, V, st = drive(0.5 * (v0 + v1), a, grade, kappa, 0.0, True, *car.args())
        if st != 0:
            continue
        n_drive += 1
        c = car.c
        g_n = 9.81 * math.sqrt(1 - grade ** 2)
        rx, ry = car.mu_roll
        Fnf, Fnb = c[C_FNF] * g_n / 9.81, c[C_FNB] * g_n / 9.81
        F_roll = np.interp(Fnf / 2, rx, ry) * Fnf + np.interp(Fnb / 2, rx, ry) * Fnb
        q = [ds, grade, kappa, 0.0, F_roll, Fnb, g_n]
        resid, Vc, grip, mu_y, E, dt = (float(x) for x in F(v0, v1, I, 0.0, q))
        # the NLP's smoothing (tables' kinks over 5 % of a knot spacing, the chain, max(F, 0))
        assert abs(resid) < 0.2                   # N, of ground forces of 50..1000 N
        assert Vc == pytest.approx(V, rel=2e-3)
        assert E == pytest.approx(P * dt, rel=2e-3)
    assert n_drive > 10


def test_spin_up_costs_at_least_the_rotor_energy():
    car = QSCar.from_params(freewheel=True)
    om = np.array([50.0, 150.0, 250.0])
    E = spin_up_energy(car, om)
    assert np.all(E > 0.5 * car.c[C_J_R] * om ** 2)
    assert np.all(np.diff(E) > 0)


def test_freewheel_pulse_and_glide_beats_the_coupled_car_on_the_flat():
    spec = CircuitRace("flat", lap_length=600.0, time_limit=600.0 / 7.0, start="flying", **FLAT)
    coupled = DP(spec, QSCar.from_params(), dv=0.1, ds=4.0).solve()
    free = DP(spec, QSCar.from_params(freewheel=True), dv=0.1, ds=4.0).solve()
    assert free.E < 0.97 * coupled.E                      # glides pay with a freewheel
    assert np.any(free.mode == 1) and not np.any(coupled.mode == 1)
    assert free.spin_ups >= 1


def test_dp_standing_start_refines_and_the_stop_is_made():
    spec = CircuitRace("section", lap_length=400.0, time_limit=400.0 / 6.0, stops=(250.0,))
    r1 = DP(spec, QSCar.from_params(), dv=0.1, ds=2.0).solve()
    r2 = DP(spec, QSCar.from_params(), dv=0.05, ds=1.0).solve()
    for r in (r1, r2):
        assert r.v[0] == 0.0 and r.T <= spec.time_limit + 1e-9
        k = int(np.argmin(np.abs(r.x - 250.0)))
        assert r.v[k] == 0.0 and r.x[k] == pytest.approx(250.0)
    assert abs(r2.E - r1.E) / r2.E < 0.01


def test_nlp_on_a_track_section_converges_refines_and_replays():
    from agents.optimal.circuit import replay, solve_circuit
    spec = CircuitRace("section", lap_length=300.0, time_limit=300.0 / 6.5)
    car = QSCar.from_params()
    r1 = solve_circuit(spec, car, ds=2.0, dp_grid=(0.1, 2.0), log=lambda *a: None)
    r2 = solve_circuit(spec, car, ds=1.0, warm=r1, log=lambda *a: None)
    for r in (r1, r2):
        assert r["success"], r["status"]
        assert r["T"] <= spec.time_limit * (1 + 1e-6)
        assert r["max_resid"] < 1e-4
    assert r1["dp"]["J"] >= r1["J"] * (1 - 0.01)          # the DP is no better than the NLP
    assert abs(r2["J"] - r1["J"]) / r2["J"] < 2e-3
    rp = replay(r2, spec, log=lambda *a: None)
    assert rp["crash"] is None and rp["finished"] and rp["within_limit"]
    assert abs(rp["gap"]) < 0.05                           # full model vs reduced J*


def test_bad_specs_give_clear_errors():
    with pytest.raises(CircuitSpecError, match="laps"):
        CircuitRace("x", laps=0)
    with pytest.raises(CircuitSpecError, match="average"):
        CircuitRace("x", time_limit=10.0)
    with pytest.raises(CircuitSpecError, match="stops"):
        CircuitRace("x", stops=(5000.0,))
    with pytest.raises(CircuitSpecError, match="flying"):
        CircuitRace("x", start="flying", end_stop=True)
    with pytest.raises(CircuitSpecError, match="ds"):
        course(CircuitRace("x"), ds=0.0)
    # a time limit the car cannot make on this speed grid
    spec = CircuitRace("fast", lap_length=200.0, time_limit=200.0 / 12.0, **FLAT)
    with pytest.raises(CircuitSpecError, match="within"):
        DP(spec, QSCar.from_params(), dv=0.2, ds=4.0, v_max=8.0).solve()


def test_constants_are_the_cars():
    p = CarParams()
    car = QSCar.from_params(p)
    c = car.c
    assert c[C_I12] == 8.0 and c[C_ETA] == 0.96 and c[C_R] == 0.25
    assert c[C_R_M] == pytest.approx(0.067) and c[C_R_B] == 0.04 and c[C_V_B] == 50.9
    assert c[C_CAIR] == pytest.approx(0.27)
    assert c[C_FNF] + c[C_FNB] == pytest.approx(p.m_total * 9.81)


def test_replay_makes_the_stop_and_finishes():
    from agents.optimal.circuit import replay, solve_circuit
    spec = CircuitRace("stop section", lap_length=300.0, time_limit=50.0, stops=(200.0,))
    r = solve_circuit(spec, ds=2.0, dp_grid=(0.1, 2.0), log=lambda *a: None)
    assert r["success"]
    k = int(np.argmin(np.abs(r["x"] - 200.0)))
    assert r["v"][k] == 0.0 and r["v"][0] == 0.0
    rp = replay(r, spec, log=lambda *a: None)
    assert rp["crash"] is None and rp["finished"] and rp["within_limit"] and rp["stops_made"]
    assert abs(rp["gap"]) < 0.05


def test_solve_from_a_state_on_the_optimum_continues_it_and_meets_the_time_left():
    """Bellman: the rest of the race from the optimum's own state at a node is the optimum's
    rest (same speeds, glides and stop); from a slower state it still finishes in time."""
    spec = CircuitRace("section", lap_length=600.0, time_limit=600.0 / 6.0, stops=(450.0,))
    dp = DP(spec, QSCar.from_params(freewheel=True), dv=0.1, ds=4.0)
    r = dp.solve()
    k = int(np.searchsorted(r.x, 200.0))
    rest = dp.solve_from(r.x[k], r.v[k], r.t[k], coupled=r.mode[k - 1] == 0)
    assert rest.x[0] == r.x[k] and rest.t[0] == pytest.approx(r.t[k])
    np.testing.assert_allclose(rest.v, r.v[k:], atol=1e-9)
    assert np.array_equal(rest.mode, r.mode[k:])
    assert rest.T == pytest.approx(r.T, abs=1e-6)
    late = dp.solve_from(r.x[k], 0.8 * r.v[k], r.t[k] + 5.0)
    assert late.T <= spec.time_limit + 1e-9 and late.v[0] == pytest.approx(0.8 * r.v[k])
    assert late.v[int(np.argmin(np.abs(late.x - 450.0)))] == 0.0
    assert np.sum(late.P * np.diff(late.t)) > np.sum(rest.P * np.diff(rest.t))
    k_s = int(np.argmin(np.abs(r.x - 450.0)))
    near = dp.solve_from(449.0, 3.0, r.t[k_s] - 0.5)     # 1 m before the stop, still rolling
    assert near.x[0] < 449.0 and near.v[int(np.argmin(np.abs(near.x - 450.0)))] == 0.0
    with pytest.raises(CircuitSpecError, match=r"finishes .* m in the 1\.0 s left"):
        dp.solve_from(r.x[k], 5.0, spec.time_limit - 1.0)
    with pytest.raises(CircuitSpecError, match="solve_from: x = 700"):
        dp.solve_from(700.0, 5.0, 50.0)


def test_the_nlp_rest_from_a_state_on_its_optimum_is_the_optimum_s_rest():
    """Bellman for the NLP: from the optimum's own node state, the rest of the race costs the
    optimum's remaining energy and ends at its time; from a late, slower state it still
    meets the limit and the stop, at more energy."""
    from agents.optimal.circuit import solve_circuit, solve_from
    spec = CircuitRace("stop section", lap_length=400.0, time_limit=400.0 / 6.5, stops=(250.0,))
    car = QSCar.from_params()
    r = solve_circuit(spec, car, ds=2.0, dp_grid=(0.1, 2.0), log=lambda *a: None)
    assert r["success"]
    k = int(np.searchsorted(r["x"], 100.0))
    warm = {"x": r["x"][k:], "v": r["v"][k:], "I": r["I"][k:]}
    rest = solve_from(spec, car, r["x"][k], r["v"][k], r["t"][k], warm, ds=2.0)
    assert rest["success"] and rest["x"][0] == pytest.approx(r["x"][k])
    assert rest["t"][0] == pytest.approx(r["t"][k])
    assert rest["J"] == pytest.approx(r["E"][k:].sum(), rel=1e-4)
    assert rest["T"] == pytest.approx(r["T"], abs=1e-3)
    late = solve_from(spec, car, r["x"][k] - 0.5, 0.8 * r["v"][k], r["t"][k] + 2.0, warm,
                      ds=2.0)
    assert late["success"] and late["v"][0] == pytest.approx(0.8 * r["v"][k])
    assert late["T"] <= spec.time_limit + 1e-6
    assert late["v"][int(np.argmin(np.abs(late["x"] - 250.0)))] == 0.0
    assert late["J"] > rest["J"]
    with pytest.raises(CircuitSpecError, match="solve_from: x = 500"):
        solve_from(spec, car, 500.0, 5.0, 10.0, warm)
    # the rest of a flying lap ends free, as the DP's does: no v(end) = v(start) row
    from agents.optimal.circuit import CircuitNLP
    fly = CircuitRace("flying section", lap_length=300.0, time_limit=300.0 / 6.5,
                      start="flying")
    whole = CircuitNLP(fly, car, 2.0)
    rest = CircuitNLP(fly, car, 2.0, start=(whole.cr.x[50], 6.0, 15.0))
    assert len(whole.lbg) == 4 * whole.N + 2 and len(rest.lbg) == 4 * rest.N + 1
    assert rest.lbx[0] == rest.ubx[0] == pytest.approx(6.0 / rest.V_SCALE)
