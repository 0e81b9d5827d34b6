"""The road under the car: grade = dz/ds = sin(theta) and |kappa| at the driven distance x.

Both are tabulated by ``pack.pack`` on the track's uniform grid (T_ROAD) and interpolated
linearly; a closed lap wraps x modulo its length. A car with no road (or a flat one) has
P_ROAD_N = 0 and gets exactly (0, 0): the flat model, with no arithmetic on it.
"""

from numba import njit

from .layout import P_ROAD_CLOSED, P_ROAD_DS, P_ROAD_LAP, P_ROAD_N, T_ROAD


@njit(cache=True, inline="always")
def road_at(x, p, tab):
    """(grade, |kappa|) at driven distance x [m]."""
    n = int(p[P_ROAD_N])
    if n == 0:
        return 0.0, 0.0
    lap = p[P_ROAD_LAP]
    if p[P_ROAD_CLOSED] != 0.0:
        s = x % lap
    else:
        s = min(max(x, 0.0), lap)
    u = s / p[P_ROAD_DS]
    i = min(max(int(u), 0), n - 2)
    f = min(max(u - i, 0.0), 1.0)
    grade = tab[T_ROAD, 0, i] + (tab[T_ROAD, 0, i + 1] - tab[T_ROAD, 0, i]) * f
    kappa = tab[T_ROAD, 1, i] + (tab[T_ROAD, 1, i + 1] - tab[T_ROAD, 1, i]) * f
    return grade, kappa
