"""Vehicle body incl. driver and stator (equations VII-IX, with grade) and its couple.

VII:  T_b - T_f - F_air - m0 g_t = m0 a_s            (g_t = g sin theta, positive uphill)
VIII: -N_f - N_b + m0 g_n = 0                        (g_n = g cos theta)
IX:   -M_body - N_f l_f + N_b l_b + (T_f - T_b) w = 0
      => N_b = (m0 g_n l_f + w (m0 (a_s + g_t) + F_air) + M_body) / (l_f + l_b)

M_body is the couple the rest of the car puts on the body. The paper takes the stator's
reaction L_sr I^2 alone. But the sprockets sit in the body's bearings and the calipers on it:
summing the moments of the whole car (docs/physics.md) gives M_wheel + J_r eps_motor - M_brake,
the wheel torque's reaction plus the rotor's spin-up, less the brake torque the calipers hold.
"""

from numba import njit


@njit(cache=True, inline="always")
def body_couple(paper, M_em, M_wheel, J_r, i12, eps_b, M_brakef, M_brakeb):
    """M_body: the paper's IX (L_sr I^2), or the whole car's moment balance."""
    if paper:
        return M_em
    return M_wheel + J_r * i12 * eps_b - M_brakef - M_brakeb


@njit(cache=True, inline="always")
def rear_shaft_load(a_s, g_n, g_t, F_air, M_body, F_c, R, m0, l_f, l_b, w):
    """N_b from IX with VII (and N_f = m0 g_n - N_b from VIII).

    F_c, the cornering drag, acts at the contacts, R below the shafts: the lateral force's
    overturning couple, turned by the slip angle, reaches the body through the wheel bearings
    as the pitch couple -R F_c (the whole-car balance about a ground point demands it).
    """
    return (m0 * g_n * l_f + w * (m0 * (a_s + g_t) + F_air) + M_body - R * F_c) / (l_f + l_b)
