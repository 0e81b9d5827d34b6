"""Rolling resistance torque with the load-dependent coefficient mu_roll(F_n) (section 3.2)."""

from numba import njit

from .lookup import interp


@njit(cache=True, inline="always")
def rolling_torque(F_n_axle, R, tab, k, scale):
    """M_roll = R mu_roll(F_n) F_n for an axle; the table is per wheel, so looked up at F_n / 2."""
    F_n = max(F_n_axle, 0.0)
    return R * scale * interp(tab, k, 0.5 * F_n) * F_n
