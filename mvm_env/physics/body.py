"""Vehicle body incl. driver and stator (equations VII-IX) and the algebraic loop.

T_b - T_f = m0 a_s + F_air (VII) feeds the load transfer N_b (IX), and N_b feeds the tyre forces
that set a_s. Both are linear in (a_s, N_b) once the friction coefficients mu_f, mu_b are known
from the slips (which are states), so the pair is solved exactly at every evaluation.
"""

from numba import njit


@njit(cache=True, inline="always")
def body(mu_f, mu_b, F_air, M_motor, v_s, wheels_at_rest, m0, m_f, m_b, l_f, l_b, w, g):
    """Returns (a_s, N_f, N_b).

    VII:  T_b - T_f - F_air = m0 a_s
    VIII: -N_f - N_b + m0 g = 0
    IX:   -M_motor - N_f l_f + N_b l_b + T_f w - T_b w = 0
          => N_b = ((T_b - T_f) w + m0 g l_f + M_motor) / (l_b + l_f)
    With I, IV: (m0 + m_f + m_b) a_s = mu_b F_nb + mu_f F_nf - F_air, F_n = N + m g.
    """
    l = l_f + l_b
    c = F_air * w + m0 * g * l_f + M_motor
    d_mu = mu_b - mu_f
    a_s = (d_mu * c / l + mu_b * m_b * g + mu_f * (m0 + m_f) * g - F_air) / (
        m0 + m_f + m_b - d_mu * m0 * w / l)
    if v_s <= 0.0 and (a_s < 0.0 or wheels_at_rest):
        # at rest the car cannot roll backwards, and with its wheels at rest too their static
        # friction holds it (against a tail wind); it starts only through a turning wheel
        a_s = 0.0
    N_b = (m0 * w * a_s + c) / l                         # IX with VII
    N_f = m0 * g - N_b                                   # VIII
    return a_s, N_f, N_b
