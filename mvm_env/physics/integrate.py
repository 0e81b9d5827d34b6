"""The integrator's drivers: one control period (fixed step or a step chosen from the state),
single-car and batch kernels over N cars, and a recording driver for ``simulate``.

Per period, with the step chosen (``n_fixed = 0``; step_size.py): the period is integrated at T / n;
it is redone on a finer step if a step's stage ratio leaves RK4's stability region, if the period's
energy audit fails (audit.py: down to the smallest step H_MIN before it stands), or if it meets a
fault (reported once a step of DEFAULT_DT, or a finer one, confirms it). With an explicit step
(``n_fixed > 0``) the period is integrated once at T / n_fixed, and a step beyond the stability
limit at the period's start (F_STEP) or a failed audit (F_AUDIT) is a fault.
A freewheel car's clutch mode is set for the period's inputs before the step is chosen (the
stability limit is the mode's), and again by every step (rk4.py).
"""

import numpy as np
from numba import njit, prange

from .audit import audit_fails
from .derivatives import rhs, rhs_state
from .layout import (F_AUDIT, F_LIFT, F_OFF_TRACK, F_ROLLBACK, F_STEP, F_STIFF, FAULT, FREE,
                     I_M, N_OUT, N_STATE, OMEGA_B, OMEGA_F, OMEGA_R, P_FREEWHEEL, V_S)
from .rk4 import clutch_mode, copy_into, rk4_step
from .step_size import (H_MIN, M_SHADOW, STAB_LIMIT, damped_radius, error_ratio, refine,
                        stable_steps, stage_ratio)

# [s] the reference fixed step (python -m agents step-size-study, physics v2, and
# docs/physics.md; 2.9x below RK4's limit braking to rest at the front axle's v <= v_eps). The
# step chosen per period refines for accuracy down to it, and a fault stands once it (or a
# finer step) confirms it; an explicit physics_dt has no default (None: the chosen step).
DEFAULT_DT = 2e-4
N_REDO = 6          # finer passes of one period before its fault stands (x4 each)
# a period that accuracy refines to DEFAULT_DT (not from a car or wheel held at rest) is
# integrated on graded steps instead: h = T / max(GRADE_N, n_stable), the first GRADE_LEVELS
# steps of h as 2^L substeps (L = GRADE_LEVELS..1: 0.1, 0.2, 0.4, 0.8 ms after the control
# jump, where the error is made), then h. It stands only if it closes as a uniform pass would
# (no guard trip, no fault, the energy audit) and nothing came to rest; else again on twice
# the steps, and at DEFAULT_DT from 500 (or at once, after a stop within the period).
GRADE_N = 64
GRADE_LEVELS = 4


@njit(cache=True)
def _run(y, V, M_brake, p, tab, h, n, guard, k, yt, o, m, Y_rec, O_rec, r, V_out, M_out,
         i0=0, i1=-1):
    """Steps i0..i1-1 (default all) of n steps of h, recording m rows from row r at every
    n / m steps (m = 0: none). Returns 0, or i + 1 if the guard tripped after step i (a stage
    ratio beyond STAB_LIMIT)."""
    every = n // m if m > 0 else n + 1
    for i in range(i0, n if i1 < 0 else i1):
        if y[FAULT] != 0.0:
            return 0
        rk4_step(y, V, M_brake, p, tab, h, k, yt, o)
        if guard and stage_ratio(k, p) > STAB_LIMIT:
            return i + 1
        # O_rec None (no rows, rk4_period): numba prunes the recording before typing, so the
        # kernels that record nothing never compile rhs (the outputs)
        if O_rec is not None and (i + 1) % every == 0:
            q = r + (i + 1) // every - 1
            last = q == r + m - 1
            rhs(y, V_out if last else V, M_out if last else M_brake, p, tab, yt, O_rec[q])
            copy_into(Y_rec[q], y)
    return 0


