"""The README's RL results: train every (algorithm, format, seed), then one table per format.

    python -m agents.matrix                            # PPO, SAC, ARS; 4 formats; seeds 0-2
    python -m agents.matrix --algos ppo --formats Sprint --seeds 0 1 2 --jobs 2
    python -m agents.matrix --table-only                     # re-evaluate existing runs

Runs go to ``<out>/seed<k>/<algo>/<Format>-v1_1/`` (YAML budgets of agents/hyperparams), at
most ``--jobs`` trainings at once. Interrupted: run the same command again -- finished runs
are kept, unfinished ones continue from their last checkpoint (``train.py --resume``).
Tables: ``<out>/results.md`` (baselines, the optimum, and per algorithm the IQM [95 %
bootstrap CI] over seeds of the best models), wall time per run from ``train_time.txt``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")


def run_folder(out, seed, algo, fmt) -> Path:
    return Path(out) / f"seed{seed}" / algo / f"{fmt}-v1_1"


def _finished(run: Path, fmt: str) -> bool:
    return (run / f"{fmt}-v2.zip").exists()


def _command(out, seed, algo, fmt, extra):
    cmd = [sys.executable, str(ROOT / "train.py"), "--algo", algo, "--format", fmt,
           "--seed", str(seed), "--out", str(Path(out) / f"seed{seed}"), "--no-eval"]
    run = run_folder(out, seed, algo, fmt)
    if run.exists():
        from .sb3_factory import latest_checkpoint

        if latest_checkpoint(run) is None:     # died before its first checkpoint: restart
            import shutil

            shutil.rmtree(run)
        else:
            cmd.append("--resume")
    return cmd + list(extra)


def train_all(out, algos, formats, seeds, jobs=2, extra=()):
    """Train the missing runs, ``jobs`` at a time; returns {(algo, fmt, seed): returncode}."""
    todo = [(a, f, s) for f in formats for a in algos for s in seeds
            if not _finished(run_folder(out, s, a, f), f)]
    running, codes = {}, {}
    Path(out).mkdir(parents=True, exist_ok=True)
    while todo or running:
        while todo and len(running) < jobs:
            key = todo.pop(0)
            log = open(Path(out) / f"train_{key[0]}_{key[1]}_seed{key[2]}.log", "a")
            cmd = _command(out, key[2], key[0], key[1], extra)
            print(time.strftime("%H:%M:%S"), " ".join(cmd[1:]), flush=True)
            running[key] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log)
        time.sleep(2.0)
        for key, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                codes[key] = proc.returncode
                del running[key]
                print(time.strftime("%H:%M:%S"), key, "exit", proc.returncode, flush=True)
    return codes


def _train_stats(runs, fmt):
    """(steps, mean wall s per run) from the runs' train_time.txt (last line: total steps)."""
    steps, walls = [], []
    for r in runs:
        p = Path(r) / "train_time.txt"
        if p.exists():
            lines = [ln.split() for ln in p.read_text().split("\n") if ln.strip()]
            steps.append(int(lines[-1][0]))
            walls.append(sum(float(ln[1]) for ln in lines))
    return (max(steps) if steps else 0), (float(np.mean(walls)) if walls else float("nan"))


def tables(out, algos, formats, seeds) -> str:
    from .evaluation import evaluate_specs, format_table, optimum_available

    parts = []
    for fmt in formats:
        specs = ["full", "constant", "strong"]
        if optimum_available(fmt):
            specs.append("optimal")
        notes, labels = [], {}
        for a in algos:
            runs = [run_folder(out, s, a, fmt) for s in seeds]
            runs = [r for r in runs if (r / "config.yml").exists()]
            if runs:
                spec = str(Path(out) / "seed*" / a / f"{fmt}-v1_1")
                specs.append(spec)
                labels[spec] = f"{a.upper()} residual, {len(runs)} seed{'s' * (len(runs) > 1)}"
                steps, wall = _train_stats(runs, fmt)
                notes.append(f"{a.upper()}: {len(runs)} seeds, {steps:.0f} steps each, "
                             f"{wall / 60:.1f} min training wall time per run")
        res = evaluate_specs(specs, fmt, {}, record=False)
        for row in res["rows"]:
            row["policy"] = labels.get(row["policy"], row["policy"])
        parts.append(f"### {fmt}\n\n{format_table(res)}\n\n" + "; ".join(notes) + "\n")
    return "\n".join(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m agents.matrix", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--algos", nargs="+", default=["ppo", "sac", "ars"])
    ap.add_argument("--formats", nargs="+", default=list(FORMATS), choices=FORMATS)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once (2 cores: 2)")
    ap.add_argument("--out", default="logs/matrix")
    ap.add_argument("--table-only", action="store_true", help="evaluate existing runs only")
    a = ap.parse_args(argv)
    if not a.table_only:
        codes = train_all(a.out, a.algos, a.formats, a.seeds, a.jobs)
        bad = {k: c for k, c in codes.items() if c != 0}
        if bad:
            print(f"failed trainings (see their logs in {a.out}): {bad}", file=sys.stderr)
    text = tables(a.out, a.algos, a.formats, a.seeds)
    (Path(a.out) / "results.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
