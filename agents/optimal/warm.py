"""Heuristic schedules that warm-start the NLP: full voltage, a traction ramp, a cruise
controller, pulse-and-glide, spend-the-budget."""

from __future__ import annotations

import numpy as np

from mvm_env.physics import DEFAULT_DT, N_STATE, pack, rk4_advance
from mvm_env.physics import layout as PL


# --- heuristic schedules (warm starts) --------------------------------------------------------
def _closed_loop(policy, n, params, control_dt, dt=DEFAULT_DT):
    """Simulate a state-feedback policy(t, y) -> (V, M) per control period; (V, M, Y nodes)."""
    p, tab = pack(params)
    n_sub = int(round(control_dt / dt))
    y = np.zeros(N_STATE)
    V, M, Y = np.zeros(n), np.zeros(n), np.zeros((n + 1, N_STATE))
    for k in range(n):
        V[k], M[k] = policy(k * control_dt, y)
        rk4_advance(y, V[k], M[k], p, tab, dt, n_sub)
        Y[k + 1] = y
    return V, M, Y


def heuristic(kind, n, params, control_dt, v_target=None, E_budget=None):
    """Warm-start schedules: 'full', 'traction' (voltage ramp over the launch), 'glide'
    (pulse-and-glide around v_target), 'cruise' (P controller at v_target), 'budget' (full
    voltage until E_budget is spent)."""
    Vm = params.battery.V_batt
    if kind == "full":
        pol = lambda t, y: (Vm, 0.0)                                          # noqa: E731
    elif kind == "traction":
        pol = lambda t, y: (Vm * min(1.0, 0.45 + 0.55 * t / 0.6), 0.0)        # noqa: E731
    elif kind == "glide":
        state = {"on": True}

        def pol(t, y):
            v = y[PL.V_S]
            if v > 1.06 * v_target:
                state["on"] = False
            elif v < 0.94 * v_target:
                state["on"] = True
            return (Vm if state["on"] else 0.0), 0.0
    elif kind == "cruise":
        def pol(t, y):
            v = y[PL.V_S]
            return float(np.clip(Vm * (0.5 + 2.0 * (v_target - v) / v_target), 0.0, Vm)), 0.0
    elif kind == "budget":
        pol = lambda t, y: ((Vm if y[PL.E_BATT] < E_budget else 0.0), 0.0)   # noqa: E731
    else:
        raise ValueError(f"heuristic kind = {kind!r}: must be full, traction, glide, cruise "
                         "or budget")
    return _closed_loop(pol, n, params, control_dt)


def start_schedules(spec, n, params, c):
    """Heuristic warm starts for a format: list of (name, V, M, Y nodes) of n (+1) periods."""
    kinds = ["full", "traction"]   # the energy races: one start each (cost), see notes
    v_t = None
    if spec.objective == "min_energy":
        v_t = 1.04 * spec.distance / spec.time_limit   # room for the launch
        kinds = ["cruise"]
    elif spec.energy_budget is not None:
        kinds = ["cruise"]
        # cruise speed that spends the budget by the end: a few closed-loop bisection steps
        lo, hi = 2.0, 20.0
        for _ in range(12):
            v_t = 0.5 * (lo + hi)
            _, _, Y = heuristic("cruise", n, params, c, v_target=v_t)
            lo, hi = (v_t, hi) if Y[-1, PL.E_BATT] < spec.energy_budget else (lo, v_t)
        v_t = lo
    out = []
    for kind in kinds:
        V, M, Y = heuristic(kind, n, params, c, v_target=v_t, E_budget=spec.energy_budget)
        out.append((kind, V, M, Y))
    return out
