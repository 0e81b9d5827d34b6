"""The road: a Track is elevation, grade and curvature on a uniform grid of driven distance.

This module sits below the physics layer (it imports only numpy and scipy). A ``Track`` is
built once, from a track file or from arrays, and is immutable afterwards:

- ``s``: uniform grid of driven distance along the road [m], ``s[0] = 0``, ``s[-1] = length``,
  spacing ``ds = length / (n - 1)`` (the target spacing, 1 m by default, rounded so that the
  grid ends exactly at the lap length).
- ``z`` [m], ``grade`` = dz/ds [-] (= sin(theta): s is distance along the road, not in plan),
  ``kappa`` [1/m] (path curvature, positive turning left), ``heading`` [rad] (direction of
  travel in plan, counter-clockwise from east), ``east``, ``north`` [m] (plan view of the
  smoothed path, local frame, start at 0, 0).

Identities the physics relies on (exact up to float rounding, checked when a Track is made):
``z == z[0] + cumtrapz(grade, s)`` and ``heading == heading[0] + cumtrapz(kappa, s)``. On a
closed track the lap closes: ``z[-1] == z[0]`` exactly, and the total heading change over the
lap is reported (it is 2*pi times the winding number of the smoothed path; not forced).

Smoothing (survey data is noisy at 1 m spacing): a Gaussian filter on the uniform grid,
periodic (``mode='wrap'``) on a closed track, so nothing happens at the lap line, and with
``mode='nearest'`` padding on an open one. The elevation's length scale ``smoothing_m`` is the
Gaussian's standard deviation sigma [m] (default 10 m; the half-amplitude cutoff wavelength is
2*pi*sigma / sqrt(2 ln 2) = 5.34 sigma, about 53 m). The grade is what is smoothed (raw
interval grades, then the filter), and z is its integral. The plan-view path is smoothed
through its unit tangent vector with ``path_smoothing_m`` (default sigma = 3 m); heading is
the angle of the smoothed tangent and kappa its derivative along s. See docs/tracks.md.

File layouts (detected from the header; see :func:`load_track`): the Shell Eco-marathon
track file, a latitude/longitude/altitude CSV, and a plain s/z[/kappa] table.

``python -m mvm_env.track [NAME_OR_FILE] --out DIR`` prints a summary and writes plots and a
CSV of the smoothed track.
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import math
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

__all__ = ["BUILTIN_TRACKS", "Track", "TrackError", "TrackWarning", "builtin", "get_track",
           "load_track", "plan_crossings", "DEFAULT_SMOOTHING_M", "DEFAULT_PATH_SMOOTHING_M",
           "DEFAULT_DS"]

#: Names accepted by :func:`builtin` and :func:`get_track`.
BUILTIN_TRACKS = ("straight", "silesia_ring_2025", "lusail_international")

#: Elevation smoothing: Gaussian sigma along s [m].
DEFAULT_SMOOTHING_M = 10.0
#: Plan-view (heading, curvature) smoothing: Gaussian sigma along s [m].
DEFAULT_PATH_SMOOTHING_M = 3.0
#: Target grid spacing [m].
DEFAULT_DS = 1.0

# --- the rules a track file must satisfy (docs/tracks.md, "Errors") -------------------------
MIN_POINTS = 10             # data rows after parsing
MAX_STEP_M = 25.0           # largest distance between consecutive points
JUMP_FACTOR = 5.0           # plan-view move allowed: JUMP_FACTOR * distance step + JUMP_SLACK_M
JUMP_SLACK_M = 5.0
MAX_GRADE = 0.30            # largest |dz| / ds between raw points ...
GRADE_MIN_STEP_M = 0.5      # ... that are farther apart than this
MAX_KAPPA = 0.5             # largest |kappa| in a table [1/m] (radius 2 m)
CLOSE_GAP_M = 15.0          # closed=None: closed iff first and last point this close in plan
CLOSE_SLOPE_M = 10.0        # closing a lap: the grade across the gap is that of this much road
MAX_DS_M = 25.0             # largest grid spacing accepted
EARTH_RADIUS_M = 6371008.8  # mean Earth radius (IUGG), for the local equirectangular projection
CROSS_WINDOW_M = 30.0       # plan-view crossings of road closer than this along s are not counted

_SILESIA_SOURCE = (
    "builtin: Shell Eco-marathon Europe 2025 circuit at Silesia Ring (Kamien Slaski, Poland), "
    "lap from the lap line; data/silesia_ring.csv of schto173/ecomarathon_strategy_sim, "
    "MIT License, Copyright (c) 2026 Tom Schmitz (see mvm_env/data/tracks/NOTICE.md)")
_LUSAIL_SOURCE = (
    "builtin: Lusail International Circuit (Qatar), F1 layout, plan view only (flat at 5 m), "
    "rounded and resampled at 1 m by benchmarks/build_lusail_track.py; circuits/qa-2004.geojson "
    "of bacinger/f1-circuits, MIT License, Copyright (c) 2019-2022 Tomislav Bacinger (see "
    "mvm_env/data/tracks/NOTICE.md)")
_STRAIGHT_SOURCE = "builtin: straight flat road (the paper's test bench)"
#: the packaged track files' source lines
_FILE_SOURCES = {"silesia_ring_2025": _SILESIA_SOURCE, "lusail_international": _LUSAIL_SOURCE}


class TrackError(ValueError):
    """A bad track file or argument; the message names the file, line, column and the rule."""


class TrackWarning(UserWarning):
    """A track that loads but may not be what its file meant: its plan view crosses itself.

    A warning, not an error: a figure-eight circuit crosses itself over a bridge (Suzuka), and
    the physics follows grade and curvature along s only; two laps in one file or glitched
    positions cross too.
    """


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _cumtrapz(y: np.ndarray, dx: float) -> np.ndarray:
    """Cumulative trapezoid on a uniform grid, starting at 0."""
    out = np.empty_like(y)
    out[0] = 0.0
    np.cumsum(0.5 * dx * (y[1:] + y[:-1]), out=out[1:])
    return out


def _v(x) -> str:
    """A number for a message: 40.0, not np.float64(40.0)."""
    return repr(float(x))


def _wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _nodes_from_intervals(g: np.ndarray, closed: bool) -> np.ndarray:
    """Node values from interval values: mean of the two neighbouring intervals.

    closed: g has m intervals of a periodic grid with m unique nodes -> m node values.
    open: g has n-1 intervals -> n node values, the end nodes take their one interval.
    """
    if closed:
        return 0.5 * (np.roll(g, 1) + g)
    out = np.empty(g.size + 1)
    out[0], out[-1] = g[0], g[-1]
    out[1:-1] = 0.5 * (g[:-1] + g[1:])
    return out


def _smooth(y: np.ndarray, sigma_m: float, ds: float, closed: bool) -> np.ndarray:
    if sigma_m <= 0.0:
        return y.copy()
    return gaussian_filter1d(y, sigma_m / ds, mode="wrap" if closed else "nearest")


def _check_length_arg(name: str, value, *, allow_zero: bool, upper: float | None = None,
                      where: str = "argument") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TrackError(f"{where} {name}={value!r}: must be a number") from None
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if ok and upper is not None:
        ok = v <= upper
    if not ok:
        rng = ">= 0" if allow_zero else "> 0"
        if upper is not None:
            rng += f" and <= {upper:g}"
        raise TrackError(f"{where} {name}={value!r}: must be a finite length in metres {rng}")
    return v


# --------------------------------------------------------------------------------------------
# Track
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Track:
    """A road: elevation, grade, curvature and heading on a uniform grid of driven distance.

    Build one with :meth:`straight`, :meth:`from_arrays`, :func:`load_track`,
    :func:`builtin` or :func:`get_track`; the constructor checks the invariants.
    """

    name: str
    source: str
    closed: bool
    s: np.ndarray
    z: np.ndarray
    grade: np.ndarray
    kappa: np.ndarray
    heading: np.ndarray
    east: np.ndarray
    north: np.ndarray
    smoothing_m: float
    #: plan-view smoothing sigma [m] (0 when curvature was given, not derived from a path)
    path_smoothing_m: float = 0.0
    #: closed laps: elevation mismatch at the lap line removed (linearly over the lap) [m]
    z_drift_m: float = 0.0

    def __post_init__(self):
        arrays = ("s", "z", "grade", "kappa", "heading", "east", "north")
        for f in arrays:
            a = np.asarray(getattr(self, f), dtype=np.float64)
            if a.ndim != 1:
                raise TrackError(f"Track {self.name!r}: {f} must be 1-D, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                i = int(np.flatnonzero(~np.isfinite(a))[0])
                raise TrackError(f"Track {self.name!r}: {f}[{i}] = {_v(a[i])}: must be finite")
            object.__setattr__(self, f, _readonly(a))
        n = self.s.size
        for f in arrays[1:]:
            if getattr(self, f).size != n:
                raise TrackError(f"Track {self.name!r}: {f} has {getattr(self, f).size} points, "
                                 f"s has {n}; all arrays must have the same length")
        if n < 2:
            raise TrackError(f"Track {self.name!r}: s has {n} points, at least 2 are needed")
        length = float(self.s[-1])
        ds = length / (n - 1) if n > 1 else 0.0
        if self.s[0] != 0.0 or not length > 0.0 or not np.allclose(
                np.diff(self.s), ds, rtol=1e-9, atol=1e-12 * length):
            raise TrackError(f"Track {self.name!r}: s must be a uniform grid from 0 to the "
                             f"length; got s[0]={self.s[0]!r}, s[-1]={length!r}")
        tol_z = 1e-9 * max(1.0, float(np.max(np.abs(self.z))))
        if np.max(np.abs(self.z - self.z[0] - _cumtrapz(self.grade, ds))) > tol_z * n:
            raise TrackError(f"Track {self.name!r}: z must equal z[0] + cumulative trapezoid "
                             "of grade")
        if np.max(np.abs(self.heading - self.heading[0] - _cumtrapz(self.kappa, ds))) > 1e-9 * n:
            raise TrackError(f"Track {self.name!r}: heading must equal heading[0] + cumulative "
                             "trapezoid of kappa")
        if self.closed and self.z[-1] != self.z[0]:
            raise TrackError(f"Track {self.name!r}: closed lap must have z[-1] == z[0], got "
                             f"{self.z[-1]!r} and {self.z[0]!r}")
        object.__setattr__(self, "closed", bool(self.closed))
        object.__setattr__(self, "smoothing_m", float(self.smoothing_m))
        object.__setattr__(self, "path_smoothing_m", float(self.path_smoothing_m))
        object.__setattr__(self, "z_drift_m", float(self.z_drift_m))

    # --- properties ---------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Lap (closed) or road (open) length [m]."""
        return float(self.s[-1])

    @property
    def n(self) -> int:
        """Number of grid points (a closed lap's last point is its first again)."""
        return int(self.s.size)

    @property
    def ds(self) -> float:
        """Grid spacing [m]."""
        return self.length / (self.n - 1)

    @property
    def flat(self) -> bool:
        """True iff grade and curvature are exactly zero everywhere."""
        return not (np.any(self.grade) or np.any(self.kappa))

    @property
    def heading_change(self) -> float:
        """heading[-1] - heading[0] [rad]; about +-2*pi for a closed lap."""
        return float(self.heading[-1] - self.heading[0])

    @property
    def min_radius(self) -> float:
        """Tightest corner radius 1 / max|kappa| [m] (inf on a straight)."""
        k = float(np.max(np.abs(self.kappa)))
        return math.inf if k == 0.0 else 1.0 / k

    # --- queries -------------------------------------------------------------------------
    def _position(self, s):
        x = np.asarray(s, dtype=np.float64)
        length = self.length
        if self.closed:
            x = np.mod(x, length)
        else:
            x = np.clip(x, 0.0, length)
        return x

    def at(self, s):
        """(z, grade, kappa) at driven distance ``s`` [m] (scalar or array).

        ``s`` wraps modulo the length on a closed track and is clamped to [0, length] on an
        open one. grade and kappa are interpolated linearly between grid points; z is the
        exact integral of that piecewise-linear grade (equal to ``z`` at the grid points and
        within ds^2 * |d grade| / 8 of linear interpolation between them), so that
        dz/ds == grade holds everywhere, not only on average.
        """
        x = self._position(s)
        ds = self.ds
        u = x / ds
        i = np.clip(np.floor(u).astype(np.int64), 0, self.n - 2)
        t = u - i
        g0 = self.grade[i]
        g1 = self.grade[i + 1]
        grade = g0 + t * (g1 - g0)
        z = self.z[i] + ds * t * (g0 + 0.5 * t * (g1 - g0))
        k0 = self.kappa[i]
        kappa = k0 + t * (self.kappa[i + 1] - k0)
        if np.ndim(x) == 0:
            return float(z), float(grade), float(kappa)
        return z, grade, kappa

    def laps(self, x):
        """(lap index, distance into the lap) for driven distance ``x`` [m].

        closed: (x // length, x % length); open: (0, x).
        """
        xa = np.asarray(x, dtype=np.float64)
        if self.closed:
            lap = np.floor_divide(xa, self.length)
            d = np.mod(xa, self.length)
        else:
            lap = np.zeros_like(xa)
            d = xa
        if np.ndim(xa) == 0:
            return int(lap), float(d)
        return lap.astype(np.int64), d

    def describe(self) -> str:
        """A short multi-line summary."""
        lines = [f"{self.name}: {'closed lap' if self.closed else 'open road'}, "
                 f"{self.length:.2f} m ({self.n} grid points, ds = {self.ds:.4f} m)",
                 f"  source: {self.source}"]
        span = float(np.ptp(self.z))
        gmax = float(np.max(np.abs(self.grade)))
        ig = int(np.argmax(np.abs(self.grade)))
        lines.append(f"  elevation: {self.z.min():.2f} .. {self.z.max():.2f} m "
                     f"(span {span:.2f} m); max |grade| {100 * gmax:.2f} % at s = "
                     f"{self.s[ig]:.0f} m (smoothing sigma {self.smoothing_m:g} m)")
        if self.closed and self.z_drift_m != 0.0:
            lines.append(f"  lap closure: elevation mismatch {self.z_drift_m:+.4f} m at the lap "
                         "line removed linearly over the lap")
        if np.any(self.kappa):
            ik = int(np.argmax(np.abs(self.kappa)))
            turn = "left" if self.kappa[ik] > 0 else "right"
            lines.append(f"  curvature: min corner radius {self.min_radius:.1f} m ({turn}) at "
                         f"s = {self.s[ik]:.0f} m (path smoothing sigma "
                         f"{self.path_smoothing_m:g} m)")
        else:
            lines.append("  curvature: none (straight)")
        dh = self.heading_change
        head = f"  heading: total change {dh:+.4f} rad ({dh / (2 * math.pi):+.4f} turns)"
        if self.closed:
            gap = math.hypot(self.east[-1] - self.east[0], self.north[-1] - self.north[0])
            head += f"; plan view closes within {gap:.2f} m"
        lines.append(head)
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Track(name={self.name!r}, length={self.length:.2f}, closed={self.closed}, "
                f"n={self.n})")

    # --- constructors --------------------------------------------------------------------
    @classmethod
    def straight(cls, length: float = 2000.0, name: str = "straight") -> Track:
        """A flat, open, straight road: grade and kappa exactly 0 (the paper's test bench)."""
        length = _check_length_arg("length", length, allow_zero=False,
                                   where="Track.straight:")
        n = max(int(round(length / DEFAULT_DS)), 1) + 1
        s = np.linspace(0.0, length, n)
        zero = np.zeros(n)
        return cls(name=name, source=_STRAIGHT_SOURCE, closed=False, s=s, z=zero, grade=zero,
                   kappa=zero, heading=zero, east=s, north=zero, smoothing_m=0.0)

    @classmethod
    def from_arrays(cls, s, z, kappa=None, *, name: str = "track", source: str = "arrays",
                    closed: bool = False, smoothing_m: float = DEFAULT_SMOOTHING_M,
                    ds: float = DEFAULT_DS, length: float | None = None) -> Track:
        """A Track from samples of elevation (and optionally curvature) against distance.

        ``s`` must increase strictly (it is shifted to start at 0). ``z`` is smoothed with
        ``smoothing_m`` (Gaussian sigma [m]; 0 = no smoothing); ``kappa`` [1/m] is taken as
        given (interpolated, not smoothed), 0 if None. ``closed``: the lap's length is
        ``length`` if given (the road then returns from the last sample to the first),
        else the last sample is the lap line again (its z should equal the first; any
        mismatch is removed linearly over the lap).
        """
        where = "Track.from_arrays"
        cols = {"s": np.asarray(s, dtype=np.float64), "z": np.asarray(z, dtype=np.float64)}
        if kappa is not None:
            cols["kappa"] = np.asarray(kappa, dtype=np.float64)
        for k, a in cols.items():
            if a.ndim != 1 or a.size != cols["s"].size:
                raise TrackError(f"{where}: {k} must be 1-D with as many points as s "
                                 f"({cols['s'].size}), got shape {a.shape}")
        loc = _Locator(where)
        _check_finite(loc, cols)
        _check_count(loc, cols["s"].size)
        s0 = cols["s"] - cols["s"][0]
        _check_distance(loc, s0 + cols["s"][0], "s")
        _check_grade(loc, s0, cols["z"], "z")
        if "kappa" in cols:
            _check_kappa(loc, cols["kappa"], "kappa")
        lap = None
        if closed:
            lap = float(s0[-1])
            if length is not None:
                lap = _check_length_arg("length", length, allow_zero=False, where=where + ":")
                if lap < s0[-1]:
                    raise TrackError(f"{where}: length={length!r} is shorter than the span of s "
                                     f"({s0[-1]:g} m); it must be >= that")
                if lap - s0[-1] > MAX_STEP_M:
                    raise TrackError(f"{where}: length={length!r} leaves a gap of "
                                     f"{lap - s0[-1]:g} m back to the start; at most "
                                     f"{MAX_STEP_M:g} m is allowed")
        return _build(name=name, source=source, closed=bool(closed), s_raw=s0, z_raw=cols["z"],
                      kappa_raw=cols.get("kappa"), lap_length=lap, smoothing_m=smoothing_m,
                      path_smoothing_m=0.0, ds=ds, where=where)

    @classmethod
    def builtin(cls, name: str, **options) -> Track:
        """Same as :func:`builtin`."""
        return builtin(name, **options)


