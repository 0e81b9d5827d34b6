"""Per-episode circuit optimum and the held-out metrics (smoke-size grids)."""

import math

import numpy as np
import pytest

from mvm_env.conditions import Wind, wind_components
from mvm_env.fleet import resolve_config
from mvm_env.track import get_track
from agents.evaluation.circuit_metrics import gap_c, headroom, ns_c, summarize
from agents.evaluation.heldout import evaluate, table
from agents.optimal import episode as E
from agents.optimal.circuit_spec import (SPEC_TABLE_CASES, STOP_MARGIN, CircuitSpecError,
                                         race_from_env, stop_point)
from agents.optimal.course import course

SEED = E.HELD_OUT_START
#: coarse grids: a lap in a few seconds (the results are not references)
COARSE = {"ds": 10.0, "dp_grid": (0.2, 10.0), "fw_grid": (0.2, 10.0)}


@pytest.mark.parametrize("fmt", ["SilesiaLap", "SilesiaStop", "SilesiaRace"])
def test_env_built_race_matches_the_env_task(fmt):
    setup = resolve_config({"format": fmt})
    t = setup.task
    race = race_from_env(f"mvm_env/{fmt}-v3")
    assert race.lap_length == t.course.track.length
    assert race.distance == pytest.approx(t.distance, abs=1e-9)
    assert race.time_limit == t.time_limit            # the rounded rule, not 2100 / 11
    assert race.laps == t.course.laps
    assert race.start == "standing" and race.start_at == 0.0 and not race.end_stop
    if t.course.stop_zone is None:
        assert race.stops == ()
    else:
        a, b = t.course.stop_zone
        assert race.stops == (b - STOP_MARGIN,)
        assert a < race.stops[0] - 3.0                 # the replay stops within 3 m before it
    # the issue table's lap is a different race, and says so by its numbers
    assert SPEC_TABLE_CASES["lap"].lap_length != race.lap_length


def test_env_race_follows_config_overrides():
    race = race_from_env("SilesiaStop", {"laps": 2, "stop_zone": (100.0, 150.0),
                                         "control_dt": 0.05})
    setup = resolve_config({"format": "SilesiaStop", "laps": 2, "stop_zone": (100.0, 150.0),
                            "control_dt": 0.05})
    assert race.laps == 2 and race.stops == (145.0,)
    assert race.time_limit == setup.task.time_limit
    assert race.stop_positions() == pytest.approx([145.0, 145.0 + race.lap_length])
    with pytest.raises(CircuitSpecError):
        stop_point((100.0, 150.0), 101.0)               # no room for the replay's braking
    with pytest.raises(CircuitSpecError):
        race_from_env("Eco")


def test_head_wind_convention_equals_the_env_along_the_track():
    track = get_track("silesia_ring_2025")
    U, frm = 3.0, 40.0
    race = race_from_env("SilesiaLap", wind_speed=U, wind_from_deg=frm)
    cr = course(race, ds=0.5)
    # the optimum's per-step head wind vs mvm_env.conditions.wind_components at the step's
    # sub-points (course averages 8 of them)
    hd = np.unwrap(track.heading)
    s_grid = track.s
    sub = (np.arange(8) + 0.5) / 8
    uu = cr.x[:-1, None] + cr.ds[:, None] * sub[None, :]
    h_env = wind_components(Wind(U, frm), np.interp(uu.ravel() % track.length, s_grid, hd))[0]
    assert np.allclose(cr.w_head, h_env.reshape(uu.shape).mean(axis=1), atol=1e-9)
    # it really varies around the lap (a wrong sign or angle would not be caught otherwise)
    assert cr.w_head.max() > 2.0 and cr.w_head.min() < -2.0
    # and the env itself writes the same head wind (steady wind, no gusts) at the car
    import gymnasium as gym

    env = gym.make("mvm_env/SilesiaLap-v3",
                   config={"wind": {"speed": U, "from_deg": frm, "intensity": 0.0}})
    env.reset(seed=0)
    hw = E.head_wind_fn(track, U, frm)
    x = 0.0
    for _ in range(300):
        _, _, term, _, info = env.step(np.array([0.2, -1.0], np.float32))
        assert info["wind_head"] == pytest.approx(hw(x), abs=1e-9)
        assert info["wind_head"] == pytest.approx(
            np.interp(x, cr.x[:-1] + 0.5 * cr.ds, cr.w_head), abs=0.05)
        x = info["x"]
        if term:
            break
    assert x > 100.0


