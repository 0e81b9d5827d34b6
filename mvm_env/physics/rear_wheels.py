"""Driven back wheels with the rotor tied to them by the chain (IV-VI with X, XI), as an axle."""

from numba import njit

from .powertrain import chain_factor


@njit(cache=True, inline="always")
def rear_wheels(F_tb, omega_b, M_em, M_res, M_rollb, M_brakeb, J_b, J_r, i12, eta, R):
    """Returns (eps_b, M_load, M_wheel, M_rollb, M_brakeb), the torques as they act.

    VI:  -M_rollb - M_brakeb - F_tb R + M_wheel = J_b eps_b
    X:   M_em - M_res - M_load = J_r i12 eps_b          (eps_motor = i12 eps_b)
    XI:  M_wheel = k i12 M_load,  k = eta or 1/eta by the direction of power flow
    Eliminating M_load gives eps_b; the sign of M_load does not depend on k, so k is explicit.
    A held axle (at rest, would turn backwards) takes the tyre's torque on its brake first,
    then on M_res through the chain, and only the rest on the rolling couple. The chain factor
    is the free axle's k, so the torques are continuous where the hold begins (with eta alone
    IX's N_b would jump there and the load-transfer loop could have no solution).
    """
    A = M_em - M_res                                     # net rotor torque before the chain
    B = M_rollb + M_brakeb + F_tb * R                    # resisting torque on the back shaft
    k = chain_factor(A * J_b + J_r * i12 * B, eta)
    eps_b = (k * i12 * A - B) / (J_b + k * J_r * i12 * i12)
    if omega_b <= 0.0 and eps_b < 0.0:
        T = k * i12 * M_em - F_tb * R                    # torque the holds must take
        brake = min(max(T, -M_brakeb), M_brakeb)
        T -= brake
        cap = k * i12 * M_res
        hold = min(max(T, -cap), cap)
        M_wheel = k * i12 * M_em - hold
        return 0.0, M_wheel / (k * i12), M_wheel, T - hold, brake
    M_load = A - J_r * i12 * eps_b                       # X
    M_wheel = k * i12 * M_load                           # XI
    return eps_b, M_load, M_wheel, M_rollb, M_brakeb


@njit(cache=True, inline="always")
def rear_axle_force(a_s, g_t, F_tb, F_cb, m_b):
    """T_b, the rear shaft's push on the body.  IV: F_tb - F_cb - T_b - m_b g_t = m_b a_s."""
    return F_tb - F_cb - m_b * (a_s + g_t)