# --------------------------------------------------------------------------------------------
# building a Track from raw samples
# --------------------------------------------------------------------------------------------

def plan_crossings(s, east, north, closed: bool, window: float = CROSS_WINDOW_M) -> np.ndarray:
    """Where a plan-view path crosses itself: (k, 2) distances s [m] of the two passes of each
    crossing (k = 0: none), sorted.

    The path's pieces between consecutive points are tested pairwise, but only pairs whose
    midpoints are within the longest piece (a k-d tree; a few ms for 5000 points) and that are
    more than ``window`` [m] apart along s (around the lap line too on a closed track, where an
    integrated path may not meet its start exactly).
    """
    s = np.asarray(s, float)
    p = np.column_stack([np.asarray(east, float), np.asarray(north, float)])
    a, b = p[:-1], p[1:]
    reach = float(np.max(np.hypot(*(b - a).T))) * (1.0 + 1e-9)
    pairs = cKDTree(0.5 * (a + b)).query_pairs(reach, output_type="ndarray")
    if pairs.size == 0 or not reach > 0.0:
        return np.zeros((0, 2))
    i, j = pairs.min(axis=1), pairs.max(axis=1)
    sep = s[j] - s[i]
    if closed:
        sep = np.minimum(sep, s[-1] - sep)
    i, j = i[sep > window], j[sep > window]

    def side(p0, p1, q):      # > 0: q left of p0 -> p1
        return ((p1[:, 0] - p0[:, 0]) * (q[:, 1] - p0[:, 1])
                - (p1[:, 1] - p0[:, 1]) * (q[:, 0] - p0[:, 0]))

    d1, d2 = side(a[i], b[i], a[j]), side(a[i], b[i], b[j])
    d3, d4 = side(a[j], b[j], a[i]), side(a[j], b[j], b[i])
    hit = (d1 * d2 <= 0.0) & (d3 * d4 <= 0.0) & ~((d1 == 0.0) & (d2 == 0.0))
    i, j, d1, d2, d3, d4 = i[hit], j[hit], d1[hit], d2[hit], d3[hit], d4[hit]
    s_i = s[i] + d3 / (d3 - d4) * (s[i + 1] - s[i])
    s_j = s[j] + d1 / (d1 - d2) * (s[j + 1] - s[j])
    out = np.column_stack([s_i, s_j])
    out = out[np.argsort(out[:, 0], kind="stable")]
    if len(out) > 1:          # one crossing at a shared point shows in two or more pairs
        keep = np.ones(len(out), bool)
        keep[1:] = np.any(np.abs(np.diff(out, axis=0)) > 1e-6 + 1e-9 * s[-1], axis=1)
        out = out[keep]
    return out


