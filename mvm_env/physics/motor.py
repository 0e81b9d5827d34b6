"""Series wound DC motor: electromagnetic torque (X) and the circuit equation (XII).

Glossary: I motor current [A]; omega_motor rotor speed [rad/s]; L_sr, L_s, L_r mutual and self
dynamic inductances [H] (lookup tables of I); M_res bearing + brush friction [N*m] (lookup of
omega_motor); V supply voltage set by the chopper [V], 0 <= V <= V_batt.
"""

from numba import njit

from .layout import T_IND, T_MRES
from .lookup import interp, interp2


@njit(cache=True, inline="always")
def inductances(I, tab):
    """(L_sr(I), L_s(I) + L_r(I)): mutual and dynamic self inductance, one table search."""
    return interp2(tab, T_IND, I)


@njit(cache=True, inline="always")
def electromagnetic_torque(I, L_sr):
    """L_sr(I) I^2 (the first term of equation X); also the reaction M_motor on the body (IX)."""
    return L_sr * I * I


@njit(cache=True, inline="always")
def friction_torque(omega_motor, tab):
    """M_res(omega_motor): acts against rotation; at rest it is the holding capacity."""
    return interp(tab, T_MRES, max(omega_motor, 0.0))


@njit(cache=True, inline="always")
def dynamic_inductance(I, tab):
    """L_s(I) + L_r(I), the inductance in front of dI/dt in equation XII."""
    return interp2(tab, T_IND, I)[1]


@njit(cache=True, inline="always")
def current_rate(V, I, omega_motor, R_total, L_sr, L_d):
    """dI/dt from XII: V - R I - (L_s + L_r) dI/dt - L_sr omega I = 0.

    L_d = L_s + L_r. The chopper cannot reverse the current (a series motor cannot regenerate):
    at I <= 0 the current can only rise.
    """
    dI = (V - R_total * I - L_sr * omega_motor * I) / L_d
    if I <= 0.0 and dI < 0.0:
        dI = 0.0
    return dI


@njit(cache=True)
def magnetic_energy(I, tab):
    """W(I) = integral of (L_s + L_r)(i) i di from 0 to I [J]: the energy XII stores in the
    field (L_s + L_r is piecewise linear in i, so each segment integrates exactly)."""
    xs = tab[T_IND, 0]
    if not I > 0.0:
        return 0.0
    W = 0.0
    a, La = 0.0, dynamic_inductance(0.0, tab)
    j = 0
    last = xs.shape[0] - 1
    while j <= last and xs[j] <= 0.0:
        j += 1
    while True:
        b = min(I, xs[j]) if j <= last else I
        Lb = dynamic_inductance(b, tab)
        s = (Lb - La) / (b - a) if b > a else 0.0
        # integral of (La + s (i - a)) i di over [a, b]
        W += (La - s * a) * 0.5 * (b * b - a * a) + s * (b ** 3 - a ** 3) / 3.0
        if b >= I or j > last:
            return W
        a, La = b, Lb
        j += 1
