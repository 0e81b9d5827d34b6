"""Identify the day, then re-plan: a freewheel car's driver that learns its car and the wind
from its own glides and re-solves the DP for them (docs/circuit_metrics.md section 6).

The nominal DP schedule, followed on another day's car and wind, is 6 % above that day's
optimum on the freewheel car; followed on the day's own optimum it is 0.5 %. A glide is a
coast-down test the car makes anyway: no current, the rotor decoupled, so its deceleration is
the road's, the air's and the tyres' alone,

    m_w a = -(roll F_roll(m) + c_air (v + w_head(s))^2 + F_corner + m g grade)     (qs.resistance)

with w_head(s) = U sin(h(s)) + W cos(h(s)) for a steady wind of speed hypot(U, W) from the
bearing atan2(W, U) (``mvm_env.conditions.wind_components``; h the track's heading at s). The
unknowns are the driver's mass (m = m_car + m_driver, m_w with the wheels' inertia), the
rolling-resistance scale and the wind (U, W); everything else is the nominal car and the track
file, which a team has. ``ReplanDriver``:

1. drives the nominal DP schedule (``ScheduleDriver``, ``WINDY_DRIVER``);
2. records, in every period where the car glides decoupled above 2 m/s (``coupled`` = 0, no
   voltage or brake asked, no curvature over 0.02 1/m), the speed, the acceleration (the
   period's speed difference) and where it is;
3. at ``fit_m`` metres (default 400 m, 30 % of the first lap) fits the four unknowns by least
   squares on the reduced model's glide (``qs.coast_accel``), within the env's ranges;
4. re-solves the DP of the whole race for the fitted car and wind (8 s a lap) and from then on
   follows that schedule (its clock, the pace floor and the stop as before).

Only the observation and the nominal car are used: the env's draw is not read. It is a
policy (obs -> action) with per-row state, like the circuit baselines.
"""

from __future__ import annotations

import math

import numpy as np

from .policy import BasePolicy, ObsDecoder

FIT_M = 400.0          # [m] fit and re-plan once this far into the race
MIN_SAMPLES = 60       # glide periods needed to fit (else it keeps the nominal schedule)
BOUNDS = {"m_driver": (50.0, 100.0), "roll_scale": (0.6, 1.5)}
W_MAX = 8.0            # [m/s] bound of each wind component


def fit_day(samples: dict, params, track, fit_mass=True) -> dict:
    """Least-squares (m_driver, roll_scale, U, W) from glide samples {s, v, a, grade, kappa}
    (fit_mass False: m_driver stays the nominal car's)."""
    from scipy.optimize import least_squares

    from mvm_env.conditions import Wind, wind_components

    from .optimal.qs import QSCar, coast_accel

    s, v, a = (np.asarray(samples[k], float) for k in ("s", "v", "a"))
    grade, kappa = np.asarray(samples["grade"], float), np.asarray(samples["kappa"], float)
    sg = np.arange(track.n) * track.ds
    h = np.interp(s % track.length if track.closed else s, sg, np.asarray(track.heading))
    # the head wind is linear in the wind vector: U x (a unit wind from 0 deg) + W x (from 90)
    e0, e90 = (wind_components(Wind(speed=1.0, from_deg=b), h)[0] for b in (0.0, 90.0))
    m0 = float(params.body.m_driver)

    def model(th):
        m, roll, U, W = th if fit_mass else (m0, *th)
        car = QSCar.from_params(params.replace(m_driver=float(m), roll_scale=float(roll)))
        c, (Mx, My), (rx, ry) = car.c, car.M_res, car.mu_roll
        w = U * e0 + W * e90
        return np.array([coast_accel(v[i], grade[i], kappa[i], w[i], False, c, Mx, My, rx, ry)
                         for i in range(len(v))])

    x0 = [float(params.tyre.roll_scale), 0.0, 0.0]
    lo = [BOUNDS["roll_scale"][0], -W_MAX, -W_MAX]
    hi = [BOUNDS["roll_scale"][1], W_MAX, W_MAX]
    scale = [0.1, 1.0, 1.0]
    if fit_mass:
        x0, lo, hi = [m0] + x0, [BOUNDS["m_driver"][0]] + lo, [BOUNDS["m_driver"][1]] + hi
        scale = [10.0] + scale
    r = least_squares(lambda th: model(th) - a, x0, bounds=(lo, hi), x_scale=scale,
                      loss="soft_l1", f_scale=0.05)
    m, roll, U, W = r.x if fit_mass else (m0, *r.x)
    return {"m_driver": float(m), "roll_scale": float(roll),
            "wind_speed": math.hypot(U, W), "wind_from_deg": math.degrees(math.atan2(W, U)) % 360,
            "rms": float(np.sqrt(np.mean(r.fun ** 2))), "n": int(len(v))}


