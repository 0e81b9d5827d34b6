"""Speed per episode: the RK4 step chosen per control step against the fixed 2e-4 s step.

    .venv/bin/python benchmarks/bench_step.py             # ~3 min on a free core
    .venv/bin/python benchmarks/bench_step.py --quick     # the short races only

Every race runs twice side by side, in alternating rounds (best of the rounds, thread CPU
time and wall time): once with ``physics_dt = 2e-4`` (the old default) and once with the
step chosen per control step (``physics_dt = None``, the default). The env races drive a
fixed schedule through ``MVMRaceEnv``: full voltage (Sprint, TimeTrial, EnergyBudget: the
env cuts the supply at the budget), or a launch at full voltage to 7 m/s and then 17.3 V
(Eco, the best constant voltage of docs/results). Random actions are a Sprint of uniform
random actions (a DNF, 600 steps). The lap races use ``simulate`` on the Silesia Ring: a
3 s launch, then 15 V (about 23 km/h) for one lap, and for 11 laps (the Eco-marathon race).
Reported: seconds per episode, RK4 steps, the speed ratio, and how far the two results
differ (finish time or distance, battery energy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

SEED = 3


def _env_race(fmt, dt, acts=None):
    from mvm_env.env import MVMRaceEnv

    env = MVMRaceEnv({"format": fmt, "physics_dt": dt})
    env.reset(seed=SEED)
    steps, k = 0, 0
    while True:
        if acts is not None:
            a = acts[k % len(acts)]
        elif fmt == "Eco":
            a = np.array([1.0 if env._cars.Y[0, 1] < 7.0 else 2 * 17.3 / 50.9 - 1, -1.0])
        else:
            a = np.array([1.0, -1.0])
        _, _, term, trunc, info = env.step(a)
        steps += int(env._cars.n_used[0])
        k += 1
        if term or trunc:
            r = info["race"]
            return steps, (r["time"] if r["finished"] else r["distance"]), r["energy_Wh"]


def _lap_race(laps, dt):
    from mvm_env import simulate
    from mvm_env.track import get_track

    track = get_track("silesia_ring_2025")
    T = laps * track.length / 6.3 + 3.0
    n = int(round(T / 0.1))
    V = np.where(np.arange(n) * 0.1 < 3.0, 50.9, 15.0)
    tel = simulate(n * 0.1, V, params=None, dt=dt, control_dt=0.1, record_dt=0.1,
                   track=track)
    return int(tel.n_steps.sum()), float(tel.x[-1]), float(tel.E_batt[-1] / 3600)


def _races(quick):
    rng = np.random.default_rng(SEED)
    acts = rng.uniform(-1, 1, (600, 2))
    races = {f: (lambda dt, f=f: _env_race(f, dt)) for f in
             ("Sprint", "TimeTrial", "EnergyBudget", "Eco")}
    races["random actions (Sprint)"] = lambda dt: _env_race("Sprint", dt, acts)
    races["Silesia, 1 lap"] = lambda dt: _lap_race(1, dt)
    if not quick:
        races["Silesia, 11 laps"] = lambda dt: _lap_race(11, dt)
    return races


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip the 11-lap race")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    import os
    print(f"# bench_step: {a.rounds} rounds, load average {os.getloadavg()[0]:.2f}")
    rows = []
    for name, race in _races(a.quick).items():
        race(2e-4), race(None)                                  # compile and warm up
        best = {2e-4: [np.inf, np.inf], None: [np.inf, np.inf]}
        out = {}
        rounds = 1 if "11 laps" in name else a.rounds
        for r in range(rounds):
            for dt in ((2e-4, None) if r % 2 == 0 else (None, 2e-4)):
                w, c = time.perf_counter(), time.thread_time()
                out[dt] = race(dt)
                c, w = time.thread_time() - c, time.perf_counter() - w
                best[dt] = [min(best[dt][0], c), min(best[dt][1], w)]
        (nf, rf, ef), (na, ra, ea) = out[2e-4], out[None]
        rows.append((name, best[2e-4][0], best[None][0], best[2e-4][1] / best[None][1], nf, na,
                     abs(ra - rf) / abs(rf), abs(ea - ef) / abs(ef)))
        print(f"  {name} done", flush=True)
    print("\n| race | fixed 2e-4 s [s CPU] | chosen per step [s CPU] | speed-up CPU | "
          "speed-up wall | RK4 steps fixed | RK4 steps chosen | result rel. diff | "
          "energy rel. diff |\n|---|---|---|---|---|---|---|---|---|")
    for name, cf, ca, wr, nf, na, dr, de in rows:
        print(f"| {name} | {cf:.3f} | {ca:.3f} | {cf / ca:.2f}x | {wr:.2f}x | {nf} | {na} | "
              f"{dr:.1e} | {de:.1e} |")


if __name__ == "__main__":
    main()
