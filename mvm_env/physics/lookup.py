"""Table lookups of the compiled core.

Piecewise-linear tables (the paper's Simulink look-up tables) are clamped at both ends; x is
padded with +inf past the last point, so a scan of a finite q stops in the table. A scan is
also bounded by the row's length: a q of +inf or NaN gives a non-finite value (which the
integrator reports as a fault), never a read past the array. The inductance
table carries two y rows on one x grid, so one segment search serves L_sr and L_s + L_r.
"""

from numba import njit


@njit(cache=True, inline="always")
def _segment(xs, q):
    """j such that xs[j-1] <= q < xs[j] (1 <= j), or 0 if q <= xs[0]."""
    if q <= xs[0]:
        return 0
    last = xs.shape[0] - 1
    j = 1
    while j < last and q >= xs[j]:
        j += 1
    return j


@njit(cache=True, inline="always")
def interp(tab, k, q):
    """Row 1 of table k at q."""
    xs = tab[k, 0]
    j = _segment(xs, q)
    if j == 0:
        return tab[k, 1, 0]
    f = (q - xs[j - 1]) / (xs[j] - xs[j - 1])
    return tab[k, 1, j - 1] + (tab[k, 1, j] - tab[k, 1, j - 1]) * f


@njit(cache=True, inline="always")
def interp_slope(tab, k, q):
    """Row 1 of table k at q (as interp), and its slope there (0 beyond either end)."""
    xs = tab[k, 0]
    j = _segment(xs, q)
    if j == 0:
        return tab[k, 1, 0], 0.0
    h = xs[j] - xs[j - 1]
    f = (q - xs[j - 1]) / h
    dy = tab[k, 1, j] - tab[k, 1, j - 1]
    return tab[k, 1, j - 1] + dy * f, dy / h


@njit(cache=True, inline="always")
def interp2(tab, k, q):
    """Rows 1 and 2 of table k at q (one segment search)."""
    xs = tab[k, 0]
    j = _segment(xs, q)
    if j == 0:
        return tab[k, 1, 0], tab[k, 2, 0]
    f = (q - xs[j - 1]) / (xs[j] - xs[j - 1])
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
