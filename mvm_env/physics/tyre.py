"""Tyre: longitudinal slip and the Pacejka friction curve (paper section 3.2).

slip is a fraction (the paper writes it in %, the coefficients of Figure 6 take a fraction),
and lies in [-1, 1]. The kernels evaluate Pacejka from a C1 cubic Hermite table of the exact
curve (the curve is odd in s: TYRE_KNOTS knots on [0, 1], values and exact slopes, built by
``pack``): three libm calls per tyre are most of the cost of a right-hand side, and the
table's error in mu is below 1e-9. ``pack(params, exact_tyre=True)`` makes the kernels use
the formula itself.
"""

import math

import numpy as np
from numba import njit

from .layout import T_TYRE, TYRE_KNOTS
from .lookup import hermite_uniform


@njit(cache=True, inline="always")
def slip(omega, v_s, R, v_eps):
    """Longitudinal slip of a wheel.

    Acceleration (omega R > v_s): (omega R - v_s) / (omega R); deceleration: (omega R - v_s) / v_s.
    Both are (omega R - v_s) / max(omega R, v_s); the floor v_eps keeps it finite at standstill
    (a car at rest with wheels at rest has zero slip and no tyre force).
    """
    u = omega * R
    return (u - v_s) / max(u, v_s, v_eps)


@njit(cache=True, inline="always")
def pacejka(s, c1, c2, c3, c4):
    """mu = F_t / F_n = c1 sin(c2 atan(c3 s - c4 (c3 s - atan(c3 s))))."""
    b = c3 * s
    return c1 * math.sin(c2 * math.atan(b - c4 * (b - math.atan(b))))


@njit(cache=True, inline="always")
def friction_coefficient(s, c1, c2, c3, c4, exact, tab):
    """Pacejka mu at slip s: the formula, or c1 times the tabulated shape sin(c2 atan(...))."""
    if exact:
        return pacejka(s, c1, c2, c3, c4)
    g = hermite_uniform(tab, T_TYRE, TYRE_KNOTS, 0.0, 1.0, abs(s))   # |s| keeps tiny s exact
    return c1 * g if s >= 0.0 else -c1 * g


def shape_table(c2, c3, c4, n=TYRE_KNOTS):
    """Values and slopes of sin(c2 atan(c3 s - c4 (c3 s - atan(c3 s)))) on n knots of [0, 1]."""
    s = np.linspace(0.0, 1.0, n)
    b = c3 * s
    z = b - c4 * (b - np.arctan(b))
    dz = c3 - c4 * (c3 - c3 / (1.0 + b * b))
    g = np.sin(c2 * np.arctan(z))
    dg = np.cos(c2 * np.arctan(z)) * c2 / (1.0 + z * z) * dz
    return g, dg
