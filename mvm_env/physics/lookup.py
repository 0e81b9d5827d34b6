"""Table lookups of the compiled core.

Piecewise-linear tables (the paper's Simulink look-up tables) are clamped at both ends; x is
padded with +inf past the last point, so a scan of a finite q stops in the table. A scan is
also bounded by the row's length: a q of +inf or NaN gives a non-finite value (which the
integrator reports as a fault), never a read past the array. The inductance
table carries two y rows on one x grid, so one segment search serves L_sr and L_s + L_r.
"""

from numba import njit


@njit(cache=True, inline="always")
def _segment(tab, k, q):
    """j such that x[j-1] <= q < x[j] (1 <= j), or 0 if q <= x[0], on the x row tab[k, 0]
    (indexed in place: a row view would cost an NRT incref and decref per lookup)."""
    if q <= tab[k, 0, 0]:
        return 0
    last = tab.shape[2] - 1
    j = 1
    while j < last and q >= tab[k, 0, j]:
        j += 1
    return j


@njit(cache=True, inline="always")
def interp(tab, k, q):
    """Row 1 of table k at q."""
    j = _segment(tab, k, q)
    if j == 0:
        return tab[k, 1, 0]
    f = (q - tab[k, 0, j - 1]) / (tab[k, 0, j] - tab[k, 0, j - 1])
    return tab[k, 1, j - 1] + (tab[k, 1, j] - tab[k, 1, j - 1]) * f


@njit(cache=True, inline="always")
def interp_slope(tab, k, q):
    """Row 1 of table k at q (as interp), and its slope there (0 beyond either end)."""
    j = _segment(tab, k, q)
    if j == 0:
        return tab[k, 1, 0], 0.0
    h = tab[k, 0, j] - tab[k, 0, j - 1]
    f = (q - tab[k, 0, j - 1]) / h
    dy = tab[k, 1, j] - tab[k, 1, j - 1]
    return tab[k, 1, j - 1] + dy * f, dy / h


@njit(cache=True, inline="always")
def interp2(tab, k, q):
    """Rows 1 and 2 of table k at q (one segment search)."""
    j = _segment(tab, k, q)
    if j == 0:
        return tab[k, 1, 0], tab[k, 2, 0]
    f = (q - tab[k, 0, j - 1]) / (tab[k, 0, j] - tab[k, 0, j - 1])
    y1 = tab[k, 1, j - 1] + (tab[k, 1, j] - tab[k, 1, j - 1]) * f
    y2 = tab[k, 2, j - 1] + (tab[k, 2, j] - tab[k, 2, j - 1]) * f
    return y1, y2


@njit(cache=True, inline="always")
def hermite_uniform(tab, k, n, lo, hi, q):
    """C1 cubic Hermite interpolation of values tab[k, 0, :n] and slopes tab[k, 1, :n] given
    on n uniform knots over [lo, hi]; q is clamped to [lo, hi]."""
    h = (hi - lo) / (n - 1)
    if not q > lo:              # also NaN: a knot index must stay in range
        q = lo
    u = (min(q, hi) - lo) / h
    i = min(int(u), n - 2)
    t = u - i
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * tab[k, 0, i] + (t3 - 2.0 * t2 + t) * h * tab[k, 1, i]
            + (-2.0 * t3 + 3.0 * t2) * tab[k, 0, i + 1] + (t3 - t2) * h * tab[k, 1, i + 1])
