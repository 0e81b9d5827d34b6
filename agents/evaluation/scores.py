"""Score policies on a format: returns, race results, J/J*, NS, IQM (rollouts: rollout.py).

Scores (race-format returns G, higher is better):
* J/J*  = G / G*, G* the replayed reference optimum (agents.optimal);
* NS    = (G - G_const) / (G* - G_const), G_const the best constant voltage: 0 is "no better
  than holding one voltage", 1 is the optimum.
* IQM: the interquartile mean (the mean of the middle 50 %) with a percentile-bootstrap CI
  over seeds (rliable's estimator, written with numpy to avoid the dependency).
"""

from __future__ import annotations

import math

import numpy as np

from agents.baselines import get_baseline
from agents.cache import json_default
from agents.drivers.rollout import rollout
from agents.registry import expand_spec, optimum_policy, resolve_policy
from mvm_env.env import car_params


# --- statistics -----------------------------------------------------------------------------
def iqm(x) -> float:
    """Interquartile mean: mean of the values between the 25th and 75th percentile."""
    x = np.sort(np.asarray(x, dtype=np.float64).ravel())
    n = len(x)
    if n == 0:
        return math.nan
    if n < 4:
        return float(x.mean())
    # rliable / scipy.stats.trim_mean(x, 0.25): drop floor(n/4) from each end
    k = int(n * 0.25)
    return float(x[k:n - k].mean())


