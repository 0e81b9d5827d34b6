"""The cached optima (optimal_<format>.json, ``agents.cache``: the user cache directory, then
the shipped agents/data): paths, loading, saving, the docs table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from agents.cache import find, params_hash, read_dirs, write_dir, write_json
from agents.drivers.rollout import rollout
from agents.drivers.tuned import tuned_policy
from agents.optimal.spec import FORMATS, RaceSpec
from mvm_env import CarParams


def cache_path(fmt) -> Path:
    """The cached optimum of a format: the user cache's, else the shipped one; where a new one
    would go if there is neither."""
    name = f"optimal_{fmt}.json"
    return find(name) or write_dir() / name


def save_optimum(result: dict) -> Path:
    """Write a solved optimum (``solve``'s result) to the user cache directory."""
    return write_json(write_dir() / f"optimal_{result['format']}.json", result, indent=1)


def load_optimum(fmt, params: CarParams | None = None) -> dict:
    """The cached optimum of a format for this car; raises if missing or for another car."""
    name = fmt.name if isinstance(fmt, RaceSpec) else fmt
    if name not in FORMATS and not isinstance(fmt, RaceSpec):
        raise ValueError(f"format = {fmt!r}: must be one of {FORMATS}")
    path = cache_path(name)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no cached optimum for format {name!r}; run "
                                f"`python -m agents optimal --format {name}`")
    h = params_hash(params)
    # one car a file: a user's optimum for another car leaves the shipped one readable
    for d in read_dirs():
        p = d / path.name
        if p.is_file() and (res := json.loads(p.read_text())).get("params_hash") == h:
            return res
    res = json.loads(path.read_text())
    raise ValueError(f"{path}: cached for car parameters {res.get('params_hash')[:12]}, "
                     f"asked for {h[:12]}; call agents.optimal.solve({name!r}, params)")


def baseline_schedule(fmt, params: CarParams | None = None):
    """(V, M_brake) per control period of the format's strong tuned baseline (a warm start)."""
    cfg = {"format": fmt} if params is None else {"format": fmt, "car": params}
    pol = tuned_policy("strong", fmt, params, tune_missing=False)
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
            rows.append(f"| {fmt} | (no cache: python -m agents optimal --format {fmt}) |"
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
