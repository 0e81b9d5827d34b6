"""What the first make + reset + step costs in a fresh interpreter, from an empty numba cache,
beside the same command warm.

    .venv/bin/python benchmarks/first_use.py                     # ~5 min on 2 cores
    .venv/bin/python benchmarks/first_use.py --ids mvm_env/Eco-v3 --json out.json
    .venv/bin/python benchmarks/first_use.py --base ../other-checkout    # both, side by side

Each id gets its own copy of ``mvm_env`` without any compiled cache (first on PYTHONPATH, with
NUMBA_CACHE_DIR pointing into an empty folder too), then runs the command cold and twice warm,
each time in a new interpreter. Phases: import, make + reset, the first step, in all (wall), and
the CPU time of the whole interpreter.
"""

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, os, sys, time
t0 = time.perf_counter()
import gymnasium as gym
import mvm_env
assert os.path.dirname(mvm_env.__file__).startswith(sys.argv[2]), mvm_env.__file__
t1 = time.perf_counter()
e = gym.make(sys.argv[1])
e.reset(seed=0)
t2 = time.perf_counter()
e.step(e.action_space.sample())
t3 = time.perf_counter()
print(json.dumps(dict(import_s=t1 - t0, make_reset_s=t2 - t1, step_s=t3 - t2, total_s=t3 - t0,
                      cpu_s=time.process_time())))
"""


def run_probe(env_id: str, root: Path, cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    # cwd: the copy's folder, since python -c puts the working folder first on sys.path
    out = subprocess.run([sys.executable, "-c", PROBE, env_id, str(root)], env=env,
                         capture_output=True, text=True, cwd=str(root))
    if out.returncode != 0:
        raise RuntimeError(f"{env_id}: the probe failed:\n{out.stderr}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["wall_s"] = time.perf_counter() - t0
    r["notice"] = [line for line in out.stderr.splitlines() if line.startswith("mvm_env:")]
    return r


def measure(env_id: str, warm_runs: int, tree: Path = ROOT) -> dict:
    with tempfile.TemporaryDirectory(prefix="mvm_first_use_") as tmp:
        root = Path(tmp) / "src"
        shutil.copytree(tree / "mvm_env", root / "mvm_env",
                        ignore=shutil.ignore_patterns("__pycache__"))
        cache = Path(tmp) / "numba_cache"
        cold = run_probe(env_id, root, cache)
        warm = [run_probe(env_id, root, cache) for _ in range(warm_runs)]
    return dict(id=env_id, tree=str(tree), cold=cold, warm=warm)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ids", nargs="+", default=["mvm_env/Eco-v3", "mvm_env/SilesiaLap-v3"])
    ap.add_argument("--warm-runs", type=int, default=2)
    ap.add_argument("--base", type=Path, default=None,
                    help="another checkout, measured right after this one for each id")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    trees = [("this", ROOT)] + ([("base", args.base.resolve())] if args.base else [])
    rows = [dict(measure(env_id, args.warm_runs, tree), name=name)
            for env_id in args.ids for name, tree in trees]
    for r in rows:
        for label, runs in (("empty cache", [r["cold"]]), ("warm", r["warm"])):
            for q in runs:
                print(f"{r['name']:4s} {r['id']:24s} {label:11s} import {q['import_s']:4.1f} s"
                      f"  make+reset {q['make_reset_s']:4.1f} s  first step {q['step_s']:6.1f} s"
                      f"  in all {q['total_s']:6.1f} s  CPU {q['cpu_s']:6.1f} s", flush=True)
        for line in r["cold"]["notice"]:
            print("   printed:", line)
    if args.json:
        meta = dict(date=time.strftime("%Y-%m-%d"), machine=platform.platform(),
                    cpus=os.cpu_count(), load=os.getloadavg()[0])
        args.json.write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))


if __name__ == "__main__":
    main()
