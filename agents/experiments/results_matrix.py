"""The RL results of docs/experiments/straight_formats.md: train every (algorithm, format,
seed); a table per format.

    python -m agents matrix                            # PPO, SAC, ARS; 4 formats; seeds 0-2
    python -m agents matrix --algos ppo --formats Sprint --seeds 0 1 2 --jobs 2
    python -m agents matrix --algos ars --formats SilesiaLap SilesiaStop   # circuits too
    python -m agents matrix --table-only               # re-evaluate existing runs
    python -m agents sweep --matrix --workers 2        # the same trainings on a local Ray
    python -m agents sweep --matrix --address auto     # ... or on a Ray cluster (docs/agents.md)

The matrix command trains with a pool of ``--jobs`` train subprocesses (``train_all``) on
the local machine. ``python -m agents sweep --matrix`` runs the same trainings as Ray Tune trials,
locally or on a cluster, into the same folders, and writes the same tables (the sweep imports
this module, never the reverse). Runs go to
``<out>/seed<k>/<algo>/mvm_env-<Format>-v3_1/`` (YAML budgets of agents/hyperparams).
Interrupted: run the same command again -- finished runs are kept, unfinished ones continue
from their last checkpoint (``train.py --resume``).
Tables: ``<out>/results.md`` (baselines, the optimum, and per algorithm the IQM [95 %
bootstrap CI] over seeds of the best models), wall time per run from ``train_time.txt``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from agents.drivers.tuned import CIRCUIT_FORMATS, STRAIGHT_FORMATS
from agents.evaluation.scores import evaluate_specs, format_table
from agents.registry import optimum_available
from agents.rl.experiment import env_folder_name, latest_checkpoint

FORMATS = STRAIGHT_FORMATS
#: every format --formats accepts: the straight ones (the default) and the circuits
ALL_FORMATS = FORMATS + CIRCUIT_FORMATS
#: the checkout: the trainings run ``python -m agents train`` from any folder (not installed)
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _env_name(fmt) -> str:
    return env_folder_name(fmt)


def run_folder(out, seed, algo, fmt) -> Path:
    return Path(out) / f"seed{seed}" / algo / f"{_env_name(fmt)}_1"


def _finished(run: Path, fmt: str) -> bool:
    return (run / f"{_env_name(fmt)}.zip").exists()


def _command(out, seed, algo, fmt, extra):
    cmd = [sys.executable, "-m", "agents", "train", "--algo", algo, "--format", fmt,
           "--seed", str(seed), "--out", str(Path(out) / f"seed{seed}"), "--no-eval"]
    run = run_folder(out, seed, algo, fmt)
    if run.exists():
        if latest_checkpoint(run) is None:     # died before its first checkpoint: restart
            import shutil

            shutil.rmtree(run)
        else:
            cmd.append("--resume")
    return cmd + list(extra)


def child_env() -> dict:
    """This process's environment with the checkout first on PYTHONPATH."""
    path = os.pathsep.join(p for p in (str(PROJECT_ROOT), os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, PYTHONPATH=path)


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
            running[key] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                             env=child_env()), log)
        time.sleep(2.0)
        for key, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                codes[key] = proc.returncode
                del running[key]
                print(time.strftime("%H:%M:%S"), key, "exit", proc.returncode, flush=True)
    return codes


def trained_runs(out, algo, fmt, seeds) -> list[Path]:
    """The seeds' run folders whose training finished (the Zoo layout keeps config.yml one
    folder down, in <env name>/; an unfinished run may hold an early best_model.zip)."""
    runs = [run_folder(out, s, algo, fmt) for s in seeds]
    return [r for r in runs if _finished(r, fmt)]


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
    parts = []
    for fmt in formats:
        # circuits: the adaptive cruise (NS_c's 0) instead of full voltage
        specs = ["constant", "adaptive_cruise", "strong"] if fmt in CIRCUIT_FORMATS else \
            ["full", "constant", "strong"]
        if optimum_available(fmt):
            specs.append("optimal")
        notes, labels = [], {}
        for a in algos:
            runs = trained_runs(out, a, fmt, seeds)
            if runs:
                spec = tuple(str(r) for r in runs)      # only these: not a half-trained seed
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
