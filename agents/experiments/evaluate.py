"""Policies on a race format: one table, plots, CSV and a JSON summary (``evaluate_policies``).

The command is ``python evaluate.py`` = ``python -m agents evaluate`` (agents/cli/evaluate.py).
"""

from __future__ import annotations

import json
from pathlib import Path

from agents.cache import json_default
from agents.evaluation.heldout import evaluate as heldout_evaluate
from agents.evaluation.heldout import table as heldout_table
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


def judge_on_circuit(specs, fmt, seeds, *, params=None, json_path=None, out=None,
                     log=print) -> dict:
    """Policies on a circuit format's randomised days (one per condition seed), each judged
    against that day's own optimum J*_c (docs/circuit_metrics.md): one row per episode (seed,
    finished, J, J*_c, signed overspend (J - J*_c) / J*_c, G_c, NS_c) and one summary per
    policy (finish rate, mean overspend, G_c and NS_c with IQM and 95 % CI). Optima of seeds
    not yet cached are solved and cached, each with its time printed."""
    fmt = format_of(fmt)
    res = heldout_evaluate(fmt, seeds, list(specs), rivals=(), params=params,
                           solve_missing=True, log=log)
    names = [r["policy"] for r in res["rows"]]
    rows = []
    for ep in res["episodes"]:
        for name in names:
            e, J_star = ep[name], ep["J_star_Wh"]
            rows.append({"seed": ep["seed"], "policy": name, "finished": e["finished"],
                         "dnf_reason": e["dnf_reason"], "J_Wh": e["J_Wh"],
                         "J_star_Wh": J_star, "overspend": (e["J_Wh"] - J_star) / J_star,
                         "G_c": e["G_c"], "NS_c": e["NS_c"]})
    summary = [{"policy": r["policy"], "episodes": r["episodes"],
                "finish_rate": r["finish_rate"], "overspend": r["overspend"], "G_c": r["G_c"],
                "NS_c": r["NS_c"], "dnf_reasons": r["dnf_reasons"]} for r in res["rows"]]
    result = {"format": fmt, "seeds": list(seeds), "car": "freewheel" if res["freewheel"] or (
        params is not None and params.powertrain.freewheel) else "default",
        "reference": res["reference"], "episodes": rows, "summary": summary,
        "seconds": res["seconds"]}
    log(heldout_table(res))
    if json_path is not None:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(result, indent=1, default=json_default))
        log(f"\n{len(rows)} episode rows and {len(summary)} summaries: {json_path}")
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "eval.json").write_text(json.dumps(res, indent=1, default=json_default))
        (Path(out) / "table.md").write_text(heldout_table(res) + "\n")
    return result
