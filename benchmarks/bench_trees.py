"""Two checkouts of mvm_env side by side: the core and the env on random actions, alternating
the trees round by round, each measurement in a fresh interpreter (warmed up first).

    .venv/bin/python benchmarks/bench_trees.py --base /path/to/other/checkout
    .venv/bin/python benchmarks/bench_trees.py --base ../old --rounds 5 --json out.json

Rows: ``core`` (rk4_advance, a full-voltage launch at DEFAULT_DT: substeps per CPU s),
``<id> random`` (uniform random actions from one seeded generator, single env, reset at every
episode end: car-steps per CPU s), ``<id> vec64`` (the native vector env, 64 cars) and
``<id> SyncVectorEnv 64`` (gymnasium's, of 64 single envs; its ratio to vec64 is printed). Each row
gives the median over rounds per tree and the ratio this tree / base. CPU time of the child
process, so other load on a shared machine counts less than in wall time.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import numpy as np
kind, arg, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
if kind == "core":
    from mvm_env import CarParams
    from mvm_env.physics import DEFAULT_DT, N_STATE, pack, rk4_advance
    p, tab = pack(CarParams())
    def run(k):
        y = np.zeros(N_STATE)
        rk4_advance(y, 50.9, 0.0, p, tab, DEFAULT_DT, k)
    run(10)
    t0 = time.process_time(); run(n); dt = time.process_time() - t0
    print(json.dumps(dict(rate=n / dt)))
else:
    import gymnasium as gym
    import mvm_env
    if kind == "random":
        env = gym.make(arg)
        env.action_space.seed(0)
        env.reset(seed=0)
        def run(k):
            for _ in range(k):
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                if term or trunc:
                    env.reset()
        cars = 1
    else:
        if kind == "sync":
            env = gym.vector.SyncVectorEnv([lambda: gym.make(arg)] * 64)
        else:
            env = gym.make_vec(arg, num_envs=64, vectorization_mode="vector_entry_point")
        env.action_space.seed(0)
        env.reset(seed=0)
        def run(k):
            for _ in range(k):
                env.step(env.action_space.sample())
        cars = 64
    run(5)
    t0 = time.process_time(); run(n); dt = time.process_time() - t0
    print(json.dumps(dict(rate=cars * n / dt)))
"""


def child(tree: Path, kind: str, arg: str, n: int) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CHILD, kind, arg, str(n)], env=env, check=True,
                         capture_output=True, text=True, cwd=str(tree))
    return json.loads(out.stdout.strip().splitlines()[-1])["rate"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="the other checkout (its root)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ids", nargs="+", default=["mvm_env/Sprint-v3", "mvm_env/SilesiaLap-v3"])
    ap.add_argument("--vec", action="store_true", help="also the native vector env, 64 cars")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    trees = {"this": ROOT, "base": args.base.resolve()}
    rows = [("core", "core", "-", 20000)]
    rows += [(f"{i} random", "random", i, 2000) for i in args.ids]
    if args.vec:
        rows += [(f"{i} vec64", "vec", i, 60) for i in args.ids]
        rows += [(f"{i} SyncVectorEnv 64", "sync", i, 60) for i in args.ids]
    for tree in trees.values():                    # compile or load each tree's kernels first
        for _, kind, arg, _ in rows:
            child(tree, kind, arg, 1)
    out = {}
    for name, kind, arg, n in rows:
        rates = {t: [] for t in trees}
        for _ in range(args.rounds):
            for t, tree in trees.items():
                rates[t].append(child(tree, kind, arg, n))
        med = {t: statistics.median(r) for t, r in rates.items()}
        out[name] = dict(rates=rates, median=med, ratio=med["this"] / med["base"])
        print(f"{name:32s} this {med['this']:12,.0f}/CPU-s  base {med['base']:12,.0f}/CPU-s  "
              f"ratio {med['this'] / med['base']:.2f}", flush=True)
    for i in args.ids if args.vec else ():
        n, y = out[f"{i} vec64"]["median"], out[f"{i} SyncVectorEnv 64"]["median"]
        print(f"{i}: native vector env / SyncVectorEnv at 64 cars: this {n['this'] / y['this']:.2f}"
              f", base {n['base'] / y['base']:.2f}")
    if args.json:
        meta = dict(date=time.strftime("%Y-%m-%d"), base=str(trees["base"]),
                    load=os.getloadavg()[0], cpus=os.cpu_count())
        args.json.write_text(json.dumps(dict(meta=meta, rows=out), indent=1))


if __name__ == "__main__":
    main()
