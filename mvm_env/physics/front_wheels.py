"""Freely rotating front wheels with their rotating parts (equations I-III), as an axle.

F_tf is the road's tangential force on the front wheels, positive backwards (Figure 4).
"""

from numba import njit


@njit(cache=True, inline="always")
def front_wheels(a_s, N_f, mu_f, omega_f, M_rollf, M_brakef, m_f, J_f, R, g):
    """Returns (T_f, F_nf, F_tf, eps_f).

    I:   T_f - F_tf = m_f a_s
    II:  -F_nf + N_f + m_f g = 0
    III: -M_rollf + F_tf R - M_brakef = J_f eps_f
    Rolling and brake torques are Coulomb-like: at rest they hold the wheel up to their full
    value and can never turn it backwards.
    """
    F_nf = N_f + m_f * g                                 # II
    F_tf = -mu_f * F_nf                                  # Pacejka, backward positive
    T_f = m_f * a_s + F_tf                               # I
    eps_f = (-M_rollf + F_tf * R - M_brakef) / J_f       # III
    if omega_f <= 0.0 and eps_f < 0.0:
        eps_f = 0.0                                      # held at rest
    return T_f, F_nf, F_tf, eps_f
