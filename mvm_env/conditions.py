"""Race conditions of the circuit formats: the wind field and its gusts, drawn per episode.

Everything here is reproducible by seed: a reset draws the car (``RANDOMIZE_RANGES`` of
``mvm_env.config``), then the wind (``WIND_RANGES``), then one integer, the gust seed, all
from the env's ``np_random`` (the vector env: that car's generator). The gusts are then a
pure function of (gust seed, control step), so the single env, the vector env and the SB3
adapter give the same gusts bit for bit, however their autoresets interleave.

The wind field (the car's plan view is the track's ``east`` / ``north`` frame):

* a mean wind of speed U [m/s] at the car's height, blowing *from* the compass direction
  ``from_deg`` (clockwise from north, as weather reports give it), constant over the episode;
* gusts: two independent Ornstein-Uhlenbeck processes, along the mean wind (u) and across it
  (v), with standard deviations sigma_u = I U, sigma_v = SIGMA_V_RATIO sigma_u and time scales
  tau_u = L_u / max(U, TAU_MIN_SPEED), tau_v = TAU_V_RATIO tau_u, held over each control step
  and advanced with the exact discretisation g <- a g + sigma sqrt(1 - a^2) xi, a =
  exp(-dt / tau), xi ~ N(0, 1); they start from their stationary distribution;
* the car's components come from the track heading h at its position: with the air velocity
  w and the direction of travel d = (cos h, sin h), head = -w.d (> 0 against the car, < 0 a
  tail wind) and cross = w.n, n = (-sin h, cos h) the car's left (> 0: the air moves to the
  car's left, a wind from its right). The physics takes ``P_V_WIND`` as the head wind
  (``mvm_env.physics.air``): the env writes each car's head component into its row every
  control step. The cross component is reported only (the model has no side force).

Ranges and their sources (``WIND_RANGES``, drawn uniformly when ``randomize`` is on):

* speed U in [0, 4] m/s at the car's height: calm to a moderate breeze. EN 1991-1-4 section
  4.3.2 gives the mean wind at height z as c_r(z) v_b with c_r = k_r ln(z / z0), k_r = 0.19
  for terrain category II (z0 = 0.05 m, grass with isolated obstacles, as around a race
  circuit) and z held at z_min = 2 m below it: c_r(2 m) = 0.70, so 4 m/s at the car is
  5.7 m/s at 10 m (Beaufort 3-4). Shell Eco-marathon Europe 2025 at Silesia Ring ran in
  wind that a guide called "a bit too windy" (marcelburger.com/shell-eco-marathon, 14 June
  2025); stronger wind than this stops the running on track for safety, not for strategy.
* direction uniform over the compass: no prevailing wind is assumed for one race day.
* turbulence intensity I = sigma_u / U in [0.22, 0.36]: EN 1991-1-4 eq. (4.7), I_v =
  k_I / (c_0 ln(z / z0)) with k_I = c_0 = 1 at z_min, for terrain categories I (z0 = 0.01 m,
  z_min = 1 m: 0.22), II (0.27) and III (z0 = 0.3 m, z_min = 5 m: 0.36) (see
  help.idecad.com/ideCAD/wind-turbulence for the formula and its notation).
* integral length scale L_u = 27 m: EN 1991-1-4 Annex B, L(z) = 300 m (z / 200 m)^alpha,
  alpha = 0.67 + 0.05 ln(z0) = 0.52 for category II at z_min = 2 m. tau_u = L_u / U is
  Taylor's frozen-turbulence time at a fixed point (13.7 s at 2 m/s); the car, moving
  through the field, meets gusts faster than that, which this model leaves out.
* lateral gusts: sigma_v = 0.8 sigma_u and L_v = L_u / 3, the ratios of the Kaimal model of
  IEC 61400-1 Annex C (sigma_2 = 0.8 sigma_1, L_2 = 2.7 Lambda against L_1 = 8.1 Lambda).

The other conditions vary with the car (``mvm_env.config.RANDOMIZE_RANGES``), sources in
docs/env.md: grip (Pacejka c1), rolling resistance (roll_scale), driver mass, battery EMF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["GUST_LENGTH_M", "SIGMA_V_RATIO", "TAU_MIN_SPEED", "TAU_V_RATIO", "WIND_DEFAULTS",
           "WIND_KEYS", "WIND_LIMITS", "WIND_RANGES", "Wind", "draw_wind", "gust_normals",
           "gust_series", "wind_components"]

#: Uniform ranges of the wind drawn at reset (randomize=True and no fixed config["wind"]).
WIND_RANGES = {
    "speed": (0.0, 4.0),          # [m/s] mean wind at the car's height
    "from_deg": (0.0, 360.0),     # [deg] direction it blows from, clockwise from north
    "intensity": (0.22, 0.36),    # [-] turbulence intensity sigma_u / U
}
GUST_LENGTH_M = 27.0      # [m] integral length scale of the along-wind gusts (EN 1991-1-4 B)
SIGMA_V_RATIO = 0.8       # sigma_v / sigma_u (IEC 61400-1 Kaimal)
TAU_V_RATIO = 1.0 / 3.0   # L_v / L_u (IEC 61400-1 Kaimal: 2.7 / 8.1)
TAU_MIN_SPEED = 1.0       # [m/s] tau_u = L_u / max(U, this): no infinite time scale in a calm
#: keys of a fixed config["wind"] dict (speed and from_deg required)
WIND_KEYS = ("speed", "from_deg", "intensity", "length_m")


@dataclass(frozen=True)
class Wind:
    """One episode's wind: mean speed and direction, gust intensity and length scale."""

    speed: float = 0.0            # [m/s] mean at the car's height
    from_deg: float = 0.0         # [deg] clockwise from north, where it blows from
    intensity: float = 0.27       # [-] sigma_u / speed
    length_m: float = GUST_LENGTH_M   # [m]

    @property
    def sigma_u(self) -> float:
        return self.intensity * self.speed

    @property
    def sigma_v(self) -> float:
        return SIGMA_V_RATIO * self.sigma_u

    @property
    def tau_u(self) -> float:
        return self.length_m / max(self.speed, TAU_MIN_SPEED)

    @property
    def tau_v(self) -> float:
        return TAU_V_RATIO * self.tau_u

    def mean_vector(self) -> tuple[float, float]:
        """The mean air velocity (east, north) [m/s]: where the air moves to."""
        a = math.radians(self.from_deg)
        return -self.speed * math.sin(a), -self.speed * math.cos(a)

    def as_dict(self) -> dict:
        return {"speed": self.speed, "from_deg": self.from_deg, "intensity": self.intensity,
                "length_m": self.length_m, "sigma_u": self.sigma_u, "sigma_v": self.sigma_v,
                "tau_u": self.tau_u, "tau_v": self.tau_v}


