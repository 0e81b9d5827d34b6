"""The race plan (agents.design.race_plan) at smoke size: corners, the driver's table, the gear
sweep, the per-lap split, the conditions. Coarse grids (dv 0.4 m/s, ds 8 m): seconds."""

import math

import numpy as np
import pytest

from mvm_env import CarParams
from mvm_env.config import RANDOMIZE_RANGES
from mvm_env.tasks import WH
from mvm_env.track import Track, get_track
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.quasi_steady import QSCar
from agents.design.race_plan import driver, energy, gears, plans, sensitivity
from agents.design.race_plan.stages import run as run_stages
from agents.design.race_plan.corners import find_corners

GRID = (0.4, 8.0)


@pytest.fixture(scope="module")
def silesia():
    return get_track("silesia_ring_2025")


@pytest.fixture(scope="module")
def corners(silesia):
    return find_corners(silesia)


@pytest.fixture(scope="module")
def free_plans():
    return plans.freewheel_plans(GRID, log=lambda *_: None)


@pytest.fixture(scope="module")
def paper_plans():
    return plans.paper_plans(8.0, GRID, log=lambda *_: None)


def test_corners_of_silesia_are_ordered_disjoint_and_within_the_track(silesia, corners):
    assert len(corners) == 7
    assert min(c.radius for c in corners) == pytest.approx(silesia.min_radius, rel=1e-9)
    for a, b in zip(corners[:-1], corners[1:]):
        assert a.s_out < b.s_in
    for c in corners:
        assert 0.0 <= c.s_in <= c.s_apex <= c.s_out <= silesia.length
        assert c.turn_deg >= 15.0 and c.radius <= 100.0
    # the lap turns once clockwise: the corners carry most of the -360 deg
    signed = sum(c.turn_deg * (1 if c.direction == "left" else -1) for c in corners)
    assert -400.0 < signed < -300.0


def test_a_synthetic_arc_is_one_corner_of_its_radius_and_direction():
    s = np.linspace(0.0, 600.0, 601)
    k = np.where((s > 200) & (s < 300), -1 / 40.0, 0.0)     # a 100 m right-hander, R 40 m
    k += np.where((s > 420) & (s < 424), 1 / 150.0, 0.0)    # a kink: too little turn
    tr = Track.from_arrays(s, np.zeros_like(s), k)
    cs = find_corners(tr)
    assert len(cs) == 1
    c = cs[0]
    assert c.direction == "right" and c.radius == pytest.approx(40.0, rel=1e-6)
    assert c.turn_deg == pytest.approx(math.degrees(100 / 40.0), rel=0.03)
    assert c.v_grip(0.9) == pytest.approx(math.sqrt(0.9 * 9.81 * 40.0))


def _synthetic_plan(actions, V, E_Wh, L=100.0):
    n = len(actions)
    x = np.linspace(0.0, L, n + 1)
    v = np.full(n + 1, 7.0)
    t = x / 7.0
    return plans.LapPlan("freewheel", "test", "synthetic", SPEC_TABLE_CASES["flying"], x, v, t,
                         np.where(np.array(actions) == "drive", 80.0, 0.0), np.asarray(V, float),
                         np.zeros(n), np.asarray(E_Wh, float) * WH,
                         np.array(actions, dtype=object))


def test_segment_merging_keeps_a_short_pulse_and_drops_a_coast_blip():
    # 1 m steps: 40 glide, 4 drive (a real pulse, 0.4 Wh), 30 glide, 20 drive with a 3 m coast
    acts = ["glide"] * 40 + ["drive"] * 4 + ["glide"] * 30 + ["drive"] * 10 + ["coast"] * 3 \
        + ["drive"] * 13
    V = [0.0 if a != "drive" else 30.0 for a in acts]
    E = [0.1 if a == "drive" else 0.0 for a in acts]
    p = _synthetic_plan(acts, V, E)
    segs = driver.segments(p, min_len=10.0, dV=1.5, keep_Wh=0.05)
    assert [s["action"] for s in segs] == ["glide", "drive", "glide", "drive"]
    assert segs[1]["to_m"] - segs[1]["from_m"] == pytest.approx(4.0)
    assert segs[3]["drive_share"] == pytest.approx(23 / 26)
    # a drive band splits where the voltage leaves +-dV of the band's mean
    V2 = [20.0] * 50 + [26.0] * 50
    p2 = _synthetic_plan(["drive"] * 100, V2, [0.01] * 100)
    s2 = driver.segments(p2, min_len=10.0, dV=1.5)
    assert [round(s["V_set"]) for s in s2] == [20, 26]


def _check_cover(plan, segs):
    assert segs[0]["from_m"] == 0.0
    assert segs[-1]["to_m"] == pytest.approx(plan.x[-1], abs=1e-9)
    for a, b in zip(segs[:-1], segs[1:]):
        assert a["to_m"] == b["from_m"]                       # contiguous, no overlap
        assert a["v_end"] == b["v_start"]
    assert sum(s["E_Wh"] for s in segs) == pytest.approx(plan.Wh, rel=1e-9)
    for s in segs:
        assert s["to_m"] > s["from_m"]
        if s["action"] == "drive":
            assert s["V_min"] - 1e-9 <= s["V_set"] <= s["V_max"] + 1e-9 <= 50.9 + 1e-9


