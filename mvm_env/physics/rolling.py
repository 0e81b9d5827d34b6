"""Rolling resistance torque with the load-dependent coefficient mu_roll(F_n) (section 3.2)."""

from numba import njit

from .lookup import interp, interp_slope


@njit(cache=True, inline="always")
def rolling_torque(F_n_axle, R, tab, k, scale):
    """M_roll = R mu_roll(F_n) F_n for an axle; the table is per wheel, so looked up at F_n / 2."""
    F_n = max(F_n_axle, 0.0)
    return R * scale * interp(tab, k, 0.5 * F_n) * F_n


@njit(cache=True, inline="always")
def rolling_torque_slope(F_n_axle, R, tab, k, scale):
    """(M_roll, dM_roll/dF_n, d2M_roll/dF_n2): rolling_torque with its slope and curvature in
    the axle load (mu_roll linear within a segment makes M_roll quadratic there)."""
    F_n = max(F_n_axle, 0.0)
    mu, dmu = interp_slope(tab, k, 0.5 * F_n)
    if F_n_axle <= 0.0:
        return R * scale * mu * F_n, 0.0, 0.0
    return R * scale * mu * F_n, R * scale * (mu + 0.5 * F_n * dmu), R * scale * dmu