class ReplanDriver(BasePolicy):
    """The nominal schedule until ``fit_m``, then the DP of the fitted day (module docstring)."""

    def __init__(self, decoder: ObsDecoder, fit_m=FIT_M, fit_mass=True, name="replan",
                 log=None):
        from .optimal.freewheel import WINDY_DRIVER, ScheduleDriver, reference

        if decoder.course is None:
            raise ValueError(f"ReplanDriver: {decoder.format!r} is not a circuit format")
        self.dec, self.fit_m, self.name, self.log = decoder, float(fit_m), name, log
        self.fit_mass = fit_mass
        self.fits = {}                  # row -> its first fit (diagnostics)
        self.nominal = ScheduleDriver(reference(decoder.format, decoder.params,
                                                config=decoder.config), decoder, **WINDY_DRIVER)
        self.reset()

    def reset(self):
        self._rows = None

    def _fresh(self):
        return {"driver": self.nominal, "prev": None, "fitted": None,
                "samples": {k: [] for k in ("s", "v", "a", "grade", "kappa")}}

    def act(self, obs):
        d = self.dec(obs)
        n = len(obs)
        if self._rows is None or len(self._rows) != n:
            self._rows = [self._fresh() for _ in range(n)]
        out = np.empty((n, 2), np.float32)
        for j in range(n):
            row = self._rows[j]
            if d["t"][j] <= 0.5 * self.dec.control_dt:
                row = self._rows[j] = self._fresh()
            self._record(row, d, j)
            if row["fitted"] is None and d["x"][j] >= self.fit_m:
                self._replan(row)
                self.fits.setdefault(j, row["fitted"])
            out[j] = row["driver"].act(obs[j:j + 1])[0]
            row["prev"] = (d["x"][j], d["v"][j], out[j].copy(), d["grade_0m"][j],
                           d["kappa_0m"][j], d["s_lap"][j])
        return out

    def _record(self, row, d, j):
        p = row["prev"]
        if p is None or row["fitted"] is not None:
            return
        x0, v0, a_prev, g0, k0, s0 = p
        glide = (a_prev[0] <= -1.0 + 1e-6) and (a_prev[1] <= 0.0) and d["coupled"][j] < 0.5
        if glide and v0 > 2.0 and d["v"][j] > 2.0 and max(abs(k0), abs(d["kappa_0m"][j])) < 0.02:
            sm = row["samples"]
            sm["s"].append(s0 + 0.5 * (d["x"][j] - x0))
            sm["v"].append(0.5 * (v0 + d["v"][j]))
            sm["a"].append((d["v"][j] - v0) / self.dec.control_dt)
            sm["grade"].append(0.5 * (g0 + d["grade_0m"][j]))
            sm["kappa"].append(0.5 * (k0 + d["kappa_0m"][j]))

    def _replan(self, row):
        from .optimal.env_race import race_from_env
        from .optimal.freewheel import WINDY_DRIVER, ScheduleDriver, qs_car
        from .optimal.qs import DP

        sm = row["samples"]
        if len(sm["v"]) < MIN_SAMPLES:
            row["fitted"] = {"n": len(sm["v"]), "kept": "nominal"}
            return
        p = self.dec.params
        day = fit_day(sm, p, self.dec.course.track, fit_mass=self.fit_mass)
        car = p.replace(m_driver=day["m_driver"], roll_scale=day["roll_scale"])
        race = race_from_env(self.dec.config, wind_speed=day["wind_speed"],
                             wind_from_deg=day["wind_from_deg"])
        res = DP(race, qs_car(car), dv=0.05, ds=1.0).solve()
        row["driver"] = ScheduleDriver(res, self.dec, **WINDY_DRIVER)
        row["fitted"] = dict(day, J_plan_Wh=res.Wh)
        if self.log:
            self.log(f"[replan] {day} -> plan {res.Wh:.3f} Wh")
