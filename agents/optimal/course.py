"""The distance grid of a circuit race: nodes, the road of every step, the fixed speeds.

``course`` splits every lap at its stops into uniform steps <= ds and gives each step its road
(mean grade, rms curvature, head wind of the steady wind plus a known ``gust_head``);
``rest_start`` is the node the rest of a race starts from for a car on the way. The car does
not enter: the grid is the race's (``agents.optimal.quasi_steady`` is the car, the DP of
``agents.optimal.dp`` and the NLP of ``agents.optimal.circuit`` run on this grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.optimal.circuit_spec import CircuitRace, CircuitSpecError
from mvm_env.track import get_track


@dataclass(frozen=True)
class Course:
    """The race on the distance grid: nodes x (N+1), per step ds, grade, |kappa| (rms), head
    wind; fixed: per node the required speed (nan: free); road_id: per step the index of its
    road sample in the (unique) lap arrays, so identical laps share stage costs; n_lap: the
    number of road samples (one lap's steps; every step's, with a known ``gust_head``)."""

    x: np.ndarray
    ds: np.ndarray
    grade: np.ndarray
    kappa: np.ndarray
    w_head: np.ndarray
    fixed: np.ndarray
    road_id: np.ndarray
    n_lap: int


def _road(spec: CircuitRace):
    """(at(u) -> (z, grade, kappa), heading(u)) of the spec's track; the straight: flat."""
    if spec.track == "straight":
        return None
    return get_track(spec.track)


def course(spec: CircuitRace, ds=1.0) -> Course:
    """The distance grid of a race: every lap split at its stops into uniform steps <= ds."""
    if not (math.isfinite(ds) and 0.01 <= ds <= 50.0):
        raise CircuitSpecError(f"ds = {ds!r}: must be in [0.01, 50] m")
    L = spec.lap_length
    cuts = sorted({(s - spec.start_at) % L for s in spec.stops} - {0.0})
    bounds = [0.0] + cuts + [L]
    dsk = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        n = max(1, int(math.ceil((b - a) / ds - 1e-9)))
        dsk.extend([(b - a) / n] * n)
    dsk = np.array(dsk)
    lap_nodes = np.concatenate([[0.0], np.cumsum(dsk)])
    lap_nodes[-1] = L                              # one lap, 0..L
    n_lap = len(lap_nodes) - 1
    sub = (np.arange(8) + 0.5) / 8                  # each step's road: 8 midpoint samples
    x = np.concatenate([lap_nodes[:-1] + k * L for k in range(spec.laps)] + [[spec.distance]])
    track = _road(spec)
    if track is None:
        grade = np.zeros(n_lap)
        kappa = np.zeros(n_lap)
        head = np.zeros(n_lap)
    else:
        u0 = spec.start_at + lap_nodes[:-1]
        u1 = spec.start_at + lap_nodes[1:]
        z0 = np.asarray(track.at(u0)[0])
        z1 = np.asarray(track.at(u1)[0])
        # z(u) is the exact integral of the grade; across the lap line the lap closes
        grade = (z1 - z0) / dsk
        uu = u0[:, None] + dsk[:, None] * sub[None, :]
        k2 = np.asarray(track.at(uu.ravel())[2]).reshape(uu.shape) ** 2
        kappa = np.sqrt(k2.mean(axis=1))
        hd = np.interp(np.mod(uu.ravel(), track.length), track.s,
                       np.unwrap(track.heading)).reshape(uu.shape)
        beta = math.radians(spec.wind_from_deg)
        head = spec.wind_speed * np.sin(beta + hd).mean(axis=1)
    road_id = np.tile(np.arange(n_lap), spec.laps)
    ds_all = np.tile(dsk, spec.laps)
    if spec.gust_head:
        # a head wind known along the race: every step is its own road sample
        gx, gw = (np.asarray(a, float) for a in spec.gust_head)
        extra = np.interp(x[:-1, None] + ds_all[:, None] * sub[None, :], gx, gw).mean(axis=1)
        grade, kappa, head = grade[road_id], kappa[road_id], head[road_id] + extra
        n_lap = len(ds_all)
        road_id = np.arange(n_lap)
    fixed = np.full(len(x), np.nan)
    if spec.start == "standing":
        fixed[0] = 0.0
    if spec.end_stop:
        fixed[-1] = 0.0
    for xs_ in spec.stop_positions():
        fixed[int(np.argmin(np.abs(x - xs_)))] = 0.0
    return Course(x, ds_all, grade, kappa, head, fixed, road_id, n_lap)


def rest_start(cr: Course, x, v, t) -> tuple:
    """(ks, t0): the node the rest of the race starts from for a car at x [m] with speed v
    [m/s] at time t [s] (the next node, or the one before a stop just ahead, so the stop is
    kept) and the time it is reached there at v."""
    ks = int(np.searchsorted(cr.x, x - 1e-9))
    if not (0.0 <= x and ks < len(cr.ds) and math.isfinite(v) and v >= 0.0):
        raise CircuitSpecError(f"solve_from: x = {x!r} m, v = {v!r} m/s: need 0 <= x < "
                               f"{cr.x[-2]:.1f} m and v >= 0")
    if ks > 0 and not np.isnan(cr.fixed[ks]) and x < cr.x[ks] - 1e-6:
        ks -= 1
    return ks, t + (cr.x[ks] - x) / max(v, 0.5)
