"""Where the work of a control step goes, on uniform random actions: RK4 substeps per control
step (the ones taken, and what RK4's stability alone would allow), and evaluations of the
load-transfer loop's body per right-hand side.

    .venv/bin/python benchmarks/step_census.py                 # ~2 min on 2 cores
    .venv/bin/python benchmarks/step_census.py --steps 300 --ids mvm_env/Sprint-v3

The loop count runs the kernels as plain Python (NUMBA_DISABLE_JIT=1, in a child process)
with the loop body wrapped by a counter; the substep census runs compiled.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COUNT = r"""
import json, sys
import gymnasium as gym
import mvm_env.physics.derivatives as D
calls = dict(rhs=0, body=0)
body, rhs = D._at_load, D._rhs
def counted_body(*a):
    calls["body"] += 1
    return body(*a)
def counted_rhs(*a):
    calls["rhs"] += 1
    return rhs(*a)
D._at_load, D._rhs = counted_body, counted_rhs
env = gym.make(sys.argv[1])
env.reset(seed=0)
env.action_space.seed(0)
for _ in range(20):
    env.step(env.action_space.sample())
calls.update(rhs=0, body=0)
for _ in range(int(sys.argv[2])):
    _, _, term, trunc, _ = env.step(env.action_space.sample())
    if term or trunc:
        env.reset()
print(json.dumps(calls))
"""


def loop_evaluations(env_id: str, steps: int) -> float:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", COUNT, env_id, str(steps)], env=env,
                         check=True, capture_output=True, text=True)
    c = json.loads(out.stdout.strip().splitlines()[-1])
    return c["body"] / c["rhs"]


def substeps(env_id: str, steps: int) -> dict:
    import gymnasium as gym

    import mvm_env  # noqa: F401
    from mvm_env.physics.step_size import stable_steps

    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    fleet = next(a for a in vars(env.unwrapped).values() if hasattr(a, "n_used"))
    T = fleet.setup.control_dt
    used, stable = [], []
    for _ in range(steps):
        y = (fleet._y0 if fleet.kernel == "single" else fleet.Y[0]).copy()
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        p = fleet._p0 if fleet.kernel == "single" else fleet.P[0]
        stable.append(stable_steps(y, float(fleet.V[0]), float(fleet.M[0]), p, fleet.setup.tab,
                                   T)[0])
        used.append(int(fleet.n_used[0]))
        if term or trunc:
            env.reset()
    u, s = np.array(used), np.array(stable)
    return dict(used_median=float(np.median(u)), used_mean=float(u.mean()),
                stable_median=float(np.median(s)), stable_p10=float(np.percentile(s, 10)),
                stable_p90=float(np.percentile(s, 90)), control_dt=T)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ids", nargs="+", default=["mvm_env/Sprint-v3", "mvm_env/SilesiaLap-v3"])
    ap.add_argument("--steps", type=int, default=600, help="random control steps per id (600)")
    ap.add_argument("--loop-steps", type=int, default=10,
                    help="control steps of the plain-Python loop count (10)")
    args = ap.parse_args(argv)
    for env_id in args.ids:
        s = substeps(env_id, args.steps)
        n = loop_evaluations(env_id, args.loop_steps)
        print(f"{env_id}: substeps per control step of {s['control_dt']:g} s: taken median "
              f"{s['used_median']:.0f} (mean {s['used_mean']:.0f}); RK4 stability alone: "
              f"median {s['stable_median']:.0f} (p10 {s['stable_p10']:.0f}, p90 "
              f"{s['stable_p90']:.0f}); loop-body evaluations per rhs {n:.2f}", flush=True)


if __name__ == "__main__":
    main()
