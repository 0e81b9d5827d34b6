"""Reference optimum: CasADi model == numba physics, cached schedules replay, a tiny solve."""

import json

import numpy as np
import pytest


from agents.cache import params_hash
from agents.optimal.casadi_model import LAYOUT_INDEX, CasadiModel
from agents.optimal import (FORMATS, RaceSpec, cache_path, load_optimum, race_spec,
                            replay, solve)
from mvm_env import CarParams
from mvm_env.physics import N_STATE, evaluate, pack

# floors of the relative error per derivative (x, v, omega_f, omega_b, I, E): 1 SI unit/s,
# tiny against their typical sizes (10 m/s^2, 1e2 rad/s^2, 1e4 A/s, 1e4 W), only there so a
# component that cancels to ~0 is not judged by its last bits
FLOOR = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0])


def _random_states(n, seed, params):
    rng = np.random.default_rng(seed)
    R = params.tyre.R
    v = rng.uniform(0.5, 20.0, n)

    def omega(s):   # slip s -> wheel speed (acceleration and deceleration branches)
        return np.where(s >= 0, v / (1 - s), v * (1 + s)) / R

    Y = np.zeros((n, 6))
    Y[:, 0] = rng.uniform(0, 1000, n)
    Y[:, 1] = v
    Y[:, 2] = omega(rng.uniform(-0.5, 0.9, n))
    Y[:, 3] = omega(rng.uniform(-0.5, 0.9, n))
    Y[:, 4] = rng.uniform(0, 450, n)
    Y[:, 5] = rng.uniform(0, 3e5, n)
    U = np.c_[rng.uniform(0, params.battery.V_batt, n),
              rng.uniform(0, params.brakes.M_brake_max, n) * (rng.random(n) < 0.5)]
    return Y, U


def _numba_rhs(Y, U, params, exact_tyre=True):
    p, tab = pack(params, exact_tyre=exact_tyre)
    out = np.empty_like(Y)
    for i in range(len(Y)):
        y = np.zeros(N_STATE)
        y[list(LAYOUT_INDEX)] = Y[i]
        out[i] = evaluate(y, U[i, 0], U[i, 1], p, tab)[0][list(LAYOUT_INDEX)]
    return out


@pytest.mark.parametrize("params", [CarParams(), CarParams().replace(i12=5.0, v_wind=2.0,
                                                                     eta=0.9, roll_scale=1.2),
                                    CarParams.paper()],
                         ids=["default", "variant", "paper"])
def test_casadi_rhs_equals_physics(params):
    n = 4000
    Y, U = _random_states(n, 1, params)
    m = CasadiModel(params)
    got = np.array(m.rhs.map(n)(Y.T, U.T)).T
    ref = _numba_rhs(Y, U, params)
    rel = np.abs(got - ref) / np.maximum(np.abs(ref), FLOOR)
    assert np.all(np.isfinite(got))
    assert rel.max() < 1e-10, (rel.max(axis=0), np.unravel_index(rel.argmax(), rel.shape))
    # the env's default kernel takes Pacejka from a C1 Hermite table (error in mu < 1e-9):
    # against that one the CasADi formula agrees to the table's accuracy
    ref_tab = _numba_rhs(Y, U, params, exact_tyre=False)
    rel_tab = np.abs(got - ref_tab) / np.maximum(np.abs(ref_tab), FLOOR)
    assert np.median(rel_tab) < 1e-12 and rel_tab.max() < 1e-7, rel_tab.max(axis=0)
    # the sample really covers both chain directions and both slip branches
    assert (ref[:, 3] > 0).any() and (ref[:, 3] < 0).any()


