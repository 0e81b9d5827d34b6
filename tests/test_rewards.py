"""The reward ranks simple controllers the way each race does (see mvm_env.tasks)."""

import numpy as np
import pytest

from mvm_env.env import MVMRaceEnv, decode_obs
from mvm_env.tasks import WH

V_MAX = 50.9   # default car's battery EMF [V]


# --- simple controllers: (decoded obs, memory dict) -> action ---------------------------------
def const(V, brake=-1.0):
    a0 = 2.0 * V / V_MAX - 1.0
    return lambda o, m: (a0, brake)


def pulse_glide(hi=9.0, lo=6.0, brake=-1.0):
    """Full voltage until hi [m/s], coast until lo, repeat."""
    def ctrl(o, m):
        if o["v"] >= hi:
            m["on"] = False
        elif o["v"] <= lo:
            m["on"] = True
        return (1.0, brake) if m.get("on", True) else (-1.0, -1.0)
    return ctrl


def stop_short(base, x_stop):
    """Drive with base until x_stop [m], then brake hard: a non-finisher that nearly made it."""
    def ctrl(o, m):
        return base(o, m) if o["x"] < x_stop else (-1.0, 1.0)
    return ctrl


IDLE = const(0.0)
FULL = const(V_MAX)

# brake a1 = 0.2: 110 N*m, 0.4: 220 N*m (M_brake = max(a1, 0) M_brake_max, mvm_env.actions)
CONTROLLERS = {
    "Sprint": {"idle": IDLE, "full": FULL, "full+brake": const(V_MAX, 0.2),
               "full+heavy brake": const(V_MAX, 0.4), "25 V": const(25.0),
               "pulse-glide": pulse_glide(), "stop at 180 m": stop_short(FULL, 180.0)},
    "Eco": {"idle": IDLE, "full": FULL, "pulse-glide": pulse_glide(9.0, 6.0),
            "pulse-glide+brake": pulse_glide(9.0, 6.0, 0.2), "12 V": const(12.0),
            "stop at 985 m": stop_short(pulse_glide(9.0, 6.0), 985.0)},
    "TimeTrial": {"idle": IDLE, "25 V": const(25.0), "40 V": const(40.0), "full": FULL,
                  "full+brake": const(V_MAX, 0.2)},
    "EnergyBudget": {"idle": IDLE, "full": FULL, "full+brake": const(V_MAX, 0.2),
                     "pulse-glide": pulse_glide(9.0, 6.0)},
}


def run(fmt, ctrl, config=None):
    env = MVMRaceEnv({"format": fmt, **(config or {})})
    obs, _ = env.reset(seed=0)
    mem, rewards, parts = {}, [], []
    while True:
        obs, r, term, trunc, info = env.step(np.array(ctrl(decode_obs(obs, env), mem), np.float32))
        rewards.append(r)
        parts.append(info["rewards"])
        assert r == pytest.approx(sum(info["rewards"].values()), abs=1e-12)
        if term or trunc:
            return {"G": float(np.sum(rewards)), "r": np.array(rewards), "parts": parts,
                    "race": info["race"], "task": env.task, "trunc": trunc}


@pytest.fixture(scope="module")
def results():
    return {fmt: {name: run(fmt, c) for name, c in ctrls.items()}
            for fmt, ctrls in CONTROLLERS.items()}


def test_sprint_full_voltage_beats_idle(results):
    s = results["Sprint"]
    assert s["full"]["race"]["finished"] and not s["idle"]["race"]["finished"]
    assert s["full"]["G"] > s["idle"]["G"]
    assert s["idle"]["G"] == pytest.approx(-2.0)          # -w_t - w_dnf, nothing else
    assert s["full"]["race"]["time"] == pytest.approx(17.3826, abs=0.0005)   # test_simulate PINNED
    # finishing earlier scores higher: order of returns = order of finish times
    fin = [v for v in s.values() if v["race"]["finished"]]
    assert len(fin) >= 4
    by_time = sorted(fin, key=lambda v: v["race"]["time"])
    assert [v["G"] for v in by_time] == sorted((v["G"] for v in fin), reverse=True)


def test_eco_pulse_and_glide_beats_full_voltage_and_gentle(results):
    e = results["Eco"]
    pg, full, gentle = e["pulse-glide"], e["full"], e["12 V"]
    assert pg["race"]["finished"] and full["race"]["finished"]
    assert not gentle["race"]["finished"] and gentle["race"]["time"] == pytest.approx(144.0)
    assert pg["race"]["energy_Wh"] < full["race"]["energy_Wh"]
    assert pg["G"] > full["G"] > gentle["G"]
    # least energy scores higher among all finishers
    fin = [v for v in e.values() if v["race"]["finished"]]
    by_energy = sorted(fin, key=lambda v: v["race"]["energy_Wh"])
    assert [v["G"] for v in by_energy] == sorted((v["G"] for v in fin), reverse=True)


