"""PPO with RL Baselines3 Zoo's defaults on every race format: when does it finish?

    python benchmarks/zoo_default_ppo.py                       # 4 formats, 2 trainings at a time
    python benchmarks/zoo_default_ppo.py --formats Sprint Eco --jobs 1
    python benchmarks/zoo_default_ppo.py --no-stop --formats Eco   # all 10^6 steps: the curve
    python benchmarks/zoo_default_ppo.py --table-only          # the table from the last runs

Each format is one ``python -m rl_zoo3.train --algo ppo`` run on a file that sets only
n_envs, n_timesteps, normalize and gamma (every other PPO setting is SB3's default, as the
Zoo leaves it), plus the measuring callback ``agents.rl.zoo_callbacks.StopWhenFinished``: at step 0
and every ``--eval-freq`` steps, ``--episodes`` deterministic races; training stops at the first
evaluation in which every race finished, else at ``--max-steps``.

gamma = 1 - 1/N, N the race's time limit in control steps (600, 600, 1200, 1440 at
control_dt 0.1 s): the Zoo's 0.99 would discount Eco's finish bonus by 0.99^1440 ~ 5e-7,
to nothing. Files: ``<out>/<Format>.yml``, ``.log`` (the Zoo's output), ``.jsonl`` (one
line per evaluation), the Zoo's run folders under ``<out>/logs``; the table ``<out>/table.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")


def race_steps(fmt: str) -> int:
    from mvm_env.fleet import resolve_config

    return int(round(resolve_config(None, fmt).task.n_limit))


def hyperparams(fmt: str, args, log: Path) -> dict:
    return {f"mvm_env/{fmt}-v3": {
        "n_envs": args.n_envs,
        "n_timesteps": float(args.max_steps),
        "policy": "MlpPolicy",
        "normalize": True,
        "gamma": round(1.0 - 1.0 / race_steps(fmt), 6),
        "callback": [{"agents.rl.zoo_callbacks.StopWhenFinished": {
            "eval_freq": int(args.eval_freq), "n_episodes": args.episodes, "log": str(log),
            "at_start": True, "stop": not args.no_stop}}],
    }}


def start(fmt: str, args) -> tuple[subprocess.Popen, object]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    conf, evals = out / f"{fmt}.yml", out / f"{fmt}.jsonl"
    evals.unlink(missing_ok=True)
    conf.write_text(yaml.safe_dump(hyperparams(fmt, args, evals.resolve()), sort_keys=False))
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", f"mvm_env/{fmt}-v3",
           "--gym-packages", "mvm_env", "-conf", str(conf), "-f", str(out / "logs"),
           "--eval-freq", "-1", "--seed", str(args.seed), "--num-threads", "1"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    log = open(out / f"{fmt}.log", "w")
    print(time.strftime("%H:%M:%S"), " ".join(cmd[1:]), flush=True)
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log


def table(args) -> str:
    out = Path(args.out)
    walls = json.loads((out / "wall.json").read_text()) if (out / "wall.json").exists() else {}
    rows = ["| format | gamma | untrained: finished, return | first evaluation with every "
            "race finished [steps] | return there | race there | evaluations | wall [s] |",
            "|---|---:|---|---:|---:|---|---:|---:|"]
    for fmt in args.formats:
        path = out / f"{fmt}.jsonl"
        evals = [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []
        start = (f"{evals[0]['finished']}/{evals[0]['episodes']}, {evals[0]['return']:.5f}"
                 if evals and evals[0]["timesteps"] == 0 else "-")
        evals = [e for e in evals if e["timesteps"] > 0]
        done = [e for e in evals if e["finished"] == e["episodes"]]
        gamma = 1.0 - 1.0 / race_steps(fmt)
        wall = f"{walls[fmt]:.0f}" if fmt in walls else "-"
        if done:
            e = done[0]
            r = e["race"]
            race = f"t {r['time']:.2f} s, {r['distance']:.1f} m, {r['energy_Wh']:.3f} Wh"
            rows.append(f"| {fmt} | {gamma:.5f} | {start} | {e['timesteps']} | "
                        f"{e['return']:.5f} | {race} | {len(evals)} | {wall} |")
        else:
            last = (f"not by {evals[-1]['timesteps']} ({evals[-1]['finished']}/"
                    f"{evals[-1]['episodes']} at the last)" if evals else "no evaluation")
            ret = f"{evals[-1]['return']:.5f}" if evals else "-"
            rows.append(f"| {fmt} | {gamma:.5f} | {start} | {last} | {ret} | - | "
                        f"{len(evals)} | {wall} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--formats", nargs="+", default=list(FORMATS), choices=FORMATS)
    ap.add_argument("--max-steps", type=float, default=1e6)
    ap.add_argument("--eval-freq", type=float, default=5e4)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--n-envs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once")
    ap.add_argument("--out", default=str(ROOT / "out" / "zoo_default_ppo"))
    ap.add_argument("--no-stop", action="store_true",
                    help="train all --max-steps (the table still names the first finish)")
    ap.add_argument("--table-only", action="store_true")
    args = ap.parse_args(argv)
    if not args.table_only:
        todo, running, walls = list(args.formats), {}, {}
        while todo or running:
            while todo and len(running) < args.jobs:
                fmt = todo.pop(0)
                running[fmt] = (*start(fmt, args), time.perf_counter())
            time.sleep(5.0)
            for fmt, (proc, log, t0) in list(running.items()):
                if proc.poll() is not None:
                    log.close()
                    walls[fmt] = time.perf_counter() - t0
                    print(time.strftime("%H:%M:%S"), fmt, "exit", proc.returncode, flush=True)
                    del running[fmt]
        wall_file = Path(args.out) / "wall.json"
        old = json.loads(wall_file.read_text()) if wall_file.exists() else {}
        wall_file.write_text(json.dumps({**old, **walls}))
    text = table(args)
    (Path(args.out) / "table.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