def bootstrap_ci(x, stat=iqm, n_boot: int = 2000, alpha: float = 0.05, seed: int = 0):
    """Percentile-bootstrap (1 - alpha) confidence interval of stat(x) (resampling runs)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if len(x) == 0:
        return (math.nan, math.nan)
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(n_boot, len(x)))
    stats = np.array([stat(x[i]) for i in idx])
    return (float(np.quantile(stats, alpha / 2)), float(np.quantile(stats, 1 - alpha / 2)))


def normalized_score(J, J_const, J_star):
    """NS = (J - J_const) / (J* - J_const); nan when the optimum does not beat J_const."""
    denom = J_star - J_const
    if not np.isfinite(denom) or abs(denom) < 1e-12:
        return np.full_like(np.asarray(J, dtype=float), np.nan)
    return (np.asarray(J, dtype=float) - J_const) / denom


def _first(v):
    return v.item() if hasattr(v, "item") else v


def reference_scores(fmt: str, config: dict, seeds, params=None) -> dict:
    """J* (optimum replayed in the env, nan if not cached) and J_const (best constant)."""
    out = {"J_star": math.nan, "J_const": math.nan, "optimum_note": ""}
    if not config.get("randomize"):
        try:
            r = rollout(optimum_policy(fmt, config, params), config, seeds=[seeds[0]])
            out["J_star"] = float(r["return"][0])
        except (FileNotFoundError, ValueError, KeyError, ImportError) as e:
            out["optimum_note"] = str(e)
    else:
        out["optimum_note"] = "randomised cars: no per-car optimum"
    r = rollout(get_baseline("constant", fmt, params, config), config, seeds=seeds)
    out["J_const"] = float(np.mean(r["return"]))
    return out


def evaluate_specs(specs, fmt: str, config: dict | None = None, n_episodes: int = 1,
                   seed: int = 0, params=None, which: str = "best", record: bool = True,
                   n_boot: int = 2000) -> dict:
    """Evaluate policy specs on one format; returns {"rows": [...], "episodes": [...], ...}.

    A spec that expands to several run folders (a glob) is one row: its members' mean
    returns are the samples of the IQM and its bootstrap CI ("over seeds"); a single policy's
    samples are its episodes.
    """
    config = dict(config or {}, format=fmt)
    if params is None and config.get("car") is not None:
        params = car_params(config["car"])
    if params is not None:
        config["car"] = params
    seeds = list(range(seed, seed + n_episodes))
    # resolve every policy first: a bad spec fails before any simulation
    resolved = [(spec, [(m, resolve_policy(m, fmt, config, params, which=which))
                        for m in expand_spec(spec)]) for spec in specs]
    ref = reference_scores(fmt, config, seeds, params)
    rows, episodes, traces = [], [], {}
    for spec, members in resolved:
        per_member, races, rets, name = [], [], [], None
        for m, pol in members:
            r = rollout(pol, config, seeds=seeds, record=record)
            glob = isinstance(spec, tuple) or any(ch in spec for ch in "*?[")   # a group
            name = name or (spec if len(members) > 1 or glob else pol.name)
            per_member.append(float(np.mean(r["return"])))
            rets.append(r["return"])
            races.append(r["race"])
            for j, s in enumerate(seeds):
                episodes.append({"policy": name, "member": str(m), "seed": s,
                                 "return": float(r["return"][j]),
                                 **{k: _first(v[j]) for k, v in r["race"].items()}})
            if record and name not in traces:
                traces[name] = r["trace"][0]
        allret = np.concatenate(rets)
        race = {k: np.concatenate([rc[k] for rc in races]) for k in races[0]}
        samples = np.array(per_member) if len(members) > 1 else allret
        J = float(np.mean(allret))
        fin = race["finished"].astype(bool)
        row = {
            "policy": name, "members": len(members), "episodes": len(allret), "return": J,
            "return_std": float(np.std(allret)), "iqm": iqm(samples),
            "iqm_ci": bootstrap_ci(samples, n_boot=n_boot, seed=seed),
            "time": float(np.mean(race["time"][fin])) if fin.any() else math.nan,
            "distance": float(np.mean(race["distance"])),
            "energy_Wh": float(np.mean(race["energy_Wh"])),
            "m_per_Wh": float(np.mean(race["distance"] / np.maximum(race["energy_Wh"], 1e-12))),
            "finished_pct": 100.0 * float(np.mean(fin)),
            "J_over_Jstar": J / ref["J_star"] if np.isfinite(ref["J_star"]) else math.nan,
            "NS": float(normalized_score(J, ref["J_const"], ref["J_star"])),
        }
        rows.append(row)
    return {"format": fmt, "seeds": seeds, "randomize": bool(config.get("randomize")),
            "reference": ref, "rows": rows, "episodes": episodes, "traces": traces}


COLUMNS = (("policy", "policy", "{}"), ("return", "return", "{:.5f}"),
           ("iqm", "IQM [95% CI]", None), ("time", "time s", "{:.3f}"),
           ("distance", "dist m", "{:.2f}"), ("energy_Wh", "energy Wh", "{:.3f}"),
           ("m_per_Wh", "m/Wh", "{:.2f}"), ("finished_pct", "fin %", "{:.0f}"),
           ("J_over_Jstar", "J/J*", "{:.4f}"), ("NS", "NS", "{:.3f}"))


def format_table(result: dict, markdown: bool = True) -> str:
    """The comparison table (markdown)."""
    head = [c[1] for c in COLUMNS]
    lines = []
    for r in result["rows"]:
        cells = []
        for key, _, fmt in COLUMNS:
            if key == "iqm":
                lo, hi = r["iqm_ci"]
                cells.append(f"{r['iqm']:.5f} [{lo:.5f}, {hi:.5f}]")
            elif isinstance(r[key], float) and not np.isfinite(r[key]):
                cells.append("-")
            else:
                cells.append(fmt.format(r[key]))
        lines.append(cells)
    ref = result["reference"]
    title = (f"{result['format']}: {len(result['seeds'])} episode(s) per policy"
             f"{' on randomised cars' if result['randomize'] else ''}; "
             f"J* = {ref['J_star']:.5f}, J_const = {ref['J_const']:.5f}")
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    fmt_row = ("| " + " | ".join("{:<%d}" % w for w in widths) + " |") if markdown else \
        "  ".join("{:<%d}" % w for w in widths)
    out = [title, "", fmt_row.format(*head)]
    if markdown:
        out.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    out += [fmt_row.format(*c) for c in lines]
    if ref.get("optimum_note"):
        out.append(f"\n(J*: {ref['optimum_note']})")
    return "\n".join(out)


def save_results(result: dict, out_dir, plot: bool = True) -> dict:
    """table.md, episodes.csv, summary.json and (with matplotlib) the trace plots."""
    import csv
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"table": out / "table.md", "csv": out / "episodes.csv",
             "summary": out / "summary.json"}
    files["table"].write_text(format_table(result) + "\n")
    with open(files["csv"], "w", newline="") as fh:
        keys = list(result["episodes"][0].keys()) if result["episodes"] else ["policy"]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(result["episodes"])
    summary = {k: v for k, v in result.items() if k not in ("traces", "episodes")}
    files["summary"].write_text(json.dumps(summary, indent=1, default=json_default))
    if plot and result.get("traces"):
        files.update(plot_traces(result["traces"], out, result["format"]))
    return files


def plot_traces(traces: dict, out_dir, title: str = "") -> dict:
    """v, I, V, brake torque and rear slip over time and over distance, policies overlaid."""
    from pathlib import Path

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError('plots need matplotlib: pip install -e ".[plot]"') from None
    panels = (("v", "v [m/s]"), ("I", "I [A]"), ("V", "V [V]"), ("M_brake", "M_brake [N m]"),
              ("slip_b", "slip_b [-]"))
    files = {}
    for xkey, xlabel, fname in (("t", "t [s]", "traces_time.png"),
                                ("x", "x [m]", "traces_distance.png")):
        fig, axes = plt.subplots(len(panels), 1, figsize=(8, 10), sharex=True)
        for name, tr in traces.items():
            for ax, (key, _) in zip(axes, panels):
                ax.plot(tr[xkey], tr[key], label=name, lw=1.2, drawstyle="steps-post"
                        if key in ("V", "M_brake") else "default")
        moved = [tr[xkey][-1] for tr in traces.values() if tr["x"][-1] > 0]
        for ax, (_, label) in zip(axes, panels):
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if moved:   # a car that never moves (idle) would stretch the axis to the limit
                ax.set_xlim(0, max(moved))
        axes[0].legend(fontsize=8, loc="best")
        axes[0].set_title(title)
        axes[-1].set_xlabel(xlabel)
        fig.tight_layout()
        path = Path(out_dir) / fname
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files[fname.split(".")[0]] = path
    return files
