"""Piecewise-linear lookup, clamped at both ends (the paper's Simulink look-up tables)."""

from numba import njit


@njit(cache=True, inline="always")
def interp(tab, k, q):
    """Value of table k of ``tab`` at q."""
    xs = tab[k, 0]
    ys = tab[k, 1]
    n = xs.shape[0]
    if q <= xs[0]:
        return ys[0]
    for j in range(1, n):
        if q < xs[j]:
            return ys[j - 1] + (ys[j] - ys[j - 1]) * (q - xs[j - 1]) / (xs[j] - xs[j - 1])
    return ys[n - 1]
