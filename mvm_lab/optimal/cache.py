"""The cached optima (mvm_lab/cache/optimal_<format>.json): paths, loading, the docs table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mvm_env import CarParams

from ..casadi_model import params_hash
from .spec import FORMATS, RaceSpec

CACHE_DIR = Path(__file__).resolve().parents[1] / "cache"


def cache_path(fmt) -> Path:
    return CACHE_DIR / f"optimal_{fmt}.json"


def load_optimum(fmt, params: CarParams | None = None) -> dict:
    """The cached optimum of a format for this car; raises if missing or for another car."""
    name = fmt.name if isinstance(fmt, RaceSpec) else fmt
    if name not in FORMATS and not isinstance(fmt, RaceSpec):
        raise ValueError(f"format = {fmt!r}: must be one of {FORMATS}")
    path = cache_path(name)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no cached optimum for format {name!r}; run "
                                f"`python -m mvm_lab.optimal --format {name}`")
    res = json.loads(path.read_text())
    h = params_hash(params)
    if res.get("params_hash") != h:
        raise ValueError(f"{path}: cached for car parameters {res.get('params_hash')[:12]}, "
                         f"asked for {h[:12]}; call mvm_lab.optimal.solve({name!r}, params)")
    return res


def baseline_schedule(fmt, params: CarParams | None = None):
    """(V, M_brake) per control period of the format's strong tuned baseline (a warm start)."""
    from ..baselines import get_baseline
    from ..rollout import rollout

    cfg = {"format": fmt} if params is None else {"format": fmt, "car": params}
    pol = get_baseline("strong", fmt, params, tune_missing=False)
    tr = rollout(pol, cfg, seeds=[0], record=True)["trace"][0]
    return np.asarray(tr["V"][1:]), np.asarray(tr["M_brake"][1:])


def cache_table(formats=FORMATS) -> str:
    """Markdown table of the cached optima (J*, full voltage, solver, checks)."""
    unit = {"Sprint": ("s", 1.0), "TimeTrial": ("m", 1.0), "EnergyBudget": ("m", 1.0),
            "Eco": ("Wh", 1 / 3600.0)}
    rows = ["| format | J* (env replay) | full voltage | gain | NLP status, iterations, wall "
            "(total) | start | integrator dt/2 | control grid 0.05 s |",
            "|---|---|---|---|---|---|---|---|"]
    for fmt in formats:
        path = cache_path(fmt)
        if not path.exists():
            rows.append(f"| {fmt} | (no cache: python -m mvm_lab.optimal --format {fmt}) |"
                        + " |" * 6)
            continue
        d = json.loads(path.read_text())
        u, k = unit[fmt]
        s = d["solver"]
        fv = d["full_voltage"]
        fv_J = fv["energy_Wh"] * 3600.0 if fmt == "Eco" else fv["objective"]
        ck = s.get("checks", {})
        dt_half = ck.get("integrator_dt_half", {}).get("rel_change")
        grid = ck.get("control_grid_half", {}).get("rel_change")
        gain = d.get("improvement_vs_full_voltage")
        rows.append(
            f"| {fmt} | {d['J_star'] * k:.6f} {u} | {fv_J * k:.6f} {u} | "
            f"{'—' if gain is None else f'{100 * gain:.3f} %'} | {s['status']}, "
            f"{s['iterations']}, {s['wall_time']:.0f} s ({s.get('total_wall_time', 0):.0f} s) | "
            f"{s.get('start', '')} | {'—' if dt_half is None else f'{dt_half:.1e}'} | "
            f"{'not run' if grid is None else f'{grid:.2e}'} |")
    return "\n".join(rows)
