"""mvm_env.track: the road (builtins, loaders, smoothing, identities, errors, CLI)."""

import dataclasses
import math
import tomllib
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from mvm_env.track import (BUILTIN_TRACKS, Track, TrackError, builtin, get_track, load_track,
                           main)

R_EARTH = 6371008.8
SEM_HEADER = "Distance from Lap Line (m),Elevation (m),UTMX,UTMY,LongX,LatY"


def cumtrapz(y, dx):
    return np.concatenate(([0.0], np.cumsum(0.5 * dx * (y[1:] + y[:-1]))))


def assert_identities(t: Track):
    assert np.allclose(t.z, t.z[0] + cumtrapz(t.grade, t.ds), rtol=0, atol=1e-9)
    assert np.allclose(t.heading, t.heading[0] + cumtrapz(t.kappa, t.ds), rtol=0, atol=1e-9)
    assert t.s[0] == 0.0 and t.s[-1] == t.length
    assert np.allclose(np.diff(t.s), t.ds, rtol=1e-12, atol=0)
    if t.closed:
        assert t.z[-1] == t.z[0]
    assert t.east[0] == 0.0 and t.north[0] == 0.0


# --- synthetic track files ----------------------------------------------------------------

def circle(radius=50.0, hill=0.5, step=1.0):
    """Counter-clockwise circle, one point per `step` m of arc, start at angle 0 (not repeated);
    elevation 200 m + a two-hump sinusoidal hill of amplitude `hill`."""
    lap = 2 * math.pi * radius
    s = np.arange(0.0, lap - 0.5 * step, step)
    phi = s / radius
    east, north = radius * np.cos(phi), radius * np.sin(phi)
    z = 200.0 + hill * np.sin(2 * 2 * math.pi * s / lap)
    return s, east, north, z, lap


def lonlat(east, north, lat0=50.5, lon0=18.1):
    lat = lat0 + np.degrees(north / R_EARTH)
    lon = lon0 + np.degrees(east / (R_EARTH * math.cos(math.radians(lat0))))
    return lon, lat


def write_sem(path, s, east, north, z):
    """Layout (a): fake UTM (zone-like offsets) and a fake lon/lat."""
    lon, lat = lonlat(east - east[0], north - north[0])
    rows = [SEM_HEADER] + [f"{a:.4f},{b:.4f},{500000 + e:.4f},{5600000 + n:.4f},{lo:.8f},{la:.8f}"
                           for a, b, e, n, lo, la in zip(s, z, east, north, lon, lat)]
    path.write_text("\n".join(rows) + "\n")
    return path


def write_latlon(path, east, north, z, header="latitude,longitude,altitude"):
    lon, lat = lonlat(east - east[0], north - north[0])
    rows = [header] + [f"{la:.9f},{lo:.9f},{h:.4f}" for la, lo, h in zip(lat, lon, z)]
    path.write_text("\n".join(rows) + "\n")
    return path


def stadium(straight=100.0, radius=30.0, step=1.0, start=0.0):
    """Counter-clockwise oval (two straights, two semicircles); the lap starts `start` m along."""
    lap = 2 * straight + 2 * math.pi * radius
    s = (np.arange(0.0, lap - 0.5 * step, step) + start) % lap
    arc = math.pi * radius
    e, n = np.empty_like(s), np.empty_like(s)
    for i, x in enumerate(s):
        if x < straight:
            e[i], n[i] = x, 0.0
        elif x < straight + arc:
            a = (x - straight) / radius
            e[i], n[i] = straight + radius * math.sin(a), radius - radius * math.cos(a)
        elif x < 2 * straight + arc:
            e[i], n[i] = straight - (x - straight - arc), 2 * radius
        else:
            a = (x - 2 * straight - arc) / radius
            e[i], n[i] = -radius * math.sin(a), radius + radius * math.cos(a)
    z = 100.0 + 2.0 * np.sin(2 * math.pi * s / lap) + 0.5 * np.sin(6 * math.pi * s / lap)
    return np.arange(s.size) * step, e, n, z, lap


# --- builtins --------------------------------------------------------------------------------

