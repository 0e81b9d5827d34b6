"""Before/after table of the two model forms: the paper's (IX, R_batt on the full current)
against physics v2 (the whole car's moment balance, the averaged buck chopper).

    python -m agents paper-vs-v2            # prints the Markdown table of docs/physics.md

Rows: the gear ratio at which the rear wheels start to spin at launch (paper.onset_ratio),
t(100 m) at full voltage and i12 = 8, the braking distance from 13 m/s at full brake
(550 N*m) and whether the fronts lock, and the Eco energy (1000 m within 144 s) at the best
constant voltage (the lowest constant V that finishes in time; energy rises with V).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from agents.design.paper_figures import onset_ratio
from mvm_env.params import CarParams
from mvm_env.physics import N_STATE
from mvm_env.physics import layout as L
from mvm_env.simulate import simulate


def braking(params: CarParams, v0: float = 13.0, M_brake: float | None = None):
    """(distance [m], time [s], fronts locked?) from v0 rolling freely to rest at full brake."""
    M = params.brakes.M_brake_max if M_brake is None else M_brake
    y0 = np.zeros(N_STATE)
    y0[L.V_S] = v0
    y0[L.OMEGA_F] = y0[L.OMEGA_B] = v0 / params.tyre.R
    tel = simulate(6.0, 0.0, M, params=params, y0=y0, record_dt=0.001)
    stop = int(np.argmax(tel.v == 0.0))
    locked = bool(np.any((tel.omega_f[:stop] == 0.0) & (tel.v[:stop] > 1.0)))
    return float(tel.x[stop]), float(tel.t[stop]), locked


def eco_best_constant(params: CarParams, distance: float = 1000.0, limit: float = 144.0):
    """(V [V], energy [Wh]) of the lowest constant voltage that covers distance within limit."""
    def late(V):
        return simulate(limit, V, params=params, control_dt=0.1, record_dt=0.1).time_to(
            distance) if V > 0 else np.nan

    def excess(V):
        t = late(V)
        return (limit if np.isnan(t) else t) - limit + 1e-9

    V = brentq(excess, 5.0, params.battery.V_batt, xtol=1e-6)
    tel = simulate(limit + 5.0, V, params=params, control_dt=0.1, record_dt=0.1)
    t = tel.time_to(distance)
    return V, float(np.interp(t, tel.t, tel.E_batt)) / 3600.0


def rows(params: CarParams | None = None) -> list[tuple]:
    base = params or CarParams()
    out = []
    for name, car in (("paper (IX, R_batt d^0)", base.replace(body="paper", battery="paper")),
                      ("v2 (whole car, buck)", base.replace(body="whole_car", battery="buck"))):
        t100 = simulate(20.0, car.battery.V_batt, params=car, record_dt=0.001).time_to(100.0)
        d, tb, locked = braking(car)
        V, E = eco_best_constant(car)
        out.append((name, onset_ratio(car).ratio, t100, d, tb, locked, V, E))
    return out


def table(params: CarParams | None = None) -> str:
    lines = ["| model | spin-onset i12 | t(100 m) [s] | braking 13 m/s -> 0 [m] (s) | fronts "
             "lock | Eco: best constant V [V] | Eco energy [Wh] |",
             "|---|---|---|---|---|---|---|"]
    for name, onset, t100, d, tb, locked, V, E in rows(params):
        lines.append(f"| {name} | {onset:.3f} | {t100:.3f} | {d:.2f} ({tb:.2f}) | "
                     f"{'yes' if locked else 'no'} | {V:.3f} | {E:.3f} |")
    return "\n".join(lines)

