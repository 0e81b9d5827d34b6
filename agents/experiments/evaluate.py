"""Policies on a race format: one table, plots, CSV and a JSON summary (``evaluate_policies``).

The command is ``python evaluate.py`` = ``python -m agents evaluate`` (agents/cli/evaluate.py).
"""

from __future__ import annotations

from pathlib import Path

from agents.evaluation.scores import evaluate_specs, save_results
from agents.registry import expand_spec, is_run_spec, run_env_config, run_format
from agents.rl.experiment import format_of


def evaluate_policies(specs, fmt=None, *, episodes=None, seed=0, randomize=False, params=None,
                      which="best", plot=True, out=None) -> tuple[dict, dict]:
    """Every policy spec (baseline name, ``optimal``, run folder or a glob of them) on a
    format; returns (results of ``evaluation.scores.evaluate_specs``, the files written into
    ``out``, default eval/<format>).

    fmt: a format or env id; default the first run folder's format, else Sprint. The env
    config is the first run folder's (what it was trained on, without its randomisation; its
    car replaced by ``params`` if given). episodes: default 1, or 20 with ``randomize``.
    """
    runs = [m for s in specs if is_run_spec(s) for m in expand_spec(s)]
    first_run = runs[0] if runs and Path(runs[0]).is_dir() else None
    config = {}
    if first_run is not None:
        # evaluate on what the (first) run was trained on, unless told otherwise
        config = {k: v for k, v in run_env_config(first_run).items()
                  if k not in ("randomize", "randomize_ranges")}
        if params is not None:
            config.pop("car", None)
    if fmt is not None:
        fmt = format_of(fmt)
    else:
        fmt = run_format(first_run) if first_run is not None else "Sprint"
    n = episodes or (20 if randomize else 1)
    if randomize:
        config["randomize"] = True
    res = evaluate_specs(list(specs), fmt, config, n_episodes=n, seed=seed, params=params,
                         which=which, record=plot)
    files = save_results(res, Path(out or f"eval/{fmt}"), plot=plot)
    return res, files
