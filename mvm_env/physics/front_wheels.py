"""Freely rotating front wheels with their rotating parts (equations I-III), as an axle.

F_tf is the road's tangential force on the front wheels, positive backwards (Figure 4).
"""

from numba import njit


@njit(cache=True, inline="always")
def front_wheels(F_tf, omega_f, M_rollf, M_brakef, J_f, R):
    """Returns (eps_f, M_rollf, M_brakef), the torques as they act.

    III: -M_rollf + F_tf R - M_brakef = J_f eps_f
    Rolling and brake torques are Coulomb-like: at rest they hold the wheel up to their full
    value and never turn it backwards. A held wheel does not roll: its brake takes the tyre's
    torque first, the rolling couple only the rest.
    """
    eps_f = (-M_rollf + F_tf * R - M_brakef) / J_f       # III
    if omega_f <= 0.0 and eps_f < 0.0:
        D = F_tf * R
        brake = min(max(D, -M_brakef), M_brakef)
        return 0.0, D - brake, brake
    return eps_f, M_rollf, M_brakef


@njit(cache=True, inline="always")
def front_axle_force(a_s, g_t, F_tf, F_cf, m_f):
    """T_f, the body's push on the front shaft.  I: T_f - F_tf - F_cf - m_f g_t = m_f a_s."""
    return m_f * (a_s + g_t) + F_tf + F_cf
