"""Air resistance (paper section 3.2), acting through the centre of mass."""

from numba import njit


@njit(cache=True, inline="always")
def air_force(v_s, half_CArho, v_wind):
    """F_air = 1/2 C A rho v_rel |v_rel|, v_rel = v_s + head wind; positive opposes motion."""
    v_rel = v_s + v_wind
    return half_CArho * v_rel * abs(v_rel)
