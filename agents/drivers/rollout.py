"""Run a policy on the vector env: one episode per row, returns, race results and traces.

    >>> res = rollout(policy, {"format": "Sprint"}, seeds=[0, 1, 2])
    >>> res["return"], res["race"]["time"]           # arrays over the episodes

Row j gets seed seeds[j] (which draws its car when config["randomize"]), the policy acts on
the whole batch each step, and a row's first episode is kept (the vector env's autoreset
starts another one, which is discarded).
"""

from __future__ import annotations

import numpy as np

from mvm_env.vector import MVMRaceVectorEnv

TRACE_NAMES = ("t", "x", "v", "I", "V", "M_brake", "slip_b", "E_Wh")


def make_vec_env(config: dict, n: int, parallel="auto"):
    return MVMRaceVectorEnv(n, config=dict(config), parallel=parallel)


def rollout(policy, config: dict | None = None, seeds=None, n: int | None = None,
            record: bool = False, parallel="auto") -> dict:
    """One episode per row; returns {"return" (n,), "race": {key: (n,)}, "trace": [...]}.

    race: finished, time, distance, energy_Wh, m_per_Wh; on a circuit also laps, stops and
    dnf_reason (None for a finisher).

    seeds: a list (one episode each) or None (n rows seeded 0..n-1). record: also return a
    per-episode trace dict (TRACE_NAMES arrays, one sample per control step incl. t = 0).
    """
    config = dict(config or {})
    if seeds is None:
        seeds = list(range(n or 1))
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    env = make_vec_env(config, n, parallel)
    obs, _ = env.reset(seed=seeds)
    scales = env.task.scales
    i_I, i_slip = 5, 7
    policy.reset()
    ret = np.zeros(n)
    done = np.zeros(n, dtype=bool)
    race = {"finished": np.zeros(n, dtype=bool), "time": np.full(n, np.nan),
            "distance": np.full(n, np.nan), "energy_Wh": np.full(n, np.nan),
            "m_per_Wh": np.full(n, np.nan)}
    if env.task.course is not None:       # circuits: laps done and stops made, and why not
        race.update(laps=np.zeros(n, dtype=np.int64), stops=np.zeros(n, dtype=np.int64),
                    dnf_reason=np.full(n, None, dtype=object))
    traces = [[] for _ in range(n)] if record else None
    if record:
        for j in range(n):
            traces[j].append((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    max_steps = env.max_episode_steps + 1
    for _ in range(max_steps):
        a = np.asarray(policy(obs), dtype=np.float32).reshape(n, 2)
        obs, r, term, trunc, info = env.step(a)
        live = ~done
        ret[live] += r[live]
        if record:
            phys = obs.astype(np.float64) * scales
            for j in np.flatnonzero(live):
                traces[j].append((info["t"][j], info["x"][j], info["v"][j], phys[j, i_I],
                                  info["V"][j], info["M_brake"][j], phys[j, i_slip],
                                  info["E_batt"][j] / 3600.0))
        ended = (term | trunc) & live
        if ended.any():
            if "race" in info:
                for k in race:
                    if k in info["race"]:
                        race[k][ended] = np.asarray(info["race"][k])[ended]
            missing = ended & np.isnan(race["time"])
            if missing.any():   # truncated without a race result: take the step's state
                race["time"][missing] = info["t"][missing]
                race["distance"][missing] = info["x"][missing]
                race["energy_Wh"][missing] = info["E_batt"][missing] / 3600.0
            done |= ended
        if done.all():
            break
    env.close()
    out = {"return": ret, "race": race, "seeds": seeds, "format": env.task.format.name}
    if record:
        out["trace"] = [dict(zip(TRACE_NAMES, np.array(tr).T)) for tr in traces]
    return out
