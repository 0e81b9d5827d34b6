"""Build ``mvm_env/data/tracks/lusail_international.csv`` (the second builtin circuit).

    python benchmarks/build_lusail_track.py            # rewrite the packaged file
    python benchmarks/build_lusail_track.py --check    # exit 1 if the file would change

Source: the plan view of Lusail (Losail) International Circuit, Qatar, file
``circuits/qa-2004.geojson`` of the public repository ``bacinger/f1-circuits`` (MIT License,
Copyright (c) 2019-2022 Tomislav Bacinger; notice in mvm_env/data/tracks/NOTICE.md). It is a
hand-drawn centre line: 107 lon/lat vertices (the last is the first again), straights as single
segments up to ~1 km, corners as a few vertices. It has no elevation: the file's one
``altitude`` property (5 m) is used everywhere, so the lap is flat (docs/tracks.md, Lusail).

Processing (all deterministic, numpy/scipy only):

1. project the vertices to a local east/north frame [m] (equirectangular about the first
   vertex, mean Earth radius, the loader's own projection);
2. resample the closed polyline at 0.25 m of arc length and smooth x(s), y(s) with a
   periodic Gaussian of sigma SMOOTH_M (rounds the drawn vertices into corners; a vertex
   kink would otherwise be a corner of radius ~ the path smoothing, not the circuit's);
3. resample the smoothed loop at exactly 1 m of its own arc length from the first vertex
   (the lap line; the direction of the vertex list, which is the race direction: clockwise);
4. back to lon/lat (inverse of 1), and to UTM zone 39N (WGS 84, Krueger series) for the
   UTMX/UTMY columns, so the file has the layout of the Shell Eco-marathon track files
   (``Distance from Lap Line (m)``, ``Elevation (m)``, ``UTMX``, ``UTMY``, ``LongX``, ``LatY``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

OUT = Path(__file__).resolve().parents[1] / "mvm_env" / "data" / "tracks" / \
    "lusail_international.csv"
SMOOTH_M = 10.0         # [m] Gaussian sigma of the plan-view rounding (step 2)
FINE_M = 0.25           # [m] arc-length step of the smoothing grid
ELEVATION_M = 5.0       # [m] the source's one altitude value (flat lap)
EARTH_RADIUS_M = 6371008.8

# circuits/qa-2004.geojson of bacinger/f1-circuits (MIT), [lon, lat] in degrees, in order.
LONLAT = [
    (51.449681, 25.489077), (51.448139, 25.491625), (51.447534, 25.492614),
    (51.447494, 25.492799), (51.44752, 25.492991), (51.447597, 25.49314),
    (51.447718, 25.493249), (51.447904, 25.493348), (51.448117, 25.493378),
    (51.448318, 25.493345), (51.449857, 25.492502), (51.450004, 25.492465),
    (51.450198, 25.492459), (51.450421, 25.492518), (51.450601, 25.49267),
    (51.450704, 25.492836), (51.450729, 25.493004), (51.450694, 25.494215),
    (51.450716, 25.49438), (51.450771, 25.494522), (51.450845, 25.494658),
    (51.450951, 25.49477), (51.453146, 25.496966), (51.453267, 25.497055),
    (51.453454, 25.497102), (51.453634, 25.497115), (51.453817, 25.497072),
    (51.45396, 25.496996), (51.454612, 25.496434), (51.454685, 25.496315),
    (51.454718, 25.496152), (51.454711, 25.49601), (51.454667, 25.495871),
    (51.454572, 25.495746), (51.453146, 25.494332), (51.453084, 25.494229),
    (51.45308, 25.494117), (51.453113, 25.494018), (51.453183, 25.493945),
    (51.453286, 25.493886), (51.453428, 25.493869), (51.453527, 25.493895),
    (51.453656, 25.493948), (51.456147, 25.494848), (51.45631, 25.494864),
    (51.456511, 25.494838), (51.45668, 25.494769), (51.456812, 25.494649),
    (51.456893, 25.494497), (51.456925, 25.494347), (51.456922, 25.494215),
    (51.456874, 25.494089), (51.456772, 25.493943), (51.456687, 25.493871),
    (51.456493, 25.493728), (51.456277, 25.493504), (51.456097, 25.493279),
    (51.455947, 25.493039), (51.455826, 25.492758), (51.455757, 25.492566),
    (51.455683, 25.492229), (51.455621, 25.492085), (51.455515, 25.491963),
    (51.455401, 25.491886), (51.455248, 25.491824), (51.453832, 25.491513),
    (51.453708, 25.491447), (51.453613, 25.491371), (51.453558, 25.491245),
    (51.453536, 25.491123), (51.453561, 25.490939), (51.453715, 25.490757),
    (51.453979, 25.490516), (51.454386, 25.490236), (51.454811, 25.490018),
    (51.455243, 25.489879), (51.455675, 25.489796), (51.456097, 25.489763),
    (51.456558, 25.489803), (51.458674, 25.490015), (51.458868, 25.489978),
    (51.459092, 25.489882), (51.459264, 25.489763), (51.459425, 25.489565),
    (51.459916, 25.488741), (51.459956, 25.488599), (51.459956, 25.48847),
    (51.459934, 25.488335), (51.459832, 25.488163), (51.45907, 25.487053),
    (51.458974, 25.48697), (51.458832, 25.486911), (51.458685, 25.486871),
    (51.458487, 25.486878), (51.456054, 25.487321), (51.455881, 25.487321),
    (51.455709, 25.487275), (51.455563, 25.487185), (51.45546, 25.48707),
    (51.453766, 25.484096), (51.45363, 25.483954), (51.453476, 25.483868),
    (51.453253, 25.483835), (51.453084, 25.483852), (51.452919, 25.483915),
    (51.452751, 25.484047), (51.449681, 25.489077),
]


def utm(lat_deg, lon_deg, zone: int):
    """WGS 84 latitude/longitude [deg] -> UTM (easting, northing) [m], northern hemisphere
    (Krueger's series to n^3, sub-millimetre within a zone)."""
    a, f = 6378137.0, 1.0 / 298.257223563
    k0, e0 = 0.9996, 500000.0
    n = f / (2.0 - f)
    A = a / (1.0 + n) * (1.0 + n ** 2 / 4.0 + n ** 4 / 64.0)
    al = (n / 2.0 - 2.0 * n ** 2 / 3.0 + 5.0 * n ** 3 / 16.0,
          13.0 * n ** 2 / 48.0 - 3.0 * n ** 3 / 5.0,
          61.0 * n ** 3 / 240.0)
    lat = np.radians(np.asarray(lat_deg, float))
    dlon = np.radians(np.asarray(lon_deg, float) - (6.0 * zone - 183.0))
    c = 2.0 * math.sqrt(n) / (1.0 + n)
    t = np.sinh(np.arctanh(np.sin(lat)) - c * np.arctanh(c * np.sin(lat)))
    xi = np.arctan2(t, np.cos(dlon))
    eta = np.arctanh(np.sin(dlon) / np.sqrt(1.0 + t ** 2))
    east = eta.copy()
    north = xi.copy()
    for j, aj in enumerate(al, start=1):
        east += aj * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
        north += aj * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
    return e0 + k0 * A * east, k0 * A * north


def build() -> str:
    lon = np.array([p[0] for p in LONLAT])
    lat = np.array([p[1] for p in LONLAT])
    lat0, lon0 = math.radians(lat[0]), math.radians(lon[0])
    x = EARTH_RADIUS_M * math.cos(lat0) * (np.radians(lon) - lon0)
    y = EARTH_RADIUS_M * (np.radians(lat) - lat0)
    # 2. closed polyline (last vertex == first) on a fine arc-length grid, periodic smoothing
    seg = np.hypot(np.diff(x), np.diff(y))
    sv = np.concatenate([[0.0], np.cumsum(seg)])
    m = int(round(sv[-1] / FINE_M))
    sf = np.linspace(0.0, sv[-1], m, endpoint=False)
    xf = gaussian_filter1d(np.interp(sf, sv, x), SMOOTH_M / (sv[-1] / m), mode="wrap")
    yf = gaussian_filter1d(np.interp(sf, sv, y), SMOOTH_M / (sv[-1] / m), mode="wrap")
    # 3. 1 m steps of the smoothed loop's own arc length, from the first vertex's image
    xc, yc = np.append(xf, xf[0]), np.append(yf, yf[0])
    sc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xc), np.diff(yc)))])
    d = np.arange(0.0, math.floor(sc[-1]) + 1.0)
    if sc[-1] - d[-1] < 0.5:       # keep a gap back to the line (the loader closes it)
        d = d[:-1]
    xs, ys = np.interp(d, sc, xc), np.interp(d, sc, yc)
    # 4. lon/lat and UTM 39N
    lat_s = np.degrees(ys / EARTH_RADIUS_M + lat0)
    lon_s = np.degrees(xs / (EARTH_RADIUS_M * math.cos(lat0)) + lon0)
    ue, un = utm(lat_s, lon_s, zone=39)
    rows = ["Distance from Lap Line (m),Elevation (m),UTMX,UTMY,LongX,LatY"]
    for di, e, nn, lo, la in zip(d, ue, un, lon_s, lat_s):
        rows.append(f"{di:.3f},{ELEVATION_M:.2f},{e:.4f},{nn:.4f},{lo:.8f},{la:.8f}")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the file would change")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    text = build()
    out = Path(a.out)
    if a.check:
        same = out.exists() and out.read_text(encoding="utf-8") == text
        print(f"{out}: {'up to date' if same else 'would change'}")
        return 0 if same else 1
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out} ({text.count(chr(10)) - 1} points)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
