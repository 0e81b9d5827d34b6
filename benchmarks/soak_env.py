"""Soak test: 10^6 random-action car-steps across all race formats, asserting no NaN/inf.

    .venv/bin/python benchmarks/soak_env.py                  # 1e6 steps, N = 256 per format
    .venv/bin/python benchmarks/soak_env.py --steps 1e5 --threads 1

Runs MVMRaceVectorEnv (randomised cars, next-step autoreset) with a mix of actions per batch:
a quarter uniform in the Box, a quarter uniform in [-1.5, 1.5]^2 (clipped by the env), a
quarter mostly full throttle (reaches top speed and the finish), a quarter pulse-and-glide
with random brake stabs. Every step asserts finite observations, rewards and states, and that
observations stay inside the observation space. Prints the wall time and throughput.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mvm_env.tasks import OBS_HIGH, OBS_LOW
from mvm_env.vector import MVMRaceVectorEnv

FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")


def actions(rng, obs, n):
    a = rng.uniform(-1.0, 1.0, (n, 2))
    q = n // 4
    a[q:2 * q] = rng.uniform(-1.5, 1.5, (q, 2))
    a[2 * q:3 * q, 0] = np.where(rng.random(q) < 0.9, 1.0, a[2 * q:3 * q, 0])
    a[2 * q:3 * q, 1] = np.where(rng.random(q) < 0.9, -1.0, a[2 * q:3 * q, 1])
    v = obs[3 * q:, 0] * 20.0                                  # [m/s]
    a[3 * q:, 0] = np.where(v < 7.5, 1.0, -1.0)
    a[3 * q:, 1] = np.where(rng.random(n - 3 * q) < 0.05, 1.0, -1.0)
    return a.astype(np.float32)


def soak(total_steps: int, num_envs: int, parallel, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    per_format = int(np.ceil(total_steps / len(FORMATS) / num_envs))
    stats = {"steps": 0, "episodes": 0, "finished": 0, "max_v": 0.0, "max_I": 0.0}
    t0 = time.perf_counter()
    for k, fmt in enumerate(FORMATS):
        env = MVMRaceVectorEnv(num_envs, {"format": fmt, "randomize": True}, parallel=parallel)
        obs, _ = env.reset(seed=seed + 1000 * k)
        for _ in range(per_format):
            obs, r, term, trunc, info = env.step(actions(rng, obs, num_envs))
            Y = env._cars.Y
            assert np.all(np.isfinite(obs)), f"{fmt}: non-finite observation"
            assert np.all(np.isfinite(r)), f"{fmt}: non-finite reward"
            assert np.all(np.isfinite(Y)), f"{fmt}: non-finite state"
            assert np.all(obs >= OBS_LOW) and np.all(obs <= OBS_HIGH), f"{fmt}: obs off the Box"
            stats["steps"] += num_envs
            stats["max_v"] = max(stats["max_v"], float(Y[:, 1].max()))
            stats["max_I"] = max(stats["max_I"], float(Y[:, 4].max()))
            if "race" in info:
                m = info["_race"]
                stats["episodes"] += int(m.sum())
                stats["finished"] += int(info["race"]["finished"][m].sum())
        print(f"  {fmt:12s} {per_format} steps x {num_envs} cars, kernel {env.kernel}, "
              f"{time.perf_counter() - t0:7.1f} s so far", flush=True)
    stats["wall_s"] = time.perf_counter() - t0
    return stats


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=float, default=1e6, help="car-steps in total (default 1e6)")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    ap.add_argument("--serial", action="store_true", help="single-core batch kernel")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.threads:
        import numba
        numba.set_num_threads(args.threads)
    print(f"soak: {int(args.steps):,} random-action steps, N = {args.num_envs} per format")
    s = soak(int(args.steps), args.num_envs, False if args.serial else "auto", args.seed)
    print(f"OK: {s['steps']:,} car-steps in {s['wall_s']:.1f} s "
          f"({s['steps'] / s['wall_s']:,.0f} car-steps/s, control_dt 0.1 s = "
          f"{s['steps'] * 0.1 / s['wall_s']:,.0f} x real time); {s['episodes']} episodes ended "
          f"({s['finished']} finished); max v {s['max_v']:.2f} m/s, max I {s['max_I']:.1f} A; "
          "no NaN/inf")


if __name__ == "__main__":
    main()
