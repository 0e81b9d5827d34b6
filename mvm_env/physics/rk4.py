"""One classic RK4 step of the right-hand side, with the projection onto physical states.

After each step the non-negativity of v, omega_f, omega_b and I is enforced (a wheel or car
that reaches rest within a step stops there); the tiny kinetic energy this removes is booked
in E_stick so the energy audit stays honest. Every driver in integrate.py takes its steps
here, so a car advanced alone or inside a batch gives bit-identical results.

A freewheel car (powertrain.freewheel) takes each RK4 stage sequence in one clutch mode, fixed
from its start state (clutch.py): coupled, or overrunning (y[FREE], which the right-hand side
reads; its derivative is 0). The release is C1 (the clutch torque passes through 0, where both
modes have the same derivative), so a step that ran past it in the coupled mode would err by
O(h^2) once, like the tables' kinks; an engagement is not (the rotor's acceleration jumps).
Both are located: a coupled step whose last stage shows the clutch torque fallen through 0,
or a free step that ends with the rotor caught up, is redone to the located instant (regula
falsi on the step fraction, k1 reused), the mode switches there (an engagement closes at
matched speed) and the rest of the step is taken in the new mode: the driver sees one step
of the same length.
"""

import math

import numpy as np
from numba import njit

from .clutch import clutch_torque, engage, releases, slip_speed
from .derivatives import rhs_chained, rhs_state
from .layout import (E_STICK, F_NONFINITE, FAULT, FREE, I_M, N_STATE, OMEGA_B, OMEGA_F, OMEGA_R,
                     P_FREEWHEEL, P_I12, P_J_B, P_J_F, P_J_R, P_M0, P_M_B, P_M_F, V_S, X)
from .motor import dynamic_inductance

# smallest normal float64: a speed or current decaying towards rest (v_eps slip, L/R decay)
# would otherwise sit at a subnormal value forever, which makes every later step ~2x slower
TINY = 2.2250738585072014e-308
# below this speed a car whose wheels are both held stops (Karnopp stick band): with the slip
# floor v_eps the last creep would otherwise decay exponentially and never reach rest
V_STICK = 1e-3      # [m/s]
# engagement location: |omega_r - i12 omega_b| at the located instant, relative to i12 omega_b
# (what is left is closed by clutch.engage, its energy ~ tol^2 in E_clutch), and trials
LOCATE_RTOL = 1e-12
LOCATE_ITER = 30


@njit(cache=True)
def copy_into(dst, src):
    """dst[:] = src for two vectors of one length, as a loop (a slice assignment compiles numba's
    shape-mismatch message, its string formatting, into every kernel that has one)."""
    if dst.shape[0] != src.shape[0]:
        raise ValueError("copy_into: the vectors differ in length")
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True)
def _project(y, p, tab, a0, J_back):
    """v, omega_f, omega_b, I >= 0; J_back is the inertia that turns with omega_b."""
    removed = 0.0
    if y[V_S] < TINY:
        removed += 0.5 * (p[P_M0] + p[P_M_F] + p[P_M_B]) * y[V_S] ** 2
        y[V_S] = 0.0
    if y[OMEGA_F] < TINY:
        removed += 0.5 * p[P_J_F] * y[OMEGA_F] ** 2
        y[OMEGA_F] = 0.0
    if y[OMEGA_B] < TINY:
        removed += 0.5 * J_back * y[OMEGA_B] ** 2
        y[OMEGA_B] = 0.0
    if y[OMEGA_F] == 0.0 and y[OMEGA_B] == 0.0 and 0.0 < y[V_S] < V_STICK and a0 <= 0.0:
        removed += 0.5 * (p[P_M0] + p[P_M_F] + p[P_M_B]) * y[V_S] ** 2
        y[V_S] = 0.0
    if y[I_M] < TINY:
        removed += 0.5 * dynamic_inductance(0.0, tab) * y[I_M] ** 2
        y[I_M] = 0.0
    y[E_STICK] += removed