def _warn_crossings(where, s, east, north, closed) -> None:
    cross = plan_crossings(s, east, north, closed)
    if len(cross):
        more = f" (and {len(cross) - 1} more)" if len(cross) > 1 else ""
        warnings.warn(f"{where}: the plan view crosses itself at s = {cross[0, 0]:.1f} m and "
                      f"s = {cross[0, 1]:.1f} m{more}; fine for a figure-eight circuit over a "
                      "bridge (the physics follows grade and curvature along s), else check the "
                      "file (two laps in one, swapped or glitched positions)", TrackWarning,
                      stacklevel=3)


def _build(*, name, source, closed, s_raw, z_raw, kappa_raw=None, east_raw=None,
           north_raw=None, lap_length=None, smoothing_m, path_smoothing_m, ds, where) -> Track:
    """Resample onto the uniform grid, smooth, integrate. s_raw starts at 0."""
    smoothing_m = _check_length_arg("smoothing_m", smoothing_m, allow_zero=True,
                                    where=where + ":")
    path_smoothing_m = _check_length_arg("path_smoothing_m", path_smoothing_m, allow_zero=True,
                                         where=where + ":")
    ds_target = _check_length_arg("ds", ds, allow_zero=False, upper=MAX_DS_M, where=where + ":")
    length = float(lap_length) if closed else float(s_raw[-1])
    intervals = max(int(round(length / ds_target)), 4 if closed else 1)
    n = intervals + 1
    s = np.linspace(0.0, length, n)
    h = length / intervals

    # raw samples on the grid; a closed lap gets its closing point at s = length
    def on_grid(v, closing_value):
        if closed and s_raw[-1] < length:
            return np.interp(s, np.append(s_raw, length), np.append(v, closing_value))
        return np.interp(s, s_raw, v)

    # --- elevation: interval grades -> node grades -> smoothed -> integrated ------------
    # closed: the road from the last sample on to the lap line continues with the mean grade
    # of the CLOSE_SLOPE_M on either side of the line; the mismatch z(length) - z(0) that is
    # left (survey drift) is removed by subtracting the mean grade, i.e. linearly over the
    # lap, so that the lap closes.
    z_close = z_raw[-1]
    if closed and s_raw[-1] < length:
        w = min(CLOSE_SLOPE_M, 0.25 * float(s_raw[-1]))
        slope = ((np.interp(w, s_raw, z_raw) - z_raw[0])
                 + (z_raw[-1] - np.interp(s_raw[-1] - w, s_raw, z_raw))) / (2.0 * w)
        z_close = z_raw[-1] + slope * (length - s_raw[-1])
    zg = on_grid(z_raw, z_close)
    drift = float(zg[-1] - zg[0]) if closed else 0.0
    g = np.diff(zg) / h
    if closed:
        g -= g.mean()
    G = _smooth(_nodes_from_intervals(g, closed), smoothing_m, h, closed)
    if closed:
        G -= G.mean()
        grade = np.append(G, G[0])
    else:
        grade = G
    cum = _cumtrapz(grade, h)
    ref = zg - drift * s / length if closed else zg
    m = n - 1 if closed else n
    z = cum + float(np.mean(ref[:m] - cum[:m]))
    if closed:
        z[-1] = z[0]  # equal to rounding already (the grade's lap mean is 0)

    # --- plan view -------------------------------------------------------------------------
    if east_raw is not None:
        eg = on_grid(east_raw, east_raw[0])
        ng = on_grid(north_raw, north_raw[0])
        te = _nodes_from_intervals(np.diff(eg) / h, closed)
        tn = _nodes_from_intervals(np.diff(ng) / h, closed)
        te = _smooth(te, path_smoothing_m, h, closed)
        tn = _smooth(tn, path_smoothing_m, h, closed)
        mag = np.hypot(te, tn)
        if np.min(mag) < 0.2:
            i = int(np.argmin(mag))
            raise TrackError(f"{where}: the plan-view path at s = {s[i]:.1f} m doubles back on "
                             f"itself within the path smoothing (sigma {path_smoothing_m:g} m); "
                             "use a smaller path_smoothing_m or check the positions there")
        hd = np.arctan2(tn, te)
        if closed:
            dh = _wrap_angle(np.roll(hd, -1) - hd)        # m intervals, periodic
            k = _nodes_from_intervals(dh, True) / h
            kappa = np.append(k, k[0])
        else:
            dh = _wrap_angle(np.diff(hd))
            kappa = _nodes_from_intervals(dh, False) / h
        heading = hd[0] + _cumtrapz(kappa, h)
        psm = path_smoothing_m
    else:
        kappa = np.zeros(n) if kappa_raw is None else on_grid(kappa_raw, kappa_raw[0])
        heading = _cumtrapz(kappa, h)
        psm = 0.0
    east = _cumtrapz(np.cos(heading), h)
    north = _cumtrapz(np.sin(heading), h)
    _warn_crossings(where, s, east, north, closed)
    return Track(name=name, source=source, closed=closed, s=s, z=z, grade=grade, kappa=kappa,
                 heading=heading, east=east, north=north, smoothing_m=smoothing_m,
                 path_smoothing_m=psm, z_drift_m=drift)