def test_builtins_load():
    assert BUILTIN_TRACKS == ("straight", "silesia_ring_2025", "lusail_international")
    for name in BUILTIN_TRACKS:
        t = builtin(name)
        assert isinstance(t, Track) and t.name == name
        assert get_track(name) is t
        assert Track.builtin(name) is t
        assert get_track(t) is t
        assert t.describe().startswith(name)


def test_unknown_name_lists_builtins():
    for bad in ("silesia", "monaco"):
        with pytest.raises(TrackError, match="straight, silesia_ring_2025"):
            get_track(bad)
    with pytest.raises(TrackError, match="straight, silesia_ring_2025"):
        builtin("nope")
    with pytest.raises(TrackError, match="must be a Track"):
        get_track(3.0)


def test_silesia_figures():
    t = builtin("silesia_ring_2025")
    assert t.closed
    assert abs(t.length - 1319.6) <= 0.1
    assert 3.0 <= np.ptp(t.z) <= 3.6
    assert np.max(np.abs(t.grade)) < 0.025
    assert 12.0 <= t.min_radius <= 35.0
    assert abs(abs(t.heading_change) - 2 * math.pi) < 0.3
    assert t.z[-1] == t.z[0]
    assert abs(t.ds - 1.0) < 1e-3 and t.smoothing_m == 10.0
    assert "Shell Eco-marathon Europe 2025" in t.source and "Silesia Ring" in t.source
    assert "schto173/ecomarathon_strategy_sim" in t.source and "MIT" in t.source
    assert not t.flat
    assert_identities(t)


def test_silesia_smoothing_tames_survey_noise():
    raw = np.loadtxt(files("mvm_env").joinpath("data", "tracks", "silesia_ring_2025.csv"),
                     delimiter=",", skiprows=1)
    raw_grade = np.abs(np.diff(raw[:, 1]) / np.diff(raw[:, 0])).max()
    assert raw_grade > 0.08  # the survey noise the smoothing is for
    t = builtin("silesia_ring_2025")
    assert np.max(np.abs(t.grade)) < 0.02
    # the smoothed elevation stays within a few cm of the survey
    assert np.max(np.abs(np.interp(raw[:, 0], t.s, t.z) - raw[:, 1])) < 0.1
    # a lighter smoothing is allowed and is rougher
    light = builtin("silesia_ring_2025", smoothing_m=2.0)
    assert np.max(np.abs(light.grade)) > np.max(np.abs(t.grade))
    assert_identities(light)


def test_straight_is_flat_exactly():
    t = builtin("straight")
    assert not t.closed and t.flat and t.length == 2000.0 and t.ds == 1.0
    for a in (t.z, t.grade, t.kappa, t.heading, t.north):
        assert not np.any(a)
    assert np.array_equal(t.east, t.s)
    assert t.at(1234.5) == (0.0, 0.0, 0.0)
    short = Track.straight(length=300.0, name="bench")
    assert short.length == 300.0 and short.name == "bench" and short.flat
    assert_identities(t)