@njit(cache=True)
def rk4_step(y, V, M_brake, p, tab, dt, k, yt, o):
    """Advance y in place by one RK4 step; k (4, N_STATE), yt (N_STATE,) and o are scratch.

    A fault met at any stage (layout.FAULT_NAMES), or a non-finite result, is recorded in
    y[FAULT] (the first one is kept); the drivers stop advancing a car with a fault.
    A freewheel car's step keeps its start state in o (scratch).
    """
    if p[P_FREEWHEEL] != 0.0:
        _freewheel_step(y, V, M_brake, p, tab, dt, k, yt, o)
        return
    n = y.shape[0]
    f = rhs_chained(y, V, M_brake, p, tab, k[0])
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k[0, i]
    f = max(f, rhs_chained(yt, V, M_brake, p, tab, k[1]))
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k[1, i]
    f = max(f, rhs_chained(yt, V, M_brake, p, tab, k[2]))
    for i in range(n):
        yt[i] = y[i] + dt * k[2, i]
    f = max(f, rhs_chained(yt, V, M_brake, p, tab, k[3]))
    for i in range(n):
        y[i] += dt / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    if not (math.isfinite(y[X] + y[V_S] + y[OMEGA_F] + y[OMEGA_B] + y[I_M])):
        f = F_NONFINITE
    # a car released at rest (a_s > 0) is not stuck back
    _project(y, p, tab, k[0, V_S], p[P_J_B] + p[P_J_R] * p[P_I12] ** 2)
    y[OMEGA_R] = p[P_I12] * y[OMEGA_B]       # the rotor, chained to the wheels
    if f != 0 and y[FAULT] == 0.0:
        y[FAULT] = f


@njit(cache=True)
def _stages(y, V, M_brake, p, tab, dt, k, yt, f):
    """RK4's stages 2-4 from k[0] = dy/dt at y, and the update of y; returns the worst fault."""
    n = y.shape[0]
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k[0, i]
    f = max(f, rhs_state(yt, V, M_brake, p, tab, k[1]))
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k[1, i]
    f = max(f, rhs_state(yt, V, M_brake, p, tab, k[2]))
    for i in range(n):
        yt[i] = y[i] + dt * k[2, i]
    f = max(f, rhs_state(yt, V, M_brake, p, tab, k[3]))
    for i in range(n):
        y[i] += dt / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    return f


@njit(cache=True)
def clutch_mode(y, V, M_brake, p, tab, k0):
    """Set the freewheel's mode y[FREE] for a step from state y; k0 = dy/dt at y in that mode.
    Returns the fault code of that evaluation.

    Rotor behind (omega_r < i12 omega_b): overrun. Speeds matched: coupled, unless the drive
    would make the chain carry M_load < 0 (clutch.releases). Rotor ahead (only a given start
    state can be): the clutch closes at once, a plastic impact (clutch.engage).
    """
    i12 = p[P_I12]
    if slip_speed(y, i12) > 0.0:
        engage(y, p)
    if slip_speed(y, i12) < 0.0:
        y[FREE] = 1.0
        return rhs_state(y, V, M_brake, p, tab, k0)
    y[FREE] = 0.0
    f = rhs_state(y, V, M_brake, p, tab, k0)
    if releases(y, k0[OMEGA_B], p, tab):
        y[FREE] = 1.0
        f = rhs_state(y, V, M_brake, p, tab, k0)
    return f


@njit(cache=True)
def _switch_gap(y, V, M_brake, p, tab, release, k1):
    """The function whose root is the switch: -M_load at state y for a release (k1 scratch for
    the coupled dy/dt there), omega_r - i12 omega_b for an engagement; both rise through 0."""
    if release:
        rhs_state(y, V, M_brake, p, tab, k1)
        return -clutch_torque(y, k1[OMEGA_B], p, tab)
    return slip_speed(y, p[P_I12])