# --------------------------------------------------------------------------------------------
# checks on raw samples (shared by the file loader and from_arrays)
# --------------------------------------------------------------------------------------------

class _Locator:
    """Says where a sample came from: 'file: line L, column C' or 'from_arrays: C[i]'."""

    def __init__(self, label: str, lines=None, names=None):
        self.label = label
        self.lines = lines
        self.names = names or {}

    def col(self, key: str) -> str:
        return self.names.get(key, key)

    def __call__(self, i: int, key: str) -> str:
        if self.lines is None:
            return f"{self.label}: {self.col(key)}[{i}]"
        return f"{self.label}: line {self.lines[i]}, column '{self.col(key)}'"

    def line(self, i: int) -> str:
        return f"line {self.lines[i]}" if self.lines is not None else f"index {i}"


def _check_finite(loc: _Locator, cols: dict) -> None:
    for key, a in cols.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            i = int(bad[0])
            raise TrackError(f"{loc(i, key)}: value {_v(a[i])} is not a finite number; every "
                             "cell must be a finite number")


def _check_count(loc: _Locator, n: int) -> None:
    if n < MIN_POINTS:
        span = (f" (lines {loc.lines[0]}-{loc.lines[-1]})" if loc.lines is not None and n
                else "")
        raise TrackError(f"{loc.label}: only {n} data points{span}; at least {MIN_POINTS} "
                         "are needed")