def wind_components(wind: Wind, heading, gust_u=0.0, gust_v=0.0):
    """(head, cross) [m/s] for a car heading ``heading`` [rad, counter-clockwise from east].

    head > 0 blows against the car (a tail wind is negative); cross > 0 moves the air to the
    car's left. ``gust_u`` / ``gust_v`` are the gusts along / across the mean wind.
    """
    a = math.radians(wind.from_deg)
    eu = np.array([-math.sin(a), -math.cos(a)])        # along the mean wind (where it goes)
    ev = np.array([-eu[1], eu[0]])                      # 90 deg counter-clockwise of it
    h = np.asarray(heading, dtype=np.float64)
    we = (wind.speed + gust_u) * eu[0] + gust_v * ev[0]
    wn = (wind.speed + gust_u) * eu[1] + gust_v * ev[1]
    c, s = np.cos(h), np.sin(h)
    return -(we * c + wn * s), -we * s + wn * c


# --- the gust noise: counter-based, so every adapter draws the same -------------------------
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE = np.uint64(1)
_TWO = np.uint64(2)


@njit(cache=True, inline="always")
def _mix64(z):
    """SplitMix64's finaliser (Steele, Lea, Flood 2014): a bijective 64-bit hash."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def _uniform(seed, i):
    """A uniform number in (0, 1) from (seed, i)."""
    z = _mix64(np.uint64(seed) + _GOLDEN * (np.uint64(i) + _ONE))
    return (np.float64(z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def gust_normals(seed, k):
    """Two independent N(0, 1) numbers for control step k of the episode with this gust seed
    (Box-Muller on two hashed uniforms)."""
    i = np.uint64(k) * _TWO
    u1 = _uniform(seed, i)
    u2 = _uniform(seed, i + _ONE)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


def gust_series(wind: Wind, seed: int, n: int, dt: float) -> np.ndarray:
    """(n, 2) gusts (along, across the mean wind) [m/s] over the first n control steps of dt,
    exactly as the env applies them (row k is held over step k)."""
    out = np.zeros((n, 2))
    au, av = math.exp(-dt / wind.tau_u), math.exp(-dt / wind.tau_v)
    gu = gv = 0.0
    for k in range(n):
        xu, xv = gust_normals(float(seed), k)
        if k == 0:
            gu, gv = wind.sigma_u * xu, wind.sigma_v * xv
        else:
            gu = au * gu + wind.sigma_u * math.sqrt(1.0 - au * au) * xu
            gv = av * gv + wind.sigma_v * math.sqrt(1.0 - av * av) * xv
        out[k] = gu, gv
    return out


# --- config values (checked by mvm_env.config) ------------------------------------------------
#: allowed values of a wind's fields: (low, high, unit, low excluded)
WIND_LIMITS = {"speed": (0.0, 30.0, "m/s", False), "from_deg": (-360.0, 720.0, "deg", False),
               "intensity": (0.0, 1.0, "-", False), "length_m": (0.0, 1000.0, "m", True)}
WIND_DEFAULTS = {"intensity": 0.27, "length_m": GUST_LENGTH_M}   # category II


_CALM = {"speed": 0.0, "from_deg": 0.0, "intensity": WIND_DEFAULTS["intensity"]}


def draw_wind(rng: np.random.Generator, ranges) -> Wind:
    """A wind from (name, (low, high) or None) pairs, drawn in WIND_RANGES order (None: the
    calm value)."""
    values = {}
    for key, r in ranges:
        values[key] = _CALM[key] if r is None else float(rng.uniform(r[0], r[1]))
    return Wind(speed=values["speed"], from_deg=values["from_deg"] % 360.0,
                intensity=values["intensity"])