@pytest.mark.parametrize("car", ["paper", "freewheel"])
def test_driver_table_of_a_real_plan_covers_the_lap_and_corners_are_below_the_grip(
        car, paper_plans, free_plans, corners, tmp_path):
    pl = paper_plans if car == "paper" else free_plans
    c1 = CarParams().tyre.c1
    for key in ("flying", "lap1", "lap11"):
        p = pl[key]
        assert p.T <= SPEC_TABLE_CASES["flying"].time_limit * (1 + 1e-7)   # IPOPT: on the limit
        assert np.all(np.isin(p.action, [plans.DRIVE, plans.COAST, plans.GLIDE, plans.BRAKE]))
        segs = driver.segments(p)
        _check_cover(p, segs)
        ct = driver.corner_targets(p, corners, c1)
        assert len(ct) == len(corners)
        for c in ct:
            assert c["v_max_in"] < c["v_grip"]                # the target is below the grip
            assert c["v_max_in"] ** 2 / c["radius_m"] < 0.95 * c1 * 9.81
        cps = driver.checkpoints(p, corners)
        assert all(a["t"] < b["t"] for a, b in zip(cps[:-1], cps[1:]))
        assert cps[-1]["t"] == pytest.approx(p.T)
        md = driver.markdown(p, segs, ct, cps)
        assert md.count("\n| ") >= len(segs) + len(ct) + len(cps)
        path = driver.write_csv(tmp_path / f"{car}_{key}.csv", segs, ct, cps)
        assert len(path.read_text().splitlines()) == 1 + len(segs) + len(ct) + len(cps)
    # lap 1 ends where the flying lap starts, so the laps join
    assert pl["lap1"].v[0] == 0.0
    assert pl["lap1"].v[-1] == pytest.approx(pl["flying"].v[0], abs=1e-9)
    assert pl["flying"].v[-1] == pytest.approx(pl["flying"].v[0], abs=1e-6)
    # the last lap starts there too and, its end free, costs less than a flying lap
    assert pl["lap11"].v[0] == pytest.approx(pl["flying"].v[0], abs=1e-9)
    assert pl["lap11"].J < pl["flying"].J
    assert pl["lap11"].v[-1] < pl["flying"].v[0]


def test_freewheel_plan_glides_and_charges_its_spin_ups(free_plans):
    p = free_plans["flying"]
    assert np.sum(p.action == plans.GLIDE) > 0.5 * len(p.action)
    assert p.info["spin_ups"] >= 4
    # the plan's energy is the DP's feasible run, spin-ups included
    assert p.J == pytest.approx(p.info["J_run"], rel=1e-12)
    assert plans.lap_energy_check(p) < 1e-12


def test_split_laps_sums_to_the_race():
    spec = SPEC_TABLE_CASES["race"]
    r = energy.race_dp(True, GRID, log=lambda *_: None)
    assert len(r["laps"]) == spec.laps
    assert sum(e for e, _ in r["laps"]) == pytest.approx(r["J_run"], rel=1e-12)
    assert sum(t for _, t in r["laps"]) == pytest.approx(r["T"], rel=1e-12)
    assert r["T"] <= spec.time_limit + 1e-6
    # the standing-start lap costs more than a lap in the middle of the race
    assert r["laps"][0][0] > r["laps"][5][0]


def test_gear_sweep_best_is_interior_and_meets_the_time_limit():
    rows = gears.sweep([3.0, 5.0, 8.0, 60.0], False, GRID, log=lambda *_: None)
    assert not rows[-1]["ok"] and rows[-1]["note"]          # outside the car's range: reported
    best = gears.best_row(rows)
    assert best["i12"] == 5.0                                # interior of 3..8
    assert best["T"] <= SPEC_TABLE_CASES["race"].time_limit + 1e-6
    assert best["J"] < rows[0]["J"] and best["J"] < rows[2]["J"]
    x, y = gears.parabola_min([4.0, 5.0, 6.0], [3.0, 2.0, 3.0])
    assert x == pytest.approx(5.0) and y == pytest.approx(2.0)


def test_conditions_are_the_env_ranges_and_grip_moves_J_the_right_way():
    base = CarParams()
    conds = dict(sensitivity.param_conditions(base))
    assert len(conds) == 2 * (len(RANDOMIZE_RANGES) - 1)
    lo, hi = RANDOMIZE_RANGES["V_batt_factor"]
    vb = [p.battery.V_batt for k, p in conds.items() if k.startswith("V_batt")]
    assert vb == pytest.approx([lo * base.battery.V_batt, hi * base.battery.V_batt])
    ev = sensitivity.Evaluator(GRID, None, base)
    J0 = ev.race(base, False)
    J_wet = ev.race(conds["c1 = 0.75"], False)
    J_head = ev.race(base, False, wind=(4.0, 90.0))
    assert J_wet > J0 and J_head > J0


def test_nlp_end_speed_is_held():
    car = QSCar.from_params()
    spec = SPEC_TABLE_CASES["lap"]
    x = np.linspace(0.0, spec.distance, 11)
    warm = dict(x=x, v=np.full(11, 7.0), I=np.full(10, 40.0))
    out = plans.solve_nlp(spec, car, 16.0, warm, v_end=7.5, log=lambda *_: None)
    assert out["v"][-1] == pytest.approx(7.5, abs=1e-9) and out["v"][0] == 0.0
    assert out["T"] <= spec.time_limit * (1 + 1e-7)         # IPOPT: on the limit


def test_an_unknown_stage_is_an_error_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="bogus"):
        run_stages(["plans", "bogus"], quick=True, out=tmp_path)
    assert not (tmp_path / "summary.json").exists()