def _check_distance(loc: _Locator, d: np.ndarray, key: str) -> None:
    step = np.diff(d)
    bad = np.flatnonzero(~(step > 0.0))
    if bad.size:
        i = int(bad[0]) + 1
        raise TrackError(f"{loc(i, key)}: value {_v(d[i])} after {_v(d[i - 1])} "
                         f"({loc.line(i - 1)}); the distance must increase strictly")
    bad = np.flatnonzero(step > MAX_STEP_M)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrackError(f"{loc(i, key)}: value {_v(d[i])} after {_v(d[i - 1])} "
                         f"({loc.line(i - 1)}) is a jump of {step[i - 1]:.3f} m; consecutive "
                         f"points may be at most {MAX_STEP_M:g} m apart")


def _check_positions(loc: _Locator, d, east, north, keys) -> None:
    move = np.hypot(np.diff(east), np.diff(north))
    allowed = JUMP_FACTOR * np.diff(d) + JUMP_SLACK_M
    bad = np.flatnonzero(move > allowed)
    if bad.size:
        i = int(bad[0]) + 1
        cols = "/".join(f"'{loc.col(k)}'" for k in keys)
        where = (f"{loc.label}: line {loc.lines[i]}, columns {cols}" if loc.lines is not None
                 else f"{loc.label}: index {i}, {cols}")
        raise TrackError(f"{where}: position jumps {move[i - 1]:.2f} m from {loc.line(i - 1)} "
                         f"for a distance step of {np.diff(d)[i - 1]:.3f} m; at most "
                         f"{JUMP_FACTOR:g} x step + {JUMP_SLACK_M:g} m = {allowed[i - 1]:.2f} m "
                         "is allowed")


def _check_grade(loc: _Locator, d, z, key: str) -> None:
    step = np.diff(d)
    dz = np.diff(z)
    with np.errstate(divide="ignore", invalid="ignore"):
        gr = np.abs(dz) / step
    bad = np.flatnonzero((step > GRADE_MIN_STEP_M) & (gr > MAX_GRADE))
    if bad.size:
        i = int(bad[0]) + 1
        raise TrackError(f"{loc(i, key)}: value {_v(z[i])} after {_v(z[i - 1])} "
                         f"({loc.line(i - 1)}) over {step[i - 1]:.3f} m is a grade of "
                         f"{100 * gr[i - 1]:.1f} %; at most {100 * MAX_GRADE:g} % is allowed "
                         f"between points more than {GRADE_MIN_STEP_M:g} m apart")


def _check_kappa(loc: _Locator, k, key: str) -> None:
    bad = np.flatnonzero(np.abs(k) > MAX_KAPPA)
    if bad.size:
        i = int(bad[0])
        raise TrackError(f"{loc(i, key)}: curvature {_v(k[i])} 1/m; |kappa| must be at most "
                         f"{MAX_KAPPA:g} 1/m (radius >= {1 / MAX_KAPPA:g} m)")


def _check_range(loc: _Locator, a, key: str, lo: float, hi: float, what: str) -> None:
    bad = np.flatnonzero((a < lo) | (a > hi))
    if bad.size:
        i = int(bad[0])
        raise TrackError(f"{loc(i, key)}: value {_v(a[i])}; {what} must be within "
                         f"[{lo:g}, {hi:g}] degrees")


# --------------------------------------------------------------------------------------------
# track files
# --------------------------------------------------------------------------------------------

_UNIT_RE = re.compile(r"^(.*?)\s*[\(\[]\s*([^\)\]]*?)\s*[\)\]]\s*$")
_METRES = {"m", "metre", "metres", "meter", "meters"}
_DEGREES = {"deg", "degree", "degrees", "°"}
_PER_METRE = {"1/m", "m^-1", "m-1", "rad/m", "1 / m"}

# layout (a): the Shell Eco-marathon track file
_SEM = {"dist": ("distance from lap line",), "z": ("elevation",), "utmx": ("utmx",),
        "utmy": ("utmy",), "lon": ("longx",), "lat": ("laty",)}
# layout (b): latitude / longitude / altitude
_LAT = ("lat", "latitude", "laty", "lat_deg", "latitude_deg")
_LON = ("lon", "lng", "long", "longitude", "longx", "lon_deg", "longitude_deg")
_ALT = ("alt", "altitude", "elevation", "elev", "ele", "z", "height", "alt_m", "altitude_m",
        "elevation_m")
# layout (c): plain table
_S = ("s", "distance", "dist", "s_m", "distance_m")
_Z = ("z", "elevation", "elev", "ele", "alt", "altitude", "height", "z_m", "elevation_m")
_K = ("kappa", "curvature", "k", "curv")

_UNITS = {"dist": _METRES, "z": _METRES, "utmx": _METRES, "utmy": _METRES, "lat": _DEGREES,
          "lon": _DEGREES, "s": _METRES, "kappa": _PER_METRE}

ACCEPTED_HEADERS = (
    "(a) Shell Eco-marathon track file: 'Distance from Lap Line (m)', 'Elevation (m)', "
    "'UTMX', 'UTMY' (or 'LongX', 'LatY'); "
    f"(b) latitude {'/'.join(_LAT[:2])}, longitude {'/'.join(_LON[:4])} and altitude "
    f"{'/'.join(_ALT[:6])} columns; "
    f"(c) plain table: distance {'/'.join(_S[:2])}, elevation {'/'.join(_Z[:2])} "
    f"[, curvature {'/'.join(_K[:2])}] (metres, 1/m); names are case-insensitive and may carry "
    "a unit in brackets, e.g. 'Elevation (m)'")


def _split_unit(name: str) -> tuple[str, str | None]:
    m = _UNIT_RE.match(name)
    if m:
        return m.group(1).strip().lower(), m.group(2).strip().lower()
    return name.strip().lower(), None


def _find(label, keys, header, candidates, role) -> int | None:
    hits = [j for j, k in enumerate(keys) if k in candidates]
    if len(hits) > 1:
        names = ", ".join(f"'{header[j]}'" for j in hits)
        raise TrackError(f"{label}: line 1: columns {names} all name the {role}; keep one")
    return hits[0] if hits else None