@njit(cache=True)
def _unstable(y, V, M_brake, p, tab, h):
    """True if a step h leaves RK4's stability region at state y (the state's own fault, if
    any, set aside for the look)."""
    f = y[FAULT]
    y[FAULT] = 0.0
    f0 = np.empty(N_STATE)
    rhs_state(y, V, M_brake, p, tab, f0)
    out = h * damped_radius(y, V, M_brake, p, tab, f0) > STAB_LIMIT
    y[FAULT] = f
    return out


@njit(cache=True, inline="always")
def _audited(f):
    """True if a period that ends with fault f must still close its energy audit: none, or a
    race fault (the car's own crash, which stands only if the state that shows it is sound)."""
    return f == 0.0 or f == F_LIFT or f == F_OFF_TRACK or f == F_ROLLBACK


@njit(cache=True)
def _period(y, V, M_brake, p, tab, T, n_fixed, m, Y_rec, O_rec, r, V_out, M_out):
    """rk4_period, recording m evenly spaced rows from row r (the step count a multiple of m;
    the last row's outputs with the inputs V_out, M_out that act from there)."""
    if y[FAULT] != 0.0:
        return 0
    k = np.empty((4, N_STATE))
    yt = np.empty(N_STATE)
    o = np.empty(N_OUT)
    if p[P_FREEWHEEL] != 0.0:
        clutch_mode(y, V, M_brake, p, tab, k[0])
    y0 = y.copy()
    if n_fixed > 0:
        h = T / n_fixed
        if _unstable(y, V, M_brake, p, tab, h):
            y[FAULT] = F_STEP
            return 0
        i = np.int64(0)      # not a literal 0: that would compile _run once more
        while True:          # a tripped guard is checked against the eigenvalues there
            i = _run(y, V, M_brake, p, tab, h, n_fixed, True, k, yt, o, m, Y_rec, O_rec, r,
                     V_out, M_out, i, n_fixed)
            if i == 0 or _unstable(y, V, M_brake, p, tab, h):
                break
        if i > 0 or (y[FAULT] != 0.0 and _unstable(y, V, M_brake, p, tab, h)):
            y[FAULT] = F_STEP            # a fault met on an unstable step is the step's
            return n_fixed
        if _audited(y[FAULT]) and audit_fails(y0, y, p, tab, y[FAULT] == 0.0):
            y[FAULT] = F_AUDIT
        return n_fixed
    g = max(m, 1)
    n, P_batt = stable_steps(y, V, M_brake, p, tab, T)
    if n == 0:
        y[FAULT] = F_STIFF
        return 0
    n_max = g * int(np.ceil(T / H_MIN / g))
    n_confirm = int(np.ceil(T / DEFAULT_DT - 1e-9))
    # accuracy refines down to DEFAULT_DT (a quarter of it from exact rest), no further: below
    # it the error is made at the kinks (tables, holds, the slip floor), once per crossing,
    # O(h^2), and whole races already meet 1e-6 m/s there (docs/physics.md, the integrator)
    at_rest = y0[V_S] == 0.0 and y0[OMEGA_F] == 0.0 and y0[OMEGA_B] == 0.0 and y0[I_M] == 0.0
    n_acc = n_confirm * (4 if at_rest else 1)
    shadow = np.empty(N_STATE)
    n_stab = n
    # not from a car or wheel held at rest: its release within the period brings a stiff mode
    # (the tyre) that the step chosen at the start left out (damped_radius), which the coarse
    # graded step would miss; a current at zero may start graded (leaving those periods out
    # too made the track_pg scenario's error 6x larger)
    held = y0[V_S] == 0.0 or y0[OMEGA_F] == 0.0 or y0[OMEGA_B] == 0.0
    # nor for a freewheel car: its clutch switches inside the period are located per step,
    # and on the coarse step an 11-lap race moved 1.6e-4 of its energy
    graded = m <= 1 and not held and p[P_FREEWHEEL] == 0.0
    n_g = n_acc
    for _attempt in range(N_REDO + 8):
        n = min(g * ((n + g - 1) // g), n_max)
        h = T / n
        if graded and n == n_acc:
            graded = False
            n_g = max(GRADE_N, n_stab)
        while n == n_acc and n_g < n_acc:
            h_g = T / n_g
            ok = True
            n_sub = 0
            for lev in range(GRADE_LEVELS, 0, -1):
                if ok and y[FAULT] == 0.0:
                    ok = _run(y, V, M_brake, p, tab, h_g / 2 ** lev, 2 ** lev, True, k, yt, o,
                              np.int64(0), Y_rec, O_rec, r, V_out, M_out) == 0
                n_sub += 2 ** lev
            n_c = n_g - GRADE_LEVELS
            if ok and y[FAULT] == 0.0:
                ok = _run(y, V, M_brake, p, tab, h_g, n_c, True, k, yt, o, np.int64(0), Y_rec,
                          O_rec, r, V_out, M_out) == 0
            # a wheel or the car come to rest within the period: a hold event the coarse step
            # does not locate (a wheel locking under a hard brake), so the uniform pass decides
            stopped = y[V_S] == 0.0 or y[OMEGA_F] == 0.0 or y[OMEGA_B] == 0.0
            if ok and y[FAULT] == 0.0 and not stopped and not audit_fails(y0, y, p, tab, True):
                if O_rec is not None and m == 1:
                    rhs(y, V_out, M_out, p, tab, yt, O_rec[r])
                    copy_into(Y_rec[r], y)
                return n_sub + n_c
            copy_into(y, y0)     # else graded again on twice the steps, then as before
            n_g = n_acc if stopped else 2 * n_g
        # the first 1 + M_SHADOW steps, and a shadow run whose first step is two halves
        j = min(n, 1 + M_SHADOW) if n < n_acc else 0
        copy_into(shadow, y0)
        if j > 0:
            rk4_step(shadow, V, M_brake, p, tab, 0.5 * h, k, yt, o)
            rk4_step(shadow, V, M_brake, p, tab, 0.5 * h, k, yt, o)
        for _ in range(j - 1):
            rk4_step(shadow, V, M_brake, p, tab, h, k, yt, o)
        stable = _run(y, V, M_brake, p, tab, h, n, True, k, yt, o, m, Y_rec, O_rec, r, V_out,
                      M_out, np.int64(0), j) == 0
        if j > 0 and stable and y[FAULT] == 0.0 and shadow[FAULT] == 0.0:
            ratio = error_ratio(y, shadow, h, P_batt)
            if ratio > 1.0:
                copy_into(y, y0)
                n = min(refine(n, ratio), n_acc)
                continue
        if stable and y[FAULT] == 0.0:
            stable = _run(y, V, M_brake, p, tab, h, n, True, k, yt, o, m, Y_rec, O_rec, r,
                          V_out, M_out, j, n) == 0
        if stable and _audited(y[FAULT]) and audit_fails(y0, y, p, tab, y[FAULT] == 0.0):
            y[FAULT] = F_AUDIT
        if stable and (y[FAULT] == 0.0 or (n >= n_confirm and y[FAULT] != F_AUDIT)):
            return n
        if n >= n_max:
            if y[FAULT] == 0.0:
                y[FAULT] = F_STIFF
            return n
        copy_into(y, y0)
        n = min(max(4 * n, n_confirm if stable else 0), n_max)
    y[FAULT] = F_STIFF                   # no pass stood: never return a period not integrated
    return n


@njit(cache=True)
def rk4_period(y, V, M_brake, p, tab, T, n_fixed):
    """Advance y in place over one control period T [s] at constant V and M_brake.

    n_fixed > 0: n_fixed steps of T / n_fixed; 0: the step chosen per period. Returns the
    number of steps of the pass that stands (0 for a car that already has a fault).
    """
    none = np.empty((0, N_STATE))           # no rows recorded
    return _period(y, V, M_brake, p, tab, T, n_fixed, 0, none, None, 0, V, M_brake)


@njit(cache=True)
def rk4_advance(y, V, M_brake, p, tab, dt, n_steps):
    """Advance one car in place by n_steps RK4 steps of dt at constant V and M_brake (or to a
    fault), with no step choice and no checks beyond the faults: the fixed-step primitive."""
    k = np.empty((4, N_STATE))
    yt = np.empty(N_STATE)
    o = np.empty(N_OUT)
    none = np.empty((0, N_STATE))
    _run(y, V, M_brake, p, tab, dt, n_steps, False, k, yt, o, 0, none, None, 0, V, M_brake)


@njit(cache=True)
def rk4_period_batch(Y, V, M_brake, P, tab, T, n_fixed, n_used):
    """rk4_period for N cars (rows of Y, V, M_brake, P); steps taken into n_used. One core."""
    for j in range(Y.shape[0]):
        n_used[j] = rk4_period(Y[j], V[j], M_brake[j], P[j], tab, T, n_fixed)


@njit(cache=True, parallel=True)
def rk4_period_batch_parallel(Y, V, M_brake, P, tab, T, n_fixed, n_used):
    """As rk4_period_batch, cars spread over the cores (numba prange)."""
    for j in prange(Y.shape[0]):
        n_used[j] = rk4_period(Y[j], V[j], M_brake[j], P[j], tab, T, n_fixed)


@njit(cache=True)
def rk4_advance_batch(Y, V, M_brake, P, tab, dt, n_steps):
    """rk4_advance for N cars (rows of Y, V, M_brake, P); one core."""
    for j in range(Y.shape[0]):
        rk4_advance(Y[j], V[j], M_brake[j], P[j], tab, dt, n_steps)


@njit(cache=True, parallel=True)
def rk4_advance_batch_parallel(Y, V, M_brake, P, tab, dt, n_steps):
    """As rk4_advance_batch, cars spread over the cores (numba prange)."""
    for j in prange(Y.shape[0]):
        rk4_advance(Y[j], V[j], M_brake[j], P[j], tab, dt, n_steps)


@njit(cache=True)
def evaluate(y, V, M_brake, p, tab):
    """(dy/dt, outputs) at one state."""
    dy = np.empty(N_STATE)
    o = np.empty(N_OUT)
    rhs(y, V, M_brake, p, tab, dy, o)
    return dy, o


@njit(cache=True)
def run_schedule(y, V_sched, M_sched, p, tab, T, n_fixed, n_rec, Y_rec, O_rec, n_used):
    """Run a control schedule (one V, M_brake per control period of T [s]) with rk4_period.

    Records state and outputs n_rec times per period, evenly spaced (the step count per period
    is a multiple of n_rec, so recording never changes the integration), starting with the
    initial state; Y_rec and O_rec need 1 + n_ctrl * n_rec rows. Steps per period go into
    n_used. Returns the number of periods completed: n_ctrl, or fewer after a fault.
    """
    if p[P_FREEWHEEL] != 0.0:     # the first row in the first period's mode (an impact, for a
        y_c = y.copy()            # start state with the rotor ahead, is the first period's)
        clutch_mode(y_c, V_sched[0], M_sched[0], p, tab, Y_rec[0].copy())
        if y_c[OMEGA_R] == y[OMEGA_R]:
            y[FREE] = y_c[FREE]
    rhs(y, V_sched[0], M_sched[0], p, tab, Y_rec[0].copy(), O_rec[0])
    Y_rec[0] = y
    n_ctrl = V_sched.shape[0]
    for c in range(n_ctrl):
        c_next = min(c + 1, n_ctrl - 1)
        n_used[c] = _period(y, V_sched[c], M_sched[c], p, tab, T, n_fixed, n_rec, Y_rec, O_rec,
                            1 + c * n_rec, V_sched[c_next], M_sched[c_next])
        if y[FAULT] != 0.0:
            return c
    return n_ctrl
