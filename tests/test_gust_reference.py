"""The per-episode optimum that also knows the gusts (docs/circuit_metrics.md section 2)."""

import numpy as np
import pytest

from mvm_env.env import MVMRaceEnv
from mvm_env.track import get_track
from agents.evaluation.heldout import evaluate, table
from agents.optimal import episode as E
from agents.optimal.circuit_spec import CircuitSpecError, race_from_env
from agents.optimal.course import course
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar

#: a windy held-out episode (3.7 m/s): its gusts move the lap's energy by a few per cent
WINDY = E.HELD_OUT_START + 3
COARSE = {"ds": 10.0, "dp_grid": (0.2, 10.0), "fw_grid": (0.2, 10.0)}


def _flat(race, w):
    return ((0.0, race.distance), (w, w))


def test_a_known_head_wind_adds_to_the_course_step_by_step():
    race = race_from_env("SilesiaRace", {"laps": 2}, wind_speed=2.0, wind_from_deg=30.0)
    cr0 = course(race, 5.0)
    cr1 = course(race.with_(gust_head=_flat(race, 1.5)), 5.0)
    N = len(cr0.ds)
    assert cr1.n_lap == N and np.array_equal(cr1.road_id, np.arange(N))
    assert cr1.w_head == pytest.approx(cr0.w_head[cr0.road_id] + 1.5, abs=1e-12)
    assert cr1.grade == pytest.approx(cr0.grade[cr0.road_id], abs=0)
    assert np.array_equal(cr1.x, cr0.x) and np.array_equal(cr1.fixed, cr0.fixed, equal_nan=True)
    # every step its own road sample, with no extra wind: the same optimum as shared laps
    car = QSCar.from_params()
    J0 = DP(race, car, dv=0.2, ds=10.0).solve().E
    J1 = DP(race.with_(gust_head=_flat(race, 0.0)), car, dv=0.2, ds=10.0).solve().E
    assert J1 == pytest.approx(J0, rel=1e-12)
    # a head wind over the whole race costs energy
    J2 = DP(race.with_(gust_head=_flat(race, 1.0)), car, dv=0.2, ds=10.0).solve().E
    assert J2 > 1.01 * J0


@pytest.mark.parametrize("gust_head, says", [
    (((0.0, 1.0, 2.0), (0.0, 1.0)), "same length"),
    (((0.0, 5.0, 3.0, 1e5), (0.0, 0.0, 0.0, 0.0)), "must increase"),
    (((0.0, 100.0), (0.0, 0.0)), "cover"),
    (((0.0, 1e5), (0.0, float("nan"))), "finite"),
    (((0.0, 1e5), (0.0, 40.0)), "30 m/s"),
])
def test_a_bad_gust_head_is_refused_by_name(gust_head, says):
    race = race_from_env("SilesiaLap")
    with pytest.raises(CircuitSpecError, match=f"gust_head.*{says}"):
        race.with_(gust_head=gust_head)


def test_the_gusty_head_wind_function_is_the_envs():
    ep = E.read_episode("SilesiaLap", WINDY)
    race = E.episode_race(ep)
    wind, g, dt = E.episode_gusts(ep, race)
    assert wind.sigma_u > 0.5
    track = get_track(race.track)
    k = ep["known"]
    hw = E.head_wind_fn(track, k["wind_speed"], k["wind_from_deg"], (wind, g, dt))
    steady = E.head_wind_fn(track, k["wind_speed"], k["wind_from_deg"])
    env = MVMRaceEnv(config=ep["config"])
    env.reset(seed=WINDY)
    x, t, xs, ts, moved = 0.0, 0.0, [], [], 0.0
    for _ in range(400):
        _, _, term, trunc, info = env.step(np.array([0.1, -1.0], np.float32))
        assert info["wind_head"] == pytest.approx(hw(x, t), abs=1e-9)
        moved = max(moved, abs(hw(x, t) - steady(x)))
        xs.append(x)
        ts.append(t)
        x, t = info["x"], t + dt
        if term or trunc:
            break
    assert moved > 0.3                                  # the gusts are there
    # the profile a plan meets on its clock t(x) is the same wind, less the steady part
    xs, ts = np.array(xs[1:]), np.array(ts[1:])
    keep = np.diff(xs, prepend=0.0) > 0.05              # a strictly rising clock x -> t
    gx, gw = (np.asarray(a) for a in E.gust_head_profile(ep, race, xs[keep], ts[keep]))
    # probe mid-step, where the step is long against the profile's spacing
    x0, t0 = xs[keep][:-1], ts[keep][:-1]
    long = np.diff(xs[keep]) > 4 * E.GUST_STEP
    probe = 0.5 * (x0 + xs[keep][1:])[long]
    want = [hw(p, tp + 0.5 * dt) - steady(p) for p, tp in zip(probe, t0[long])]
    assert len(probe) > 50
    assert np.interp(probe, gx, gw) == pytest.approx(want, abs=0.02)


