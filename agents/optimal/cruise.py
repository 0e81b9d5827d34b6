"""The quasi-steady baselines the DP optimum is compared with, and the table of both.

``cruise_baseline``: the best constant-speed cruise of a race (flying lap: v = D / T; standing
start: a constant-current launch, then the cruise, a free coast into each stop), or for Eco
(flat straight, standing start) ``constant_voltage_baseline``, the constant voltage that
covers D in T. ``row``: one row of the table of docs/circuits.md, the cruise and the DP
optimum (``agents.optimal.dp``) of a case of ``SPEC_TABLE_CASES``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.optimal.circuit_spec import SPEC_TABLE_CASES, CircuitRace
from agents.optimal.course import course
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import (
    C_BUCK,
    C_C1,
    C_ETA,
    C_FNB,
    C_I12,
    C_J_R,
    C_M_W,
    C_R,
    C_R_B,
    C_R_M,
    C_V_B,
    QSCar,
    coast_accel,
    drive,
    interp,
    motor_power,
    resistance,
)


# --- the cruise baselines ---------------------------------------------------------------------
def _step_energy(car, cr, k, v0, v1, coupled=True):
    """(E [J], dt [s], ok) of one step from v0 to v1 (quasi-steady)."""
    r = cr.road_id[k]
    d = cr.ds[k]
    vs = v0 + v1
    a = (v1 * v1 - v0 * v0) / (2 * d)
    P, _, _, st = drive(0.5 * vs, a, cr.grade[r], cr.kappa[r], cr.w_head[r], coupled,
                        *car.args())
    return P * 2 * d / vs, 2 * d / vs, st >= 0


def _launch(car, cr, k0, I_L, v_c, sub=20):
    """Constant-current launch from rest at node k0 to v_c: (node reached, E, t, v there).
    Integrated in sub-steps of each step; where the chopper's voltage cannot hold I_L, the
    current falls (full voltage)."""
    c = car.c
    E = t = 0.0
    v = 0.0
    k = k0
    Lx, Ly = car.L_sr
    M_em = float(np.interp(I_L, Lx, Ly)) * I_L * I_L
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    while k < len(cr.ds):
        r = cr.road_id[k]
        h = cr.ds[k] / sub
        for q in range(sub):
            F_res, mu_y, e = resistance(max(v, 0.0), cr.grade[r], cr.kappa[r], cr.w_head[r], c,
                                        *car.mu_roll)
            # a (m_w + eta J_r i12^2 / R^2) = eta i12 / R (M_em - M_res) - F_res, grip-capped
            om = i12 * v / R
            Mres = float(np.interp(om, *car.M_res))
            F_grip = c[C_C1] * e * c[C_FNB]
            F_d = min(eta * i12 / R * (M_em - Mres), F_grip)
            a = (F_d - F_res) / (c[C_M_W] + eta * c[C_J_R] * i12 * i12 / R ** 2)
            P, _, Vv = motor_power(M_em, om, c, Lx, Ly, car.I_grid, car.M_grid)
            if P < 0:                       # voltage-limited: this current cannot reach v_c
                return None
            v1 = math.sqrt(max(v * v + 2 * a * h, 0.0))
            dt = 2 * h / (v + v1)
            E += P * dt
            t += dt
            v = v1
            if v >= v_c:                                # the rest of the step at v_c
                rest = cr.ds[k] - (q + 1) * h
                if rest > 0:
                    P, _, _, _ = drive(v_c, 0.0, cr.grade[r], cr.kappa[r], cr.w_head[r], True,
                                       *car.args())
                    E += P * rest / v_c
                    t += rest / v_c
                return k + 1, E, t, v_c
        k += 1
    return k, E, t, v


def cruise_baseline(spec: CircuitRace, car: QSCar | None = None, ds=1.0, currents=None):
    """The best constant-speed cruise of a race [J], and a description.

    Flying lap: constant v = D / T. Standing start: a constant-current launch (the best of
    ``currents``) to v_c, then v_c, and for a stop: a coast (no current; braking only if the
    coast would overrun) into it; v_c is bisected so that the race takes exactly T.
    Eco (flat straight, standing start): the constant voltage that covers D in T.
    """
    car = car or QSCar.from_params()
    cr = course(spec, ds)
    if spec.track == "straight" and spec.start == "standing" and not spec.stops:
        return constant_voltage_baseline(spec, car)
    if spec.start == "flying":
        v = spec.distance / spec.time_limit
        E = 0.0
        for k in range(len(cr.ds)):
            e, _, ok = _step_energy(car, cr, k, v, v)
            E += e
        return E, f"constant {3.6 * v:.2f} km/h"
    best = (math.inf, "")
    for I_L in (currents or (60.0, 80.0, 100.0, 130.0, 160.0, 200.0)):
        lo, hi = spec.distance / spec.time_limit, spec.distance / spec.time_limit * 1.5
        res = None
        for _ in range(30):
            v_c = 0.5 * (lo + hi)
            r = _cruise_run(car, cr, spec, I_L, v_c)
            if r is None or r[1] > spec.time_limit:
                lo = v_c
            else:
                hi, res = v_c, r
        if res is not None and res[0] < best[0]:
            best = (res[0], f"launch at {I_L:g} A, cruise {3.6 * hi:.2f} km/h")
    return best


def _cruise_run(car, cr, spec, I_L, v_c):
    """(E, T) of launch-cruise(-coast into each stop)."""
    N = len(cr.ds)
    stops = [k for k in range(1, N + 1) if cr.fixed[k] == 0.0]
    E = T = 0.0
    k, v = 0, 0.0
    c = car.c
    coupled = not car.freewheel
    for ks in stops + [None]:
        if ks is not None and ks <= k:
            continue
        r = _launch(car, cr, k, I_L, v_c)
        if r is None:
            return None
        k, e, t, v = r
        E, T = E + e, T + t
        end = N if ks is None else ks
        if ks is None:
            while k < end:
                e, dt, ok = _step_energy(car, cr, k, v, v_c)
                E, T, v = E + e, T + dt, v_c
                k += 1
            break
        # coast backwards from the stop: the speed profile a coasting car has there
        k_s = k
        vb = np.zeros(end - k_s + 1)
        for q in range(end - 1, k_s - 1, -1):
            r = cr.road_id[q]
            a = coast_accel(vb[q - k_s + 1], cr.grade[r], cr.kappa[r], cr.w_head[r], coupled, c,
                            *car.M_res, *car.mu_roll)
            vb[q - k_s] = math.sqrt(max(vb[q - k_s + 1] ** 2 - 2 * a * cr.ds[q], 0.0))
        while k < end:
            v1 = min(v_c, vb[k + 1 - k_s])
            if v1 < v_c:                      # coasting (braking only at the very end): no energy
                d = cr.ds[k]
                e, dt = 0.0, 2 * d / (v + v1)
            else:
                e, dt, ok = _step_energy(car, cr, k, v, v1)
            E, T, v = E + e, T + dt, v1
            k += 1
        v = 0.0
    return E, T


@njit(cache=True)
def _accel_at_voltage(v, V, grade, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    """(a [m/s^2], P [W]) at constant voltage V and speed v on the flat (quasi-steady)."""
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    Vb = c[C_V_B]
    Rt = c[C_R_M] + (c[C_R_B] * (V / Vb) ** 2 if c[C_BUCK] != 0.0 else c[C_R_B])
    om = i12 * v / R
    lo, hi = 0.0, V / Rt
    for _ in range(50):                          # V = R_t I + L_sr(I) I omega, increasing in I
        I = 0.5 * (lo + hi)
        if Rt * I + interp(I, Lx, Ly) * I * om > V:
            hi = I
        else:
            lo = I
    I = 0.5 * (lo + hi)
    M_em = interp(I, Lx, Ly) * I * I
    F_res = resistance(v, grade, 0.0, 0.0, c, rx, ry)[0]
    Mres = interp(om, Mx, My)
    F_d = eta * i12 / R * (M_em - Mres)
    F_grip = c[C_C1] * c[C_FNB]
    if F_d > F_grip:                             # wheel spin: the torque the grip takes
        F_d = F_grip
        M_em = F_grip * R / (eta * i12) + Mres
        I = interp(M_em, Mg, Ig)
    m_e = c[C_M_W] + eta * c[C_J_R] * i12 * i12 / (R * R)
    return (F_d - F_res) / m_e, V * I


@njit(cache=True)
def _voltage_run(V, distance, dt, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    x = v = E = t = 0.0
    while True:
        a1, P1 = _accel_at_voltage(v, V, 0.0, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg)
        vm = max(v + 0.5 * dt * a1, 0.0)
        a2, P2 = _accel_at_voltage(vm, V, 0.0, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg)
        dx = dt * vm
        if dx > 0.0 and x + dx >= distance:
            f = (distance - x) / dx
            return E + f * dt * P2, t + f * dt
        if t > 1e5:
            return E, t
        x, v, t, E = x + dx, max(v + dt * a2, 0.0), t + dt, E + dt * P2


def qs_voltage_run(car: QSCar, V, distance, dt=0.01):
    """(E [J], t [s]) of a constant voltage V from rest over ``distance`` on the flat,
    quasi-steady (the current follows V instantly; wheel spin held at the grip limit);
    midpoint steps of dt."""
    return _voltage_run(float(V), float(distance), dt, *car.args())


def constant_voltage_baseline(spec: CircuitRace, car: QSCar):
    """The constant voltage that covers the distance in exactly the time limit: (E, text)."""
    lo, hi = 5.0, car.c[C_V_B]
    for _ in range(40):
        V = 0.5 * (lo + hi)
        E, t = qs_voltage_run(car, V, spec.distance)
        if t > spec.time_limit:
            lo = V
        else:
            hi = V
    E, t = qs_voltage_run(car, hi, spec.distance)
    return E, f"constant {hi:.2f} V"


# --- the table --------------------------------------------------------------------------------
#: the table's rows: (key, freewheel, reference cruise Wh, reference optimum Wh)
SPEC_TABLE_ROWS = (
    ("flying", False, 35.23, 35.17), ("wind", False, 36.05, 35.91), ("lap", False, 38.56, 36.67),
    ("race", False, 390.8, 388.3), ("stop", False, 37.37, 36.76), ("eco", False, 29.67, 27.71),
    ("flying", True, 35.23, 29.59), ("lap", True, 38.56, 30.84), ("stop", True, 37.25, 30.95),
    ("eco", True, 29.57, 23.36),
)

#: default grid of the table, and the refinement
GRID = dict(dv=0.05, ds=1.0)


def row(key, freewheel, dv=0.05, ds=1.0, spec=None, params=None):
    """(cruise J, cruise text, DPResult) of one row."""
    spec = spec or SPEC_TABLE_CASES[key]
    car = QSCar.from_params(params, freewheel=freewheel)
    E_c, text = cruise_baseline(spec, car)
    res = DP(spec, car, dv=dv, ds=ds).solve()
    return E_c, text, res