def _read_rows(path_label: str, text: str):
    """Header (list of names, its line number) and data rows [(line number, cells)]."""
    lines = text.splitlines()
    header = None
    rows = []
    delim = ","
    for ln, raw in enumerate(lines, start=1):
        line = raw.strip()
        if ln == 1:
            line = line.lstrip("\ufeff")
        if not line or line.startswith("#"):
            continue
        if header is None:
            for d in (",", ";", "\t"):
                if d in line:
                    delim = d
                    break
            header = ([c.strip() for c in next(csv.reader([line], delimiter=delim))], ln)
            continue
        rows.append((ln, [c.strip() for c in next(csv.reader([line], delimiter=delim))]))
    if header is None:
        raise TrackError(f"{path_label}: line 1: the file is empty; it needs a header row. "
                         f"Accepted: {ACCEPTED_HEADERS}")
    return header, rows, delim


def _numeric(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _parse_columns(label, header, header_line, rows, wanted: dict):
    """wanted: key -> column index. Returns ({key: array}, line numbers)."""
    out = {k: np.empty(len(rows)) for k in wanted}
    lines = np.empty(len(rows), dtype=np.int64)
    for r, (ln, cells) in enumerate(rows):
        lines[r] = ln
        for key, j in wanted.items():
            if j >= len(cells):
                raise TrackError(f"{label}: line {ln}, column '{header[j]}': the row has only "
                                 f"{len(cells)} cells; every row needs a value in each of the "
                                 f"{len(header)} header columns")
            cell = cells[j]
            if cell == "":
                raise TrackError(f"{label}: line {ln}, column '{header[j]}': empty cell; every "
                                 "cell must be a finite number")
            try:
                v = float(cell)
            except ValueError:
                raise TrackError(f"{label}: line {ln}, column '{header[j]}': value {cell!r} is "
                                 "not a number; every cell must be a finite number") from None
            if not math.isfinite(v):
                raise TrackError(f"{label}: line {ln}, column '{header[j]}': value {cell!r} is "
                                 "not a finite number; every cell must be a finite number")
            out[key][r] = v
    return out, lines


@dataclass(frozen=True)
class _Table:
    """A track file's header row and data rows, before the layout picks its columns."""

    label: str
    header: list          # column names as written
    header_line: int
    rows: list            # [(line number, cells)]
    keys: list            # column names in lower case, without the unit
    units: list           # the unit in brackets, lower case, or None

    def find(self, candidates, role) -> int | None:
        return _find(self.label, self.keys, self.header, candidates, role)

    def columns(self) -> str:
        return ", ".join(repr(h) for h in self.header)

    def read(self, wanted: dict) -> tuple[dict, _Locator]:
        """The wanted columns (key -> column index) as arrays, after checking their units."""
        for key, j in wanted.items():
            allowed = _UNITS.get(key)
            if self.units[j] is not None and allowed is not None and self.units[j] not in allowed:
                raise TrackError(f"{self.label}: line {self.header_line}, column "
                                 f"'{self.header[j]}': unit {self.units[j]!r}; allowed: "
                                 f"{', '.join(sorted(allowed))}")
        cols, lines = _parse_columns(self.label, self.header, self.header_line, self.rows,
                                     wanted)
        loc = _Locator(self.label, lines, {k: self.header[j] for k, j in wanted.items()})
        _check_count(loc, lines.size)
        return cols, loc


def _read_table(label: str, text: str) -> _Table:
    (header, header_line), rows, _ = _read_rows(label, text)
    if all(_numeric(h) for h in header if h):
        raise TrackError(f"{label}: line {header_line}: no header row (the first line is "
                         f"numbers: {', '.join(header[:4])}...); the first line must name the "
                         f"columns. Accepted: {ACCEPTED_HEADERS}")
    split = [_split_unit(h) for h in header]
    return _Table(label, header, header_line, rows, keys=[k for k, _ in split],
                  units=[u for _, u in split])


def _plan_from_lat_lon(loc: _Locator, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """East, north [m] about the first point (local equirectangular projection)."""
    _check_range(loc, lat, "lat", -90.0, 90.0, "latitude")
    _check_range(loc, lon, "lon", -180.0, 180.0, "longitude")
    lat0 = math.radians(lat[0])
    dlon = _wrap_angle(np.radians(lon - lon[0]))
    east = EARTH_RADIUS_M * math.cos(lat0) * dlon
    north = EARTH_RADIUS_M * np.radians(lat - lat[0])
    return east, north


def _build_survey(loc: _Locator, d, z, east, north, gap: float, closed, build: dict) -> Track:
    """A surveyed path (distance, elevation, plan view) to a Track; ``gap`` [m] is the distance
    from the last point back to the first, the lap's last piece when it is closed."""
    _check_grade(loc, d, z, "z")
    plan_gap = float(math.hypot(east[-1] - east[0], north[-1] - north[0]))
    is_closed = plan_gap <= CLOSE_GAP_M if closed is None else bool(closed)
    lap = None
    if is_closed:
        if gap > MAX_STEP_M:
            raise TrackError(f"{loc.label}: line {loc.lines[-1]}: closed=True but the last "
                             f"point is {gap:.2f} m from the first (line {loc.lines[0]}); the "
                             f"gap back to the start may be at most {MAX_STEP_M:g} m")
        lap = float(d[-1] + gap)
    return _build(closed=is_closed, s_raw=d, z_raw=z, east_raw=east, north_raw=north,
                  lap_length=lap, **build)


def _load_shell_eco_marathon(table: _Table, closed, build: dict) -> Track:
    """The Shell Eco-marathon track file: driven distance from the lap line, elevation, and
    UTM x/y (or, without them, longitude/latitude) for the plan view."""
    wanted = {"dist": table.find(_SEM["dist"], "distance from the lap line")}
    jz = table.find(_SEM["z"], "elevation")
    jx, jy = table.find(_SEM["utmx"], "UTM x"), table.find(_SEM["utmy"], "UTM y")
    jlon, jlat = table.find(_SEM["lon"], "longitude"), table.find(_SEM["lat"], "latitude")
    missing = []
    if jz is None:
        missing.append("'Elevation (m)'")
    if jx is not None and jy is not None:
        wanted.update(z=jz, utmx=jx, utmy=jy)
    elif jlon is not None and jlat is not None:
        wanted.update(z=jz, lon=jlon, lat=jlat)
    else:
        missing.append("'UTMX' and 'UTMY' (or 'LongX' and 'LatY')")
    if missing:
        raise TrackError(f"{table.label}: line {table.header_line}: Shell Eco-marathon layout "
                         f"(column '{table.header[wanted['dist']]}') without "
                         f"{' and '.join(missing)}; found columns {table.columns()}")
    cols, loc = table.read(wanted)
    z = cols["z"]
    if "utmx" in cols:
        east, north = cols["utmx"] - cols["utmx"][0], cols["utmy"] - cols["utmy"][0]
        pos_keys = ("utmx", "utmy")
    else:
        east, north = _plan_from_lat_lon(loc, cols["lat"], cols["lon"])
        pos_keys = ("lat", "lon")
    d = cols["dist"]
    _check_distance(loc, d, "dist")
    _check_positions(loc, d, east, north, pos_keys)
    d = d - d[0]
    gap = float(math.hypot(east[-1] - east[0], north[-1] - north[0]))
    return _build_survey(loc, d, z, east, north, gap, closed, build)


def _load_lat_lon_alt(table: _Table, closed, build: dict) -> Track:
    """Latitude, longitude and altitude (a GPS log): the driven distance is the 3D distance
    between consecutive points."""
    jlat, jlon = table.find(_LAT, "latitude"), table.find(_LON, "longitude")
    jalt = table.find(_ALT, "altitude")
    if jlat is None or jlon is None or jalt is None:
        need = [("latitude", jlat, _LAT), ("longitude", jlon, _LON), ("altitude", jalt, _ALT)]
        miss = "; ".join(f"{role} ({'/'.join(c[:6])})" for role, j, c in need if j is None)
        raise TrackError(f"{table.label}: line {table.header_line}: a latitude/longitude file "
                         f"needs a column for {miss}; found columns {table.columns()}")
    cols, loc = table.read({"lat": jlat, "lon": jlon, "z": jalt})
    z = cols["z"]
    east, north = _plan_from_lat_lon(loc, cols["lat"], cols["lon"])
    step = np.sqrt(np.diff(east) ** 2 + np.diff(north) ** 2 + np.diff(z) ** 2)
    d = np.concatenate(([0.0], np.cumsum(step)))
    loc.names["dist"] = f"{table.header[jlat]}'/'{table.header[jlon]}"
    bad = np.flatnonzero(~(step > 0.0))
    if bad.size:
        i = int(bad[0]) + 1
        raise TrackError(f"{loc(i, 'dist')}: the point repeats {loc.line(i - 1)}; the "
                         "distance must increase strictly (remove duplicate points)")
    _check_distance(loc, d, "dist")
    gap = float(math.sqrt((east[-1] - east[0]) ** 2 + (north[-1] - north[0]) ** 2
                          + (z[-1] - z[0]) ** 2))
    return _build_survey(loc, d, z, east, north, gap, closed, build)


def _load_plain_table(table: _Table, closed, build: dict) -> Track:
    """A plain table of distance, elevation and optionally curvature (open unless closed=True;
    the curvature is taken as given). A header that is not even this is unknown."""
    js, jz = table.find(_S, "distance"), table.find(_Z, "elevation")
    if js is None or jz is None:
        raise TrackError(f"{table.label}: line {table.header_line}: unknown header (columns "
                         f"{table.columns()}). Accepted: {ACCEPTED_HEADERS}")
    wanted = {"s": js, "z": jz}
    jk = table.find(_K, "curvature")
    if jk is not None:
        wanted["kappa"] = jk
    cols, loc = table.read(wanted)
    d = cols["s"]
    _check_distance(loc, d, "s")
    _check_grade(loc, d, cols["z"], "z")
    if "kappa" in cols:
        _check_kappa(loc, cols["kappa"], "kappa")
    is_closed = bool(closed) if closed is not None else False
    s0 = d - d[0]
    # the plan view is the curvature's: no path smoothing (and its option is not used)
    return _build(closed=is_closed, s_raw=s0, z_raw=cols["z"], kappa_raw=cols.get("kappa"),
                  lap_length=s0[-1] if is_closed else None,
                  **(build | {"path_smoothing_m": 0.0}))


def _load_text(text: str, label: str, *, name, smoothing_m, path_smoothing_m, closed, ds,
               source) -> Track:
    """A Track from a track file's text; the header says which layout (see load_track)."""
    table = _read_table(label, text)
    build = {"name": Path(label).stem if name is None else name,
             "source": label if source is None else source, "smoothing_m": smoothing_m,
             "path_smoothing_m": path_smoothing_m, "ds": ds, "where": label}
    if table.find(_SEM["dist"], "distance from the lap line") is not None:
        return _load_shell_eco_marathon(table, closed, build)
    jlat, jlon = table.find(_LAT, "latitude"), table.find(_LON, "longitude")
    if jlat is not None or jlon is not None:
        return _load_lat_lon_alt(table, closed, build)
    return _load_plain_table(table, closed, build)


def load_track(path, *, name: str | None = None, smoothing_m: float = DEFAULT_SMOOTHING_M,
               closed: bool | None = None, ds: float = DEFAULT_DS,
               path_smoothing_m: float = DEFAULT_PATH_SMOOTHING_M) -> Track:
    """Load a track file; the layout is detected from the header row.

    (a) Shell Eco-marathon track file: ``Distance from Lap Line (m)``, ``Elevation (m)``,
        ``UTMX``, ``UTMY``, ``LongX``, ``LatY``; the distance column is the driven distance,
        UTM x/y the plan view (LongX/LatY if there are no UTM columns).
    (b) any CSV with latitude, longitude and altitude columns (lat/latitude, lon/lng/long/
        longitude, alt/altitude/elevation/ele/z; case-insensitive); the distance is the 3D
        distance between consecutive points (local equirectangular projection).
    (c) a plain table ``s``/``distance``, ``z``/``elevation`` [, ``kappa``/``curvature``]
        in metres (and 1/m); kappa is 0 if absent.

    ``closed=None``: (a), (b) closed iff the first and last points are within 15 m in plan
    view; (c) open. A closed lap is the last distance plus the gap back to the first point.
    ``smoothing_m`` / ``path_smoothing_m``: Gaussian sigma [m] for elevation / plan view.
    ``ds``: target grid spacing [m]. Raises TrackError for a bad file.
    """
    p = Path(path)
    label = str(p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise TrackError(f"{label}: track file not found (cwd {Path.cwd()}); give a path to a "
                         f"CSV track file or one of the builtin tracks: "
                         f"{', '.join(BUILTIN_TRACKS)}") from None
    except IsADirectoryError:
        raise TrackError(f"{label}: is a directory, not a track file") from None
    except UnicodeDecodeError as e:
        raise TrackError(f"{label}: not a UTF-8 text file ({e}); a track file is a CSV") from None
    return _load_text(text, label, name=name, smoothing_m=smoothing_m,
                      path_smoothing_m=path_smoothing_m, closed=closed, ds=ds, source=None)


# --------------------------------------------------------------------------------------------
# builtins and resolution
# --------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=16)
def _builtin_cached(name: str, options: tuple) -> Track:
    opts = dict(options)
    if name == "straight":
        return Track.straight(**opts)
    from importlib.resources import files

    data = files(__package__ or "mvm_env").joinpath("data", "tracks", f"{name}.csv")
    text = data.read_text(encoding="utf-8")
    return _load_text(text, f"mvm_env/data/tracks/{name}.csv", name=name,
                      smoothing_m=opts.pop("smoothing_m", DEFAULT_SMOOTHING_M),
                      path_smoothing_m=opts.pop("path_smoothing_m", DEFAULT_PATH_SMOOTHING_M),
                      closed=opts.pop("closed", None), ds=opts.pop("ds", DEFAULT_DS),
                      source=_FILE_SOURCES[name])


def builtin(name: str, **options) -> Track:
    """A packaged track by name (``BUILTIN_TRACKS``).

    'straight': ``Track.straight(length=...)``; 'silesia_ring_2025': the packaged Shell
    Eco-marathon Europe 2025 lap; 'lusail_international': the packaged plan view of Lusail
    International Circuit (flat; docs/tracks.md). The packaged laps take the options
    of :func:`load_track` (smoothing_m, path_smoothing_m, ds, closed). Tracks are immutable,
    so results are cached.
    """
    if name not in BUILTIN_TRACKS:
        raise TrackError(f"unknown builtin track {name!r}; builtins: {', '.join(BUILTIN_TRACKS)}")
    file_opts = {"smoothing_m", "path_smoothing_m", "ds", "closed"}
    allowed = {"straight": {"length"}, "silesia_ring_2025": file_opts,
               "lusail_international": file_opts}[name]
    extra = sorted(set(options) - allowed)
    if extra:
        raise TrackError(f"builtin track {name!r}: unknown option(s) {', '.join(extra)}; "
                         f"allowed: {', '.join(sorted(allowed))}")
    return _builtin_cached(name, tuple(sorted(options.items())))


def get_track(spec) -> Track:
    """A Track from a Track (returned as is), a builtin name, or a path to a track file."""
    if isinstance(spec, Track):
        return spec
    if isinstance(spec, str) and spec in BUILTIN_TRACKS:
        return builtin(spec)
    if isinstance(spec, (str, Path)):
        p = Path(spec)
        if p.exists() or isinstance(spec, Path) or p.suffix or len(p.parts) > 1:
            return load_track(p)
        raise TrackError(f"unknown track {spec!r}: not a builtin ({', '.join(BUILTIN_TRACKS)}) "
                         "and no such file")
    raise TrackError(f"track spec {spec!r} (type {type(spec).__name__}): must be a Track, a "
                     f"builtin name ({', '.join(BUILTIN_TRACKS)}) or a path to a track file")


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

def write_csv(track: Track, path) -> Path:
    """The grid as CSV: s, z, grade, kappa, heading, east, north (a plain table, layout (c)
    of :func:`load_track`)."""
    p = Path(path)
    buf = io.StringIO()
    buf.write("s (m),z (m),grade,kappa (1/m),heading (rad),east (m),north (m)\n")
    for row in zip(track.s, track.z, track.grade, track.kappa, track.heading, track.east,
                   track.north):
        buf.write(",".join(f"{v:.10g}" for v in row) + "\n")
    p.write_text(buf.getvalue(), encoding="utf-8")
    return p


def plot(track: Track, out_dir) -> tuple[Path, Path]:
    """Write ``<name>_profile.png`` (z, grade %, kappa against s) and ``<name>_top.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, constrained_layout=True)
    axes[0].plot(track.s, track.z, color="tab:brown")
    axes[0].set_ylabel("elevation z [m]")
    axes[0].set_title(f"{track.name}: {track.length:.1f} m "
                      f"{'lap' if track.closed else 'road'} (elevation sigma "
                      f"{track.smoothing_m:g} m, path sigma {track.path_smoothing_m:g} m)")
    axes[1].plot(track.s, 100.0 * track.grade, color="tab:green")
    axes[1].axhline(0.0, color="0.6", lw=0.8)
    axes[1].set_ylabel("grade dz/ds [%]")
    axes[2].plot(track.s, track.kappa, color="tab:blue")
    axes[2].axhline(0.0, color="0.6", lw=0.8)
    axes[2].set_ylabel("curvature [1/m]\n(+ = left)")
    axes[2].set_xlabel("driven distance s [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
    p1 = out / f"{track.name}_profile.png"
    fig.savefig(p1, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 6.5), constrained_layout=True)
    ax.plot(track.east, track.north, color="0.75", lw=6, zorder=1)
    sc = ax.scatter(track.east, track.north, c=track.z, s=6, cmap="viridis", zorder=2)
    fig.colorbar(sc, ax=ax, shrink=0.7, label="elevation z [m]")
    ax.plot(track.east[0], track.north[0], "o", color="red", ms=9, zorder=3,
            label="start / lap line")
    i = min(track.n - 1, max(1, int(round(0.04 * track.length / track.ds))))
    ax.annotate("", xy=(track.east[i], track.north[i]), xytext=(track.east[0], track.north[0]),
                arrowprops=dict(arrowstyle="-|>", color="red", lw=2), zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{track.name}: top view (min radius {track.min_radius:.1f} m)")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    p2 = out / f"{track.name}_top.png"
    fig.savefig(p2, dpi=120)
    plt.close(fig)
    return p1, p2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m mvm_env.track",
        description="Summarise a track; with --out, write profile and top-view plots and a CSV.")
    ap.add_argument("track", nargs="?", default="silesia_ring_2025",
                    help=f"builtin name ({', '.join(BUILTIN_TRACKS)}) or track file path "
                         "(default silesia_ring_2025)")
    ap.add_argument("--out", metavar="DIR", help="write DIR/<name>_profile.png, "
                    "DIR/<name>_top.png and DIR/<name>.csv")
    ap.add_argument("--smoothing", type=float, default=None, metavar="M",
                    help=f"elevation smoothing sigma [m] (default {DEFAULT_SMOOTHING_M:g})")
    ap.add_argument("--path-smoothing", type=float, default=None, metavar="M",
                    help=f"plan-view smoothing sigma [m] (default {DEFAULT_PATH_SMOOTHING_M:g})")
    args = ap.parse_args(argv)
    opts = {}
    if args.smoothing is not None:
        opts["smoothing_m"] = args.smoothing
    if args.path_smoothing is not None:
        opts["path_smoothing_m"] = args.path_smoothing
    try:
        if args.track == "straight":
            track = builtin("straight")
        elif args.track in BUILTIN_TRACKS:
            track = builtin(args.track, **opts)
        else:
            track = load_track(args.track, **opts)
    except TrackError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(track.describe())
    if args.out:
        p1, p2 = plot(track, args.out)
        p3 = write_csv(track, Path(args.out) / f"{track.name}.csv")
        for p in (p1, p2, p3):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
