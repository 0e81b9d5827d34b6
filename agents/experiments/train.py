"""After a training: the trained run against the baselines and the optimum, in one table.

The command (``python train.py`` = ``python -m agents train``, agents/cli/train.py) trains with
``agents.rl.experiment.train`` and then calls ``compare``; the rivals are ``comparison_specs``.
"""

from __future__ import annotations

from pathlib import Path

from agents.drivers.tuned import is_circuit
from agents.evaluation.scores import evaluate_specs, save_results
from agents.registry import optimum_available, run_env_config


def comparison_specs(fmt: str, params=None) -> list[str]:
    """The rivals of a trained run: on a circuit the constant voltage, the adaptive cruise
    (NS_c's 0) and the best baseline; on the straight idle, full voltage (Sprint) or the best
    constant voltage, the best baseline; the optimum where one is cached for the car."""
    if is_circuit(fmt):
        specs = ["constant", "adaptive_cruise", "strong"]
    else:
        specs = ["idle"] + (["full", "strong"] if fmt == "Sprint" else ["constant", "strong"])
    if optimum_available(fmt, params):
        specs.append("optimal")
    return specs


def compare(run, fmt: str, params=None) -> dict:
    """The run and its rivals on the env config it was trained on (its car replaced by
    ``params`` if given); results saved into <run>/eval (evaluation.scores.save_results)."""
    run = Path(run)
    cfg = {k: v for k, v in run_env_config(run).items() if k != "car"}
    res = evaluate_specs(comparison_specs(fmt, params) + [str(run)], fmt, cfg, params=params)
    save_results(res, run / "eval")
    return res