@pytest.mark.parametrize("fmt, alone, both", [
    ("Sprint", "full", "full+brake"), ("TimeTrial", "full", "full+brake"),
    ("EnergyBudget", "full", "full+brake"), ("Eco", "pulse-glide", "pulse-glide+brake")])
def test_throttle_and_brake_at_once_scores_below_throttle_alone(results, fmt, alone, both):
    assert results[fmt][both]["G"] < results[fmt][alone]["G"]


@pytest.mark.parametrize("fmt", ["Sprint", "Eco"])
def test_every_finisher_beats_every_non_finisher(results, fmt):
    res = results[fmt]
    fin = [v["G"] for v in res.values() if v["race"]["finished"]]
    dnf = [v["G"] for v in res.values() if not v["race"]["finished"]]
    assert len(fin) >= 3 and len(dnf) >= 2, (fin, dnf)
    assert min(fin) > max(dnf)
    task = next(iter(res.values()))["task"]
    for v in res.values():                        # the energy bound behind the finish bonus
        assert v["race"]["energy_Wh"] * WH <= task.E_bound
    # the bound: w_f covers w_E E_bound / E_s, so the gap is at least w_f,base + w_dnf
    w = task.weights
    assert task.finish_bonus == pytest.approx(
        w.finish + w.energy * task.E_bound / task.E_scale)
    assert min(fin) - max(dnf) > 0
    near = res["stop at 180 m" if fmt == "Sprint" else "stop at 985 m"]
    assert not near["race"]["finished"] and near["race"]["distance"] > 0.9 * task.distance


@pytest.mark.parametrize("fmt", ["TimeTrial", "EnergyBudget"])
def test_more_distance_more_reward(results, fmt):
    res = list(results[fmt].values())
    by_dist = sorted(res, key=lambda v: v["race"]["distance"])
    assert [v["G"] for v in by_dist] == sorted(v["G"] for v in res)
    for v in res:                                   # the return is exactly distance / x_ref
        assert v["G"] == pytest.approx(v["race"]["distance"] / 1000.0, rel=1e-9, abs=1e-12)
    assert len({round(v["race"]["distance"], 3) for v in res}) == len(res)


def test_energy_budget_binds_and_efficiency_wins(results):
    eb = results["EnergyBudget"]
    assert eb["full"]["race"]["energy_Wh"] == pytest.approx(20.0, abs=0.01)
    assert eb["pulse-glide"]["G"] > eb["full"]["G"]       # spending it wisely goes further


def test_standing_still_never_pays(results):
    for fmt, res in results.items():
        idle = res["idle"]
        assert np.all(idle["r"] <= 0.0), fmt
        assert idle["race"]["distance"] == 0.0 and idle["race"]["energy_Wh"] == 0.0
        others = [v["G"] for k, v in res.items() if k != "idle"]
        if fmt == "Eco":   # a DNF that wasted energy can score lower; no finisher can
            assert idle["G"] < min(v["G"] for v in res.values() if v["race"]["finished"])
            assert idle["G"] < res["12 V"]["G"]
        else:
            assert idle["G"] < min(others), fmt


@pytest.mark.parametrize("fmt", ["Sprint", "Eco"])
def test_ending_early_never_pays(results, fmt):
    """From every step of a finishing run, the reward still to come is positive."""
    for name, v in results[fmt].items():
        if v["race"]["finished"]:
            to_go = np.cumsum(v["r"][::-1])[::-1]
            assert np.all(to_go > 0.0), name
        assert not v["trunc"]                       # only the race rules end episodes


def test_reward_parts_add_up_to_the_race_result(results):
    for res in results.values():
        for v in res.values():
            task, race = v["task"], v["race"]
            tot = {k: sum(p[k] for p in v["parts"]) for k in v["parts"][0]}
            w = task.weights
            x_s, E_s = task.x_scale, task.E_scale
            assert tot["progress"] == pytest.approx(w.progress * race["distance"] / x_s)
            assert tot["time"] == pytest.approx(-w.time * race["time"] / task.time_limit)
            assert tot["energy"] == pytest.approx(-w.energy * race["energy_Wh"] * WH / E_s)
            goal = task.distance is not None
            assert tot["finish"] == (task.finish_bonus if goal and race["finished"] else 0.0)
            assert tot["dnf"] == (-w.dnf if goal and not race["finished"] else 0.0)
    eco = results["Eco"]["full"]["task"]
    assert eco.finish_bonus == pytest.approx(1.0 + 1.1 * V_MAX ** 2 / 0.107 * 144.0 / (40 * WH))
