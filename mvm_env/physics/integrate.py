"""Fixed-step RK4: single-car step/advance, a batch kernel over N cars, a recording driver.

After each step the non-negativity of v, omega_f, omega_b and I is enforced (a wheel or car
that reaches rest within a step stops there); the tiny kinetic energy this removes is booked
in E_stick so the energy audit stays honest. All kernels share ``rk4_step``, so a car advanced
alone or inside a batch gives bit-identical results.
"""

import math

import numpy as np
from numba import njit, prange

from .derivatives import rhs, rhs_state
from .layout import (E_STICK, F_NONFINITE, FAULT, I_M, N_OUT, N_STATE, OMEGA_B, OMEGA_F, P_I12,
                     P_J_B, P_J_F, P_J_R, P_M0, P_M_B, P_M_F, V_S, X)
from .motor import dynamic_inductance

DEFAULT_DT = 2e-4   # [s] python -m mvm_env.study (physics v2): see docs/physics.md for the errors;
# 2.9x below RK4's limit braking to rest at the front axle's v <= v_eps
# smallest normal float64: a speed or current decaying towards rest (v_eps slip, L/R decay)
# would otherwise sit at a subnormal value forever, which makes every later step ~2x slower
_TINY = 2.2250738585072014e-308
# below this speed a car whose wheels are both held stops (Karnopp stick band): with the slip
# floor v_eps the last creep would otherwise decay exponentially and never reach rest
V_STICK = 1e-3      # [m/s]


@njit(cache=True)
def _project(y, p, tab, a0):
    removed = 0.0
    if y[V_S] < _TINY:
        removed += 0.5 * (p[P_M0] + p[P_M_F] + p[P_M_B]) * y[V_S] ** 2
        y[V_S] = 0.0
    if y[OMEGA_F] < _TINY:
        removed += 0.5 * p[P_J_F] * y[OMEGA_F] ** 2
        y[OMEGA_F] = 0.0
    if y[OMEGA_B] < _TINY:
        removed += 0.5 * (p[P_J_B] + p[P_J_R] * p[P_I12] ** 2) * y[OMEGA_B] ** 2
        y[OMEGA_B] = 0.0
    if y[OMEGA_F] == 0.0 and y[OMEGA_B] == 0.0 and 0.0 < y[V_S] < V_STICK and a0 <= 0.0:
        removed += 0.5 * (p[P_M0] + p[P_M_F] + p[P_M_B]) * y[V_S] ** 2
        y[V_S] = 0.0
    if y[I_M] < _TINY:
        removed += 0.5 * dynamic_inductance(0.0, tab) * y[I_M] ** 2
        y[I_M] = 0.0
    y[E_STICK] += removed


@njit(cache=True)
def rk4_step(y, V, M_brake, p, tab, dt, k, yt, o):
    """Advance y in place by one RK4 step; k is (4, N_STATE) and yt (N_STATE,) scratch (o unused).

    A fault met at any stage (layout.FAULT_NAMES), or a non-finite result, is recorded in
    y[FAULT] (the first one is kept); the drivers stop advancing a car with a fault.
    """
    n = y.shape[0]
    f = rhs_state(y, V, M_brake, p, tab, k[0])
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
    if not (math.isfinite(y[X] + y[V_S] + y[OMEGA_F] + y[OMEGA_B] + y[I_M])):
        f = F_NONFINITE
    _project(y, p, tab, k[0, V_S])     # a car released at rest (a_s > 0) is not stuck back
    if f != 0 and y[FAULT] == 0.0:
        y[FAULT] = f


@njit(cache=True)
def rk4_advance(y, V, M_brake, p, tab, dt, n_steps):
    """Advance one car in place by n_steps RK4 steps at constant V and M_brake (or to a fault)."""
    k = np.empty((4, N_STATE))
    yt = np.empty(N_STATE)
    o = np.empty(N_OUT)
    for _ in range(n_steps):
        if y[FAULT] != 0.0:
            return
        rk4_step(y, V, M_brake, p, tab, dt, k, yt, o)


@njit(cache=True)
def rk4_advance_batch(Y, V, M_brake, P, tab, dt, n_steps):
    """Advance N cars (rows of Y, V, M_brake, P) in place; one core."""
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
def run_schedule(y, V_sched, M_sched, p, tab, dt, n_per_control, record_every, Y_rec, O_rec):
    """Run a control schedule (one value per control interval of n_per_control steps).

    Records state and outputs every record_every steps, starting with the initial state.
    Y_rec and O_rec must have 1 + total_steps // record_every rows. Returns the number of RK4
    steps taken: fewer when the car met a fault (y[FAULT]), after which it is not advanced.
    """
    k = np.empty((4, N_STATE))
    yt = np.empty(N_STATE)
    o = np.empty(N_OUT)
    dy = np.empty(N_STATE)
    rhs(y, V_sched[0], M_sched[0], p, tab, dy, O_rec[0])
    Y_rec[0] = y
    step = 0
    r = 1
    n_ctrl = V_sched.shape[0]
    for c in range(n_ctrl):
        for _ in range(n_per_control):
            if y[FAULT] != 0.0:
                return step
            rk4_step(y, V_sched[c], M_sched[c], p, tab, dt, k, yt, o)
            step += 1
            if step % record_every == 0:
                c_next = min(c + 1, n_ctrl - 1) if step % n_per_control == 0 else c
                rhs(y, V_sched[c_next], M_sched[c_next], p, tab, dy, O_rec[r])
                Y_rec[r] = y
                r += 1
    return step
