"""Tyre: longitudinal slip and the Pacejka friction curve (paper section 3.2).

slip is a fraction (the paper writes it in %, the coefficients of Figure 6 take a fraction).
"""

import math

from numba import njit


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
