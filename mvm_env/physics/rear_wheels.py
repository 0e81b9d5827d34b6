"""Driven back wheels with the rotor tied to them by the chain (IV-VI with X, XI), as an axle."""

from numba import njit

from .powertrain import chain_factor


@njit(cache=True, inline="always")
def rear_wheels(a_s, N_b, mu_b, omega_b, M_em, M_res, M_rollb, M_brakeb, m_b, J_b, J_r, i12,
                eta, R, g):
    """Returns (T_b, F_nb, F_tb, eps_b, M_load, M_wheel).

    IV:  F_tb - T_b = m_b a_s
    V:   -F_nb + N_b + m_b g = 0
    VI:  -M_rollb - M_brakeb - F_tb R + M_wheel = J_b eps_b
    X:   M_em - M_res - M_load = J_r i12 eps_b          (eps_motor = i12 eps_b)
    XI:  M_wheel = k i12 M_load,  k = eta or 1/eta by the direction of power flow
    Eliminating M_load gives eps_b; the sign of M_load does not depend on k, so k is explicit.
    """
    F_nb = N_b + m_b * g                                 # V
    F_tb = mu_b * F_nb                                   # Pacejka
    T_b = F_tb - m_b * a_s                               # IV
    A = M_em - M_res                                     # net rotor torque before the chain
    B = M_rollb + M_brakeb + F_tb * R                    # resisting torque on the back shaft
    k = chain_factor(A * J_b + J_r * i12 * B, eta)
    eps_b = (k * i12 * A - B) / (J_b + k * J_r * i12 * i12)
    if omega_b <= 0.0 and eps_b < 0.0:
        eps_b = 0.0                                      # brakes, rolling and M_res hold it
    M_load = A - J_r * i12 * eps_b                       # X
    M_wheel = k * i12 * M_load                           # XI
    return T_b, F_nb, F_tb, eps_b, M_load, M_wheel