@njit(cache=True)
def _locate(y, y0, V, M_brake, p, tab, dt, k, yt, release, g_lo, g_hi, k1):
    """y advanced from y0 (k[0] = dy/dt there, in the step's mode) to the fraction theta of the
    step dt at which the mode switches (_switch_gap = 0, g_lo < 0 at y0, g_hi >= 0 at the
    step's end), by regula falsi (Illinois) on theta. Returns (theta, the worst fault of the
    trial that stands); y is that trial's state. k1: scratch for _switch_gap."""
    tol = LOCATE_RTOL * (abs(p[P_I12] * y0[OMEGA_B]) + 1.0)
    lo, hi = 0.0, 1.0
    theta, f, side = 1.0, 0, 0
    for _ in range(LOCATE_ITER):
        if not g_hi - g_lo > 0.0 or hi - lo <= 1e-15:
            break
        theta = lo - g_lo * (hi - lo) / (g_hi - g_lo)
        copy_into(y, y0)
        f = _stages(y, V, M_brake, p, tab, theta * dt, k, yt, np.int64(0))
        g = _switch_gap(y, V, M_brake, p, tab, release, k1)
        if abs(g) <= tol or not math.isfinite(g):
            break
        if g < 0.0:
            lo, g_lo = theta, g
            if side == -1:
                g_hi *= 0.5
            side = -1
        else:
            hi, g_hi = theta, g
            if side == 1:
                g_lo *= 0.5
            side = 1
    return theta, f


@njit(cache=True)
def _coupled_end(y, i12):
    y[OMEGA_R] = i12 * y[OMEGA_B]          # the chain holds them equal


@njit(cache=True)
def _freewheel_step(y, V, M_brake, p, tab, dt, k, yt, o):
    """rk4_step for a freewheel car: one mode per (sub)step, a switch located within the step
    and the rest of the step taken in the new mode."""
    i12 = p[P_I12]
    f = clutch_mode(y, V, M_brake, p, tab, k[0])
    a0 = k[0, V_S]
    y0 = o[:N_STATE]
    copy_into(y0, y)
    f = _stages(y, V, M_brake, p, tab, dt, k, yt, f)
    theta = 1.0
    if y[FREE] == 0.0:
        _coupled_end(y, i12)
        # the clutch torque at the last stage (y0 + dt k3) says whether it fell through 0
        if releases(yt, k[3, OMEGA_B], p, tab) and not releases(y0, k[0, OMEGA_B], p, tab):
            k1 = np.empty(N_STATE)             # (k keeps the step's stages for the guard)
            g_lo = -clutch_torque(y0, k[0, OMEGA_B], p, tab)
            # np.bool_: a run-time flag, not a literal (one compiled _locate, _switch_gap)
            g_hi = _switch_gap(y, V, M_brake, p, tab, np.bool_(True), k1)
            if g_lo < 0.0 and g_hi >= 0.0 and not (y0[OMEGA_B] <= 0.0 and k[0, OMEGA_B] <= 0.0):
                theta, f1 = _locate(y, y0, V, M_brake, p, tab, dt, k, yt, np.bool_(True), g_lo,
                                    g_hi, k1)
                f = max(f, f1)
                _coupled_end(y, i12)
    elif slip_speed(y, i12) >= 0.0:            # the rotor caught up within the step
        g_lo = slip_speed(y0, i12)
        if g_lo < 0.0:
            theta, f1 = _locate(y, y0, V, M_brake, p, tab, dt, k, yt, np.bool_(False), g_lo,
                                slip_speed(y, i12), yt)
            f = max(f, f1)
        engage(y, p)                           # what mismatch is left: a plastic impact
        y[FREE] = 0.0
    if theta < 1.0:                            # the rest of the step in the new mode
        f = max(f, clutch_mode(y, V, M_brake, p, tab, k[0]))
        f = _stages(y, V, M_brake, p, tab, (1.0 - theta) * dt, k, yt, f)
        if y[FREE] == 0.0:
            _coupled_end(y, i12)
        elif slip_speed(y, i12) >= 0.0:
            engage(y, p)
            y[FREE] = 0.0
    if not (math.isfinite(y[X] + y[V_S] + y[OMEGA_F] + y[OMEGA_B] + y[I_M] + y[OMEGA_R])):
        f = F_NONFINITE
    free = y[FREE] != 0.0
    removed = 0.0
    if free and y[OMEGA_R] < TINY:            # the overrunning rotor spun down to rest
        removed = 0.5 * p[P_J_R] * y[OMEGA_R] ** 2
        y[OMEGA_R] = 0.0
    _project(y, p, tab, a0, p[P_J_B] if free else p[P_J_B] + p[P_J_R] * i12 ** 2)
    y[E_STICK] += removed
    if not free:
        _coupled_end(y, i12)
    if f != 0 and y[FAULT] == 0.0:
        y[FAULT] = f
