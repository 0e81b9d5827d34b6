"""Corners of a closed track from its curvature (for the driver's table).

A corner is a stretch where |kappa| >= k_off (the turn-in to the exit) whose peak reaches k_on
(radius <= 1 / k_on) and that turns the car by at least ``min_turn_deg``; same-direction
stretches closer than ``gap_m`` are one corner (a double apex). On Silesia Ring the defaults
(R <= 100 m peak, R <= 200 m edges, >= 15 deg) give its 7 corners; the kinks of the straights
(R >= 63 m, < 10 deg) are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81  # [m/s^2]


@dataclass(frozen=True)
class Corner:
    name: str
    s_in: float        # [m] lap coordinate of the turn-in
    s_apex: float      # [m] of the tightest point
    s_out: float       # [m] of the exit
    radius: float      # [m] tightest radius
    direction: str     # "left" | "right"
    turn_deg: float    # [deg] heading change through the corner (unsigned)

    def v_grip(self, c1: float, g: float = G) -> float:
        """Speed [m/s] at which the tightest point takes all of the tyre's grip c1 (flat road,
        no drive): v^2 / R = c1 g."""
        return math.sqrt(c1 * g * self.radius)


def find_corners(track, k_on=1 / 100, k_off=1 / 200, min_turn_deg=15.0, gap_m=10.0) -> list:
    """The corners of ``track`` (mvm_env.track.Track), in lap order (see the module doc)."""
    s, k = np.asarray(track.s), np.asarray(track.kappa)
    on = np.abs(k) >= k_off
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)   # [a, b)
    runs = []
    for a, b in zip(starts, ends):
        sign = 1.0 if np.sum(k[a:b]) > 0 else -1.0
        if runs and runs[-1][2] == sign and s[a] - s[runs[-1][1] - 1] < gap_m:
            runs[-1][1] = b                      # same direction, close: one corner
        else:
            runs.append([a, b, sign])
    out = []
    for a, b, sign in runs:
        seg = np.abs(k[a:b])
        if seg.max() < k_on:
            continue
        turn = abs(float(np.trapezoid(k[a:b], s[a:b]))) if b - a > 1 else 0.0
        if math.degrees(turn) < min_turn_deg:
            continue
        i = a + int(np.argmax(seg))
        out.append(Corner(f"C{len(out) + 1}", float(s[a]), float(s[i]), float(s[b - 1]),
                          1.0 / float(abs(k[i])), "left" if sign > 0 else "right",
                          math.degrees(turn)))
    return out