def test_the_reference_that_knows_the_gusts_replays_onto_its_own_episode(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    quiet = {"log": lambda *_: 0}
    steady = E.episode_optimum("SilesiaLap", WINDY, settings=COARSE, **quiet)
    gust = E.episode_optimum("SilesiaLap", WINDY, settings=COARSE, gusts=True, **quiet)
    assert gust["key"] != steady["key"] and gust["success"]
    assert gust["gusts"]["gust_seed"] == steady["unknown"]["gust_seed"]
    its = gust["gust_iterations_Wh"]
    assert its[0] == pytest.approx(steady["J_star_Wh"], rel=1e-9)
    assert len(its) <= E.GUST_ITERS + 1
    assert abs(its[-1] - its[-2]) <= E.GUST_TOL * its[-2] or len(its) == E.GUST_ITERS + 1
    # this day's gusts cost more than the steady wind: the steady J*_c misses it
    assert gust["J_star_Wh"] > 1.01 * steady["J_star_Wh"]
    # driven open loop in the episode itself, its schedule lands on its own J*
    ep_run = gust["replay"]["episode"]
    assert ep_run["finished"]
    assert abs(gust["replay"]["gap"]) < 0.01
    assert abs(ep_run["energy_Wh"] - gust["J_star_Wh"]) / gust["J_star_Wh"] < 0.01
    # while the steady optimum's schedule, in the same gusts, misses its J* by more
    assert abs(steady["replay"]["episode"]["energy_Wh"] - steady["J_star_Wh"]) \
        > 2 * abs(ep_run["energy_Wh"] - gust["J_star_Wh"])
    # the nominal episode has no gusts: the same entry either way
    n1 = E.episode_optimum("SilesiaLap", None, settings=COARSE, replay=False, **quiet)
    n2 = E.episode_optimum("SilesiaLap", None, settings=COARSE, replay=False, gusts=True,
                           **quiet)
    assert n2["key"] == n1["key"] and n2["J_star"] == n1["J_star"] and n2["gusts"] is None
    with pytest.raises(FileNotFoundError, match="--gusts"):
        E.episode_optimum("SilesiaLap", WINDY + 1, settings=COARSE, gusts=True, solve=False)
    # the replayed yardstick: the lower of J* and what its schedule spent in the full car
    # (in the steady wind; knowing the gusts, in its own episode)
    assert E.reference_Wh(gust) == gust["J_star_Wh"]
    assert E.reference_Wh(gust, replayed=True) == min(gust["J_star_Wh"], ep_run["energy_Wh"])
    run = steady["replay"]["steady"]
    assert run["finished"] and E.reference_Wh(steady, replayed=True) == min(
        steady["J_star_Wh"], run["energy_Wh"])
    with pytest.raises(ValueError, match="no replay.*--no-replay"):
        E.reference_Wh(n1, replayed=True)
    res = evaluate("SilesiaLap", [WINDY], rivals=("adaptive_cruise",), n_boot=50,
                   optimum_kw={"settings": COARSE, "replay": False}, log=lambda *_: 0,
                   reference=("gusts-replayed", "steady-replayed"))   # replays: cached
    by = res["episodes"][0]["J_star_Wh_by_reference"]
    assert by["gusts-replayed"] == E.reference_Wh(gust, True) <= gust["J_star_Wh"]
    assert by["steady-replayed"] == E.reference_Wh(steady, True)
    assert "in the full car, in the episode)" in table(res)


def test_evaluate_refuses_an_unknown_reference():
    with pytest.raises(ValueError, match="reference = 'calm'.*steady, gusts"):
        evaluate("SilesiaLap", [WINDY], reference="calm")


def test_one_evaluation_is_judged_against_both_references(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    res = evaluate("SilesiaLap", [WINDY], rivals=("adaptive_cruise",), solve_missing=True,
                   optimum_kw={"settings": COARSE, "replay": False}, n_boot=50,
                   reference=("gusts", "steady"), log=lambda *_: 0)
    assert res["reference"] == "gusts" and res["rows"] is res["judged"]["gusts"]["rows"]
    ep = res["episodes"][0]
    by = ep["J_star_Wh_by_reference"]
    assert ep["J_star_Wh"] == by["gusts"] and by["gusts"] > 1.01 * by["steady"]
    J = ep["adaptive_cruise"]["J_Wh"]
    for ref in ("gusts", "steady"):
        row = res["judged"][ref]["rows"][0]
        assert row["G_c"]["mean"] == pytest.approx(abs(J - by[ref]) / by[ref])
    text = table(res)
    assert text.count("| adaptive_cruise |") == 2 and "the gusts)" in text