def test_casadi_interval_matches_simulator():
    """One 0.1 s control period of RK4 at DEFAULT_DT: the CasADi map is the env's map."""
    from mvm_env import simulate
    params = CarParams()
    m = CasadiModel(params)
    V = np.array([50.9, 30.0, 0.0, 50.9, 12.0])
    M = np.array([0.0, 0.0, 200.0, 0.0, 0.0])
    from mvm_env.physics import DEFAULT_DT
    tel = simulate(0.5, V, M, params=params, control_dt=0.1, record_dt=0.1, dt=DEFAULT_DT)
    ref = tel.states[:, list(LAYOUT_INDEX)]
    n_sub = int(round(0.1 / DEFAULT_DT))
    got = m.simulate(np.zeros(6), V, M, n_sub=n_sub, dt=0.1 / n_sub)   # from exact rest
    rel = np.abs(got - ref) / np.maximum(np.abs(ref), FLOOR)
    assert rel.max() < 1e-8, rel.max(axis=0)   # the env's tyre table: |d mu| < 1e-9


def test_race_spec_from_tasks_and_errors():
    s = race_spec("Eco")
    assert s.objective == "min_energy" and s.distance == 1000.0
    assert abs(s.time_limit - 144.0) < 1e-9
    assert race_spec("EnergyBudget").energy_budget == pytest.approx(20.0 * 3600.0)
    with pytest.raises(ValueError, match="format = 'Drag'"):
        race_spec("Drag")
    with pytest.raises(ValueError, match="distance"):
        RaceSpec("X", "min_time", distance=-1.0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_cached_optimum_replays_to_its_score(fmt):
    path = cache_path(fmt)
    if not path.exists():
        pytest.fail(f"{path} missing: run python -m agents optimal --format {fmt}")
    res = load_optimum(fmt)
    assert res["params_hash"] == params_hash(CarParams())
    spec = RaceSpec(**res["spec"])
    from mvm_env.physics import DEFAULT_DT
    race = replay(res["V"], res["M_brake"], spec, dt=DEFAULT_DT)   # the optimum's integrator
    assert race["finished"]
    assert race["objective"] == pytest.approx(res["J_star"], rel=1e-9)
    # the env's default step (chosen per control step) scores it the same to ~1e-8
    assert replay(res["V"], res["M_brake"], spec)["objective"] == pytest.approx(
        res["J_star"], rel=1e-7)
    # the optimum is at least as good as full voltage (where full voltage is a valid race)
    imp = res["improvement_vs_full_voltage"]
    assert imp is None or imp > -1e-9
    assert len(res["V"]) == len(res["M_brake"]) == res["n_periods"]
    assert all(0.0 <= v <= CarParams().battery.V_batt for v in res["V"])


def test_load_optimum_rejects_other_car():
    path = cache_path("Sprint")
    if not path.exists():
        pytest.fail(f"{path} missing")
    with pytest.raises(ValueError, match="cached for car parameters"):
        load_optimum("Sprint", CarParams().replace(i12=6.0))
    with pytest.raises(ValueError, match="format"):
        load_optimum("Drag")


def test_tiny_launch_solve_beats_full_voltage():
    """Longest distance in 1 s from exact rest (the launch, where traction control pays):
    converges, the NLP's prediction equals the env replay, and it beats full voltage."""
    spec = RaceSpec("TimeTrial", "max_distance", time_limit=1.0)
    res = solve(spec, grid_check=False, save=False, verbose=False, starts=("full",),
                max_wall=300.0)
    assert res["solver"]["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    fv = res["full_voltage"]["distance"]
    assert res["J_star"] > fv * 1.05          # full voltage spins the rear wheels
    # the NLP is the env's own map (RK4 at DEFAULT_DT), up to the env's Pacejka table
    # (|d mu| < 1e-9, amplified by the wheel spin): prediction and replay agree to ~1e-7
    assert res["nlp_objective"] == pytest.approx(res["J_star"], rel=1e-6)
    assert res["V"][0] < 0.8 * 50.9 and res["V"][-1] > 50.0   # ramp up, then full voltage
    json.dumps(res)   # cacheable
