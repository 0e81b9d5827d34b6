"""The circuit metrics of one policy against the per-episode optimum (docs/circuit_metrics.md).

* G_c = |J*_c - J| / |J*_c|                       energy overspent (``gap_c``);
* NS_c = (J_ac - J) / (J_ac - J*_c)               0: the adaptive cruise, 1: the optimum
  (``ns_c``), J_ac the adaptive cruise baseline driven in the same episode; only where the
  headroom (J_ac - J*_c) / J*_c >= ``MIN_HEADROOM`` (2 %), else nan;
* ``summarize``: mean, IQM and their 95 % bootstrap CIs over the finite values (a DNF is nan).
"""

from __future__ import annotations

import math

import numpy as np

from agents.evaluation.scores import bootstrap_ci, iqm

MIN_HEADROOM = 0.02                      # NS_c only where (J_ac - J*_c) / J*_c >= this


def gap_c(J, J_star):
    """G_c = |J*_c - J| / |J*_c| (nan where J is nan: a DNF)."""
    J, Js = np.asarray(J, float), np.asarray(J_star, float)
    return np.abs(Js - J) / np.abs(Js)


def headroom(J_ac, J_star):
    """(J_ac - J*_c) / J*_c: what the adaptive cruise leaves to gain."""
    return (np.asarray(J_ac, float) - np.asarray(J_star, float)) / np.asarray(J_star, float)


def ns_c(J, J_ac, J_star, min_headroom=MIN_HEADROOM):
    """NS_c = (J_ac - J) / (J_ac - J*_c) where the headroom >= min_headroom, else nan (also nan
    where J or J_ac is nan: a DNF)."""
    J, Jac, Js = (np.asarray(a, float) for a in (J, J_ac, J_star))
    h = headroom(Jac, Js)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (Jac - J) / (Jac - Js)
    return np.where(np.isfinite(h) & (h >= min_headroom), out, np.nan)


def summarize(values, n_boot=2000, seed=0) -> dict:
    """mean, IQM and their 95 % bootstrap CIs over the finite values, and their count."""
    x = np.asarray(values, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"n": 0, "mean": math.nan, "mean_ci": (math.nan, math.nan), "iqm": math.nan,
                "iqm_ci": (math.nan, math.nan)}
    return {"n": int(len(x)), "mean": float(x.mean()),
            "mean_ci": bootstrap_ci(x, stat=np.mean, n_boot=n_boot, seed=seed),
            "iqm": iqm(x), "iqm_ci": bootstrap_ci(x, n_boot=n_boot, seed=seed)}
