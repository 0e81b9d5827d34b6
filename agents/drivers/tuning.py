"""Small-budget tuning of a few controller parameters on the simulator, candidates in batches.

Every candidate is one row of a vector env (``agents.drivers.rollout.rollout``), so a whole
population is simulated by one numba batch kernel call per control step:

* ``grid_refine`` (1-D): a grid, then a finer grid around the best point.
* ``de_tune`` (n-D): scipy's differential evolution with ``vectorized=True`` (the population
  is scored in one rollout), a warm start ``x0`` and a small budget, then a local
  Nelder-Mead-like polish by a second, shrunk DE round around the best point.

The score is the env return of the format (higher is better): the race's own ranking.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import differential_evolution

from agents.drivers.rollout import rollout


def batch_score(make_policy, X: np.ndarray, config: dict, seed: int = 0) -> np.ndarray:
    """Returns of the candidates X (S, D): make_policy(X) acts with row j's parameters."""
    X = np.atleast_2d(X)
    res = rollout(make_policy(X), config, seeds=[seed] * len(X))
    return res["return"]


def grid_refine(make_policy, lo: float, hi: float, config: dict, n1: int = 33, n2: int = 17):
    """Best scalar in [lo, hi]: grid of n1 points, then n2 points within one cell of the best."""
    g1 = np.linspace(lo, hi, n1)
    s1 = batch_score(make_policy, g1[:, None], config)
    j = int(np.argmax(s1))
    h = (hi - lo) / (n1 - 1)
    g2 = np.linspace(max(lo, g1[j] - h), min(hi, g1[j] + h), n2)
    s2 = batch_score(make_policy, g2[:, None], config)
    g, s = np.concatenate([g1, g2]), np.concatenate([s1, s2])
    k = int(np.argmax(s))
    return {"x": [float(g[k])], "score": float(s[k]), "evaluations": len(g)}


def de_tune(make_policy, bounds, config: dict, x0=None, popsize: int = 8, maxiter: int = 8,
            seed: int = 0, refine: bool = True):
    """Maximise the return over a box with vectorised DE (small budget), then refine locally."""
    bounds = [(float(a), float(b)) for a, b in bounds]
    n_eval = [0]

    def f(Xt):                  # scipy passes (D, S) when vectorized
        X = np.asarray(Xt).T
        n_eval[0] += len(X)
        return -batch_score(make_policy, X, config)

    r = differential_evolution(f, bounds, x0=x0, popsize=popsize, maxiter=maxiter, seed=seed,
                               vectorized=True, updating="deferred", polish=False, tol=1e-8,
                               init="sobol" if popsize * len(bounds) >= 8 else "latinhypercube")
    x, fx = r.x, r.fun
    if refine:                   # a second round in a box of +-10 % of each range around x
        w = np.array([b - a for a, b in bounds]) * 0.1
        b2 = [(max(a, xi - wi), min(b, xi + wi)) for (a, b), xi, wi in zip(bounds, x, w)]
        r2 = differential_evolution(f, b2, x0=x, popsize=max(4, popsize // 2),
                                    maxiter=max(3, maxiter // 2), seed=seed + 1,
                                    vectorized=True, updating="deferred", polish=False, tol=1e-8)
        if r2.fun < fx:
            x, fx = r2.x, r2.fun
    return {"x": [float(v) for v in x], "score": float(-fx), "evaluations": n_eval[0]}