def test_read_episode_knows_the_car_and_steady_wind_not_the_gusts():
    ep = E.read_episode("SilesiaLap", SEED)
    from mvm_env.vector import MVMRaceVectorEnv

    venv = MVMRaceVectorEnv(2, config={"format": "SilesiaLap", "randomize": True})
    _, info = venv.reset(seed=[SEED, SEED + 1])
    c = info["conditions"]
    for k in E.KNOWN:            # the vector env's row of the same seed: the same episode
        assert ep["known"][k] == c[k][0]
    assert ep["known"]["m_driver"] != c["m_driver"][1]
    assert set(ep["known"]) == set(E.KNOWN)
    assert "gust_seed" not in ep["known"] and "wind_intensity" not in ep["known"]
    assert ep["params"].body.m_driver == ep["known"]["m_driver"]
    assert ep["params"].tyre.c1 == ep["known"]["c1"]
    nom = E.read_episode("SilesiaLap", None)
    assert nom["known"]["wind_speed"] == 0.0 and nom["params"].body.m_driver == 75.0


def test_cache_round_trip_and_key(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    r1 = E.episode_optimum("SilesiaLap", SEED, settings=COARSE, replay=False, log=lambda *_: 0)
    assert r1["success"] and r1["T"] <= r1["race"]["time_limit"] + 1e-4
    assert r1["race"]["lap_length"] == resolve_config({"format": "SilesiaLap"}).task.distance
    files = list((tmp_path / "SilesiaLap").glob("*.json"))
    assert len(files) == 1 and files[0].stem == r1["key"]
    r2 = E.episode_optimum("SilesiaLap", SEED, settings=COARSE, replay=False, solve=False)
    assert r2["J_star"] == r1["J_star"] and r2["known"] == r1["known"]
    ep_a, ep_b = E.read_episode("SilesiaLap", SEED), E.read_episode("SilesiaLap", SEED + 1)
    st = E.settings_for("SilesiaLap", **COARSE)
    assert E.cache_key(ep_a, st, replay=True) != r1["key"]     # the replay is in the entry
    assert E.cache_key(ep_a, st, replay=False) == r1["key"]
    assert E.cache_key(ep_b, st, replay=False) != r1["key"]          # other conditions
    assert E.cache_key(ep_a, {**st, "ds": 5.0}, replay=False) != r1["key"]   # solver
    assert E.cache_key(ep_a, st, stop_at="start", replay=False) == r1["key"]  # no stop here
    ep_c = dict(ep_a, known={**ep_a["known"], "wind_speed": ep_a["known"]["wind_speed"] + 1e-9})
    assert E.cache_key(ep_c, st, replay=False) != r1["key"]
    monkeypatch.setattr(E, "CODE_VERSION", "other")
    assert E.cache_key(ep_a, st, replay=False) != r1["key"]
    with pytest.raises(FileNotFoundError):
        E.episode_optimum("SilesiaLap", SEED, settings=COARSE, replay=False, solve=False)


def test_head_wind_and_heavier_car_cost_energy(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    nom = E.episode_optimum("SilesiaLap", None, settings=COARSE, replay=False, log=lambda *_: 0)
    st = E.settings_for("SilesiaLap", **COARSE)
    ep = E.read_episode("SilesiaLap", None)
    heavy = ep["params"].replace(m_driver=90.0)
    J_heavy = E.reference_optimum(E.episode_race(ep), heavy, st, log=lambda *_: 0)["J"]
    windy = race_from_env("SilesiaLap", wind_speed=4.0, wind_from_deg=112.0)
    J_windy = E.reference_optimum(windy, ep["params"], st, log=lambda *_: 0)["J"]
    assert J_heavy > nom["J_star"] * 1.01 and J_windy > nom["J_star"] * 1.01


def test_freewheel_car_uses_the_dp(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    r = E.episode_optimum("SilesiaLap", SEED, freewheel=True, settings=COARSE,
                          log=lambda *_: 0)
    assert r["freewheel"] and r["method"].startswith("qs.DP") and "replay" not in r
    assert math.isfinite(r["J_star"]) and r["T"] <= r["race"]["time_limit"] + 1e-4


def test_gap_and_normalized_score_on_constructed_numbers():
    J_star = np.array([100.0, 100.0, 100.0, 100.0, 100.0])
    J_ac = np.array([110.0, 110.0, 101.0, np.nan, 110.0])
    J = np.array([105.0, 99.0, 100.5, 104.0, np.nan])            # last: a DNF
    G = gap_c(J, J_star)
    assert G[:4] == pytest.approx([0.05, 0.01, 0.005, 0.04]) and np.isnan(G[4])
    assert headroom(J_ac, J_star)[:3] == pytest.approx([0.10, 0.10, 0.01])
    NS = ns_c(J, J_ac, J_star)
    assert NS[0] == pytest.approx(0.5)
    assert NS[1] == pytest.approx(11 / 10)        # below J*: > 1 (the reduced model's J*)
    assert np.isnan(NS[2])                        # headroom 1 % < 2 %: not reported
    assert np.isnan(NS[3]) and np.isnan(NS[4])    # the cruise's DNF, the policy's DNF
    assert ns_c(J_ac, J_ac, J_star)[0] == 0.0 and ns_c(J_star, J_ac, J_star)[0] == 1.0
    s = summarize(G)
    assert s["n"] == 4 and s["mean"] == pytest.approx(0.105 / 4)
    assert s["mean_ci"][0] <= s["mean"] <= s["mean_ci"][1]


def test_harness_on_two_seeds_with_a_baseline(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_EPISODE_CACHE", str(tmp_path))
    seeds = [SEED, SEED + 1]
    res = evaluate("SilesiaLap", seeds, ["constant"], rivals=("adaptive_cruise",),
                   solve_missing=True, optimum_kw={"settings": COARSE, "replay": False},
                   n_boot=200, log=lambda *_: 0)
    names = [r["policy"] for r in res["rows"]]
    assert names == ["constant", "adaptive_cruise"]
    ac = res["rows"][1]
    for ep in res["episodes"]:
        a = ep["adaptive_cruise"]
        if a["finished"]:
            assert a["G_c"] == pytest.approx(abs(a["J_Wh"] - ep["J_star_Wh"]) / ep["J_star_Wh"])
            # the cruise against itself: NS_c = 0 where reported
            assert a["NS_c"] == 0.0 or (math.isnan(a["NS_c"]) and ep["headroom_ac"] < 0.02)
    assert 0.0 <= ac["finish_rate"] <= 1.0
    assert "| constant |" in table(res)


def test_evaluate_judges_circuit_days_against_their_optimum(tmp_path):
    """python evaluate.py --format SilesiaLap --policy adaptive_cruise --seeds ... --json: one
    row per episode with the per-episode yardsticks, a summary per policy."""
    import json

    from agents.cli.evaluate import main

    out = tmp_path / "out.json"
    assert main(["--format", "SilesiaLap", "--policy", "adaptive_cruise", "--policy", "constant",
                 "--seeds", "1000000-1000001", "--json", str(out), "--no-plot"]) == 0
    res = json.loads(out.read_text())
    assert res["format"] == "SilesiaLap" and res["seeds"] == [1000000, 1000001]
    rows = res["episodes"]
    assert {(r["seed"], r["policy"]) for r in rows} == {
        (s, p) for s in (1000000, 1000001) for p in ("adaptive_cruise", "constant")}
    for r in rows:
        assert set(r) >= {"seed", "finished", "J_Wh", "J_star_Wh", "overspend", "G_c", "NS_c"}
        if r["finished"]:
            assert r["overspend"] == pytest.approx((r["J_Wh"] - r["J_star_Wh"]) / r["J_star_Wh"])
            assert r["G_c"] == pytest.approx(max(r["overspend"], 0.0), abs=1e-12)
    ns_ac = [r["NS_c"] for r in rows if r["policy"] == "adaptive_cruise"]
    assert any(math.isfinite(x) for x in ns_ac)             # NaN: too little headroom
    assert all(x == pytest.approx(0.0, abs=1e-12) for x in ns_ac if math.isfinite(x))
    summary = {s["policy"]: s for s in res["summary"]}
    assert set(summary) == {"adaptive_cruise", "constant"}
    for s in summary.values():
        assert 0.0 <= s["finish_rate"] <= 1.0
        assert {"mean", "mean_ci", "iqm", "iqm_ci", "n"} <= set(s["G_c"]) and "iqm" in s["NS_c"]


def test_evaluate_seeds_are_for_circuits(capsys):
    from agents.cli.evaluate import main

    with pytest.raises(SystemExit):
        main(["--format", "Sprint", "--policy", "full", "--seeds", "1-3"])
    assert "circuit formats" in capsys.readouterr().err