def test_arrays_read_only_and_frozen():
    t = builtin("silesia_ring_2025")
    for f in ("s", "z", "grade", "kappa", "heading", "east", "north"):
        with pytest.raises(ValueError):
            getattr(t, f)[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.name = "x"


def test_inconsistent_arrays_rejected():
    s = np.linspace(0.0, 100.0, 101)
    zero = np.zeros_like(s)
    with pytest.raises(TrackError, match="cumulative trapezoid of grade"):
        Track(name="bad", source="test", closed=False, s=s, z=zero, grade=zero + 0.01,
              kappa=zero, heading=zero, east=s, north=zero, smoothing_m=0.0)
    with pytest.raises(TrackError, match="uniform grid"):
        Track(name="bad", source="test", closed=False, s=s ** 1.01, z=zero, grade=zero,
              kappa=zero, heading=zero, east=s, north=zero, smoothing_m=0.0)


# --- queries ----------------------------------------------------------------------------------

def test_at_wraps_on_closed_track():
    t = builtin("silesia_ring_2025")
    L = t.length
    x = np.array([0.0, 3.3, 100.25, 700.0, L - 0.4])
    base = t.at(x)
    for shift in (L, 2 * L, -L, 11 * L):
        for a, b in zip(t.at(x + shift), base):
            assert np.allclose(a, b, rtol=0, atol=1e-9)
    # scalar in, floats out; grid points reproduce the arrays
    z, g, k = t.at(5.0)
    assert all(isinstance(v, float) for v in (z, g, k))
    zi, gi, ki = t.at(t.s[:-1])
    assert np.allclose(zi, t.z[:-1], atol=1e-12)
    assert np.allclose(gi, t.grade[:-1], atol=1e-15)
    assert np.allclose(ki, t.kappa[:-1], atol=1e-15)
    # z between grid points is the integral of the interpolated grade: dz/ds == grade
    xf = np.linspace(0.0, 3 * L, 200001)
    zf, gf, _ = t.at(xf)
    dz = np.diff(zf)
    assert np.allclose(dz, 0.5 * (gf[1:] + gf[:-1]) * np.diff(xf), rtol=0, atol=1e-8)


def test_at_clamps_on_open_track():
    s = np.linspace(0.0, 500.0, 251)
    t = Track.from_arrays(s, 10.0 + 0.01 * s, name="ramp", smoothing_m=0.0)
    assert t.at(-50.0) == t.at(0.0)
    assert t.at(900.0) == t.at(500.0)
    assert abs(t.at(250.0)[0] - 12.5) < 1e-9
    assert np.allclose(t.grade, 0.01)


def test_laps():
    t = builtin("silesia_ring_2025")
    L = t.length
    assert t.laps(0.0) == (0, 0.0)
    lap, d = t.laps(2.5 * L)
    assert lap == 2 and abs(d - 0.5 * L) < 1e-9
    laps, ds = t.laps(np.array([0.0, L - 1, L + 1, 10 * L + 3]))
    assert laps.tolist() == [0, 0, 1, 10] and np.allclose(ds, [0.0, L - 1, 1, 3])
    o = builtin("straight")
    assert o.laps(2500.0) == (0, 2500.0)
    lo, do = o.laps(np.array([1.0, 3000.0]))
    assert lo.tolist() == [0, 0] and do.tolist() == [1.0, 3000.0]


# --- loader layouts -----------------------------------------------------------------------

def test_layout_a_shell_eco_marathon(tmp_path):
    s, e, n, z, lap = circle()
    f = write_sem(tmp_path / "circle_sem.csv", s, e, n, z)
    t = load_track(f)
    assert t.name == "circle_sem" and t.source == str(f)
    assert t.closed  # last point 1.16 m from the first
    assert abs(t.length - lap) < 0.01
    assert np.allclose(t.kappa, 1 / 50.0, rtol=0.01)
    assert abs(t.heading_change - 2 * math.pi) < 1e-9
    assert abs(t.heading[0] - math.pi / 2) < 0.01  # heading north at the start (east, 0)
    # the hill: grade amplitude 2*pi*2*0.5/L = 2 %, attenuated by the 10 m Gaussian
    atten = math.exp(-2 * math.pi ** 2 * 10.0 ** 2 / (lap / 2) ** 2)
    assert abs(np.max(t.grade) - 0.02 * atten) < 0.001
    # the plan view is the circle (start at 0, 0)
    assert np.allclose(np.hypot(t.east - t.east.min() - 50, t.north - t.north.min() - 50),
                       50.0, atol=0.3)
    assert_identities(t)
    # forcing open keeps the file's own length
    o = load_track(f, closed=False)
    assert not o.closed and abs(o.length - s[-1]) < 1e-9
    assert_identities(o)


def test_layout_a_without_utm_uses_lonlat(tmp_path):
    s, e, n, z, lap = circle()
    lon, lat = lonlat(e - e[0], n - n[0])
    rows = ["Distance from Lap Line (m),Elevation (m),LongX,LatY"] + [
        f"{a},{b},{lo:.9f},{la:.9f}" for a, b, lo, la in zip(s, z, lon, lat)]
    f = tmp_path / "nolatlon.csv"
    f.write_text("\n".join(rows) + "\n")
    t = load_track(f)
    assert t.closed and abs(t.length - lap) < 0.02
    assert np.allclose(t.kappa, 1 / 50.0, rtol=0.01)


@pytest.mark.parametrize("header", ["latitude,longitude,altitude", "lat,lon,ele",
                                    "Lat,Lng,Elevation (m)", "LAT,LONG,z"])
def test_layout_b_lat_lon_alt(tmp_path, header):
    s, e, n, z, lap = circle()
    f = write_latlon(tmp_path / "gps.csv", e, n, z, header=header)
    t = load_track(f)
    assert t.closed
    assert abs(t.length - lap) < 0.1  # 3D distance: the hill adds ~0.03 m
    assert np.allclose(t.kappa, 1 / 50.0, rtol=0.01)
    assert abs(t.heading_change - 2 * math.pi) < 1e-9
    assert_identities(t)


def test_layout_c_plain_table(tmp_path):
    s = np.arange(0.0, 601.0, 2.0)
    z = 50.0 + 1.5 * np.sin(2 * math.pi * s / 300.0)
    kappa = np.where((s > 200) & (s < 300), 0.02, 0.0)
    f = tmp_path / "plain.csv"
    f.write_text("s,z,kappa\n" + "".join(f"{a},{b:.6f},{c}\n" for a, b, c in zip(s, z, kappa)))
    t = load_track(f, smoothing_m=5.0)
    assert not t.closed and t.length == 600.0 and t.ds == 1.0
    assert t.path_smoothing_m == 0.0 and t.smoothing_m == 5.0
    assert np.allclose(t.at(250.0)[2], 0.02) and t.at(100.0)[2] == 0.0
    assert abs(t.heading[-1] - np.trapezoid(kappa, s)) < 1e-9  # kappa is taken as given
    assert np.max(np.abs(t.z - (50.0 + 1.5 * np.sin(2 * math.pi * t.s / 300.0)))) < 0.05
    assert_identities(t)
    # no kappa column: kappa is 0; names with units and other spellings
    g = tmp_path / "plain2.csv"
    g.write_text("Distance (m);Elevation (m)\n" + "".join(f"{a};{b}\n" for a, b in zip(s, z)))
    t2 = load_track(g)
    assert not np.any(t2.kappa) and not np.any(t2.heading) and np.array_equal(t2.east, t2.s)
    # closed only when asked: the last row is the lap line
    t3 = load_track(g, closed=True)
    assert t3.closed and t3.length == 600.0 and t3.z[-1] == t3.z[0]


def test_from_arrays():
    s = np.linspace(0.0, 400.0, 401)
    z = 3.0 * np.cos(2 * math.pi * s / 400.0)
    t = Track.from_arrays(s, z, np.full_like(s, 2 * math.pi / 400.0), name="ring",
                          source="unit test", closed=True, smoothing_m=0.0)
    assert t.closed and t.length == 400.0 and t.name == "ring" and t.source == "unit test"
    assert abs(t.heading_change - 2 * math.pi) < 1e-9
    assert abs(np.max(t.grade) - 3.0 * 2 * math.pi / 400.0) < 1e-4
    assert math.hypot(t.east[-1], t.north[-1]) < 0.01
    assert_identities(t)
    with pytest.raises(TrackError, match=r"Track.from_arrays: s\[3\]"):
        Track.from_arrays([0, 1, 2, 2, 4, 5, 6, 7, 8, 9], np.zeros(10))
    with pytest.raises(TrackError, match="smoothing_m=-1"):
        Track.from_arrays(s, z, smoothing_m=-1)


def test_closed_lap_drift_removed(tmp_path):
    s, e, n, z, lap = circle(hill=0.0)
    z = z + 0.3 * s / lap  # survey drift: arrives 0.3 m higher than it left
    t = load_track(write_sem(tmp_path / "drift.csv", s, e, n, z))
    assert t.closed and t.z[-1] == t.z[0]
    assert abs(t.z_drift_m - 0.3) < 1e-4
    # spread linearly over the lap (a step at the line would give ~1 %), not left in the grade
    assert np.max(np.abs(t.grade)) < 1e-5
    assert "lap closure" in t.describe()


def test_periodic_smoothing_has_no_lap_line_effect(tmp_path):
    """The same oval started 37 m further along is the same road, shifted."""
    s, e, n, z, lap = stadium()
    a = load_track(write_sem(tmp_path / "a.csv", s, e, n, z))
    s2, e2, n2, z2, _ = stadium(start=37.0)
    b = load_track(write_sem(tmp_path / "b.csv", s2, e2, n2, z2))
    assert abs(a.length - b.length) < 1e-3  # the closing chords differ slightly
    x = np.linspace(0.0, b.length, 3001)
    za, ga, ka = a.at(x + 37.0)
    zb, gb, kb = b.at(x)
    assert np.max(np.abs(ga - gb)) < 2e-4
    assert np.max(np.abs(ka - kb)) < 1e-3  # of 1/30
    assert np.max(np.abs(za - zb)) < 0.01


def test_user_track_file(tmp_path):
    """A non-shipped track: an oval with hills, through the public loader and get_track."""
    s, e, n, z, lap = stadium()
    f = write_latlon(tmp_path / "my_oval.csv", e, n, z)
    t = get_track(str(f))
    assert t.name == "my_oval" and t.closed
    assert abs(t.length - lap) < 0.5
    assert abs(t.min_radius - 30.0) < 3.0
    assert abs(t.heading_change - 2 * math.pi) < 1e-9
    assert 0.0 < np.ptp(z) - np.ptp(t.z) < 0.2  # the 10 m smoothing takes a little
    assert np.max(np.abs(t.kappa[(t.s > 20) & (t.s < 80)])) < 2e-3  # the first straight
    assert_identities(t)
    assert get_track(f).length == t.length  # Path works too
    text = t.describe()
    for word in ("my_oval", "closed lap", "span", "max |grade|", "min corner radius",
                 "total change"):
        assert word in text


# --- errors ----------------------------------------------------------------------------------

def _sem_lines(npts=20):
    s, e, n, z, _ = circle()
    lines = [SEM_HEADER] + [f"{a:.3f},{b:.4f},{500000 + x:.4f},{5600000 + y:.4f},18.1,50.5"
                            for a, b, x, y in zip(s[:npts], z[:npts], e[:npts], n[:npts])]
    return lines


def _with_cell(lines, line_no, col, value):
    out = list(lines)
    cells = out[line_no - 1].split(",")
    cells[col] = value
    out[line_no - 1] = ",".join(cells)
    return out


BAD = {
    # name: (lines, expected fragments)
    "unknown_header": (["foo,bar,baz"] + ["1,2,3"] * 20, ["line 1", "'foo'", "Accepted"]),
    "no_header": (["0,1,2"] + ["1,2,3"] * 20, ["line 1", "no header"]),
    "too_few": (_sem_lines(6), ["only 6 data points", "lines 2-7", "at least 10"]),
    "nan_cell": (_with_cell(_sem_lines(), 5, 1, "nan"),
                 ["line 5", "column 'Elevation (m)'", "'nan'"]),
    "empty_cell": (_with_cell(_sem_lines(), 8, 2, ""), ["line 8", "column 'UTMX'", "empty"]),
    "non_numeric": (_with_cell(_sem_lines(), 7, 3, "12a.5"),
                    ["line 7", "column 'UTMY'", "'12a.5'", "not a number"]),
    "not_increasing": (_with_cell(_sem_lines(), 9, 0, "3.000"),
                       ["line 9", "column 'Distance from Lap Line (m)'", "3.0",
                        "increase strictly"]),
    "distance_jump": ([SEM_HEADER] + [f"{a:.1f},200,{500000 + a:.1f},5600000,18,50"
                                      for a in [0, 1, 2, 3, 4, 40, 41, 42, 43, 44, 45]],
                      ["line 7", "column 'Distance from Lap Line (m)'", "40.0", "25 m"]),
    "position_jump": (_with_cell(_sem_lines(), 6, 2, "500080.0"),
                      ["line 6", "'UTMX'/'UTMY'", "position jumps", "5 x step + 5 m"]),
    "steep": (_with_cell(_sem_lines(), 11, 1, "203.5"),
              ["line 11", "column 'Elevation (m)'", "203.5", "30 %"]),
    "bad_unit": ([SEM_HEADER.replace("Elevation (m)", "Elevation (ft)")] + _sem_lines()[1:],
                 ["line 1", "column 'Elevation (ft)'", "'ft'", "allowed"]),
    "kappa_too_big": (["s,z,kappa"] + [f"{i},0,{1.5 if i == 12 else 0}" for i in range(20)],
                      ["line 14", "column 'kappa'", "1.5", "0.5 1/m"]),
    "latitude_range": (["lat,lon,alt"] + [f"{95 if i == 4 else 50 + i * 1e-5},18,200"
                                          for i in range(20)],
                       ["line 6", "column 'lat'", "95", "[-90, 90]"]),
    "gps_duplicate": (["lat,lon,alt"] + [f"{50 + (i - (i == 9)) * 1e-5},18,200" for i in range(20)],
                      ["line 11", "column 'lat'/'lon'", "repeats"]),
    "missing_alt": (["lat,lon,speed"] + ["50,18,3"] * 20, ["line 1", "altitude", "'speed'"]),
    "short_row": (_sem_lines()[:10] + ["10.0,200.1"] + _sem_lines()[11:],
                  ["line 11", "column 'UTMX'", "only 2 cells"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files(tmp_path, case):
    lines, fragments = BAD[case]
    f = tmp_path / f"bad_{case}.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrackError) as info:
        load_track(f)
    msg = str(info.value)
    assert f"bad_{case}.csv" in msg, msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_file_not_found(tmp_path):
    f = tmp_path / "no_such_track.csv"
    with pytest.raises(TrackError, match="no_such_track.csv: track file not found"):
        load_track(f)
    with pytest.raises(TrackError, match="no_such_track.csv"):
        get_track(str(f))
    assert issubclass(TrackError, ValueError)


def test_closed_gap_too_large(tmp_path):
    s, e, n, z, _ = circle()
    k = len(s) // 2  # half the circle: the end is 100 m from the start
    f = write_sem(tmp_path / "half.csv", s[:k], e[:k], n[:k], z[:k])
    assert not load_track(f).closed
    with pytest.raises(TrackError, match=r"half.csv: line \d+: closed=True .* at most 25 m"):
        load_track(f, closed=True)


def test_bad_arguments(tmp_path):
    s, e, n, z, _ = circle()
    f = write_sem(tmp_path / "c.csv", s, e, n, z)
    with pytest.raises(TrackError, match="smoothing_m"):
        load_track(f, smoothing_m=float("nan"))
    with pytest.raises(TrackError, match="ds=0"):
        load_track(f, ds=0)
    with pytest.raises(TrackError, match="unknown option"):
        builtin("silesia_ring_2025", smothing_m=3)


# --- package data, CLI ------------------------------------------------------------------------

def test_packaged_data_and_notice():
    root = files("mvm_env").joinpath("data", "tracks")
    notice = root.joinpath("NOTICE.md").read_text(encoding="utf-8")
    assert "MIT License" in notice and "Tom Schmitz" in notice
    assert root.joinpath("silesia_ring_2025.csv").read_text().startswith(SEM_HEADER)
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    if pyproject.exists():
        cfg = tomllib.loads(pyproject.read_text())
        assert "data/tracks/*" in cfg["tool"]["setuptools"]["package-data"]["mvm_env"]


def test_cli_writes_plots_and_csv(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["silesia_ring_2025", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "silesia_ring_2025: closed lap" in out
    for suffix in ("_profile.png", "_top.png", ".csv"):
        p = tmp_path / f"silesia_ring_2025{suffix}"
        assert p.exists() and p.stat().st_size > 1000
    # the CSV is a layout (c) file: it loads back as the same road
    t = builtin("silesia_ring_2025")
    back = load_track(tmp_path / "silesia_ring_2025.csv", closed=True, smoothing_m=0.0)
    assert abs(back.length - t.length) < 1e-6
    assert np.max(np.abs(back.z - t.z)) < 1e-3
    assert np.allclose(back.kappa, t.kappa, atol=1e-8)
    assert main([str(tmp_path / "nothing.csv")]) == 2
    assert "nothing.csv" in capsys.readouterr().err


def test_comments_and_blank_lines_keep_file_line_numbers(tmp_path):
    rows = ["# exported by a logger", "", "s,z"] + [f"{i},{0.01 * i}" for i in range(12)]
    rows[3 + 7] = "7,oops"  # file line 11
    f = tmp_path / "commented.csv"
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(TrackError, match=r"commented.csv: line 11, column 'z': value 'oops'"):
        load_track(f)
    rows[3 + 7] = "7,0.07"
    f.write_text("\n".join(rows) + "\n")
    t = load_track(f, smoothing_m=0.0)
    assert t.length == 11.0 and np.allclose(t.grade, 0.01)
