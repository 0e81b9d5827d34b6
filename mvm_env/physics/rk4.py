"""One classic RK4 step of the right-hand side, with the projection onto physical states.

After each step the non-negativity of v, omega_f, omega_b and I is enforced (a wheel or car
that reaches rest within a step stops there); the tiny kinetic energy this removes is booked
in E_stick so the energy audit stays honest. Every driver in integrate.py takes its steps
here, so a car advanced alone or inside a batch gives bit-identical results.
"""

import math

from numba import njit

from .derivatives import rhs_state
from .layout import (E_STICK, F_NONFINITE, FAULT, I_M, OMEGA_B, OMEGA_F, P_I12, P_J_B, P_J_F,
                     P_J_R, P_M0, P_M_B, P_M_F, V_S, X)
from .motor import dynamic_inductance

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
