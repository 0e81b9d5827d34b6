"""Identify the day, then re-plan: a driver that learns its car and the wind from its own
glides (a freewheel car) or from the current it drives with (the paper's car: the torque of
the measured current, ``quasi_steady.drive_accel``) and re-solves the DP for them
(docs/circuit_metrics.md section 6). The freewheel car's case:

The nominal DP schedule, followed on another day's car and wind, is 6 % above that day's
optimum on the freewheel car; followed on the day's own optimum it is 0.5 %. A glide is a
coast-down test the car makes anyway: no current, the rotor decoupled, so its deceleration is
the road's, the air's and the tyres' alone,

    m_w a = -(roll F_roll(m) + c_air (v + w_head(s))^2 + F_corner + m g grade)     (resistance)

with w_head(s) = U sin(h(s)) + W cos(h(s)) for a steady wind of speed hypot(U, W) from the
bearing atan2(W, U) (``mvm_env.conditions.wind_components``; h the track's heading at s). The
unknowns are the driver's mass (m = m_car + m_driver, m_w with the wheels' inertia), the
rolling-resistance scale and the wind (U, W); everything else is the nominal car and the track
file, which a team has. ``ReplanDriver``:

1. drives the nominal DP schedule (``ScheduleDriver``, ``WINDY_DRIVER``);
2. records, in every period where the car glides decoupled above 2 m/s (``coupled`` = 0, no
   voltage or brake asked, no curvature over 0.02 1/m), the speed, the acceleration (the
   period's speed difference) and where it is;
3. at each of ``replan_at`` (default: 150, 250, 400, 600, 800 and 1000 m on one lap; 400 m
   and the ends of laps 1 and 2 in a race of laps, where each re-plan takes 11 times longer
   and the first lap is a small part of the race) fits the unknowns to all glides so far
   (``fit_day``): the most probable day under a prior, the env's documented ranges as a team
   knows them, so that the first glides, along two or three headings, move the plan only as
   far as they can tell;
4. re-solves the rest of the race from the car's own state (``dp.DP.solve_from``: the next
   node at the car's speed, the time left; 2 s a lap) for the fitted car and wind, and from
   then on follows that schedule (its clock, the pace floor and the stop as before). A car
   too late for any schedule keeps the one it has, whose pace floor drives it home. The
   paper car's rest is polished by the NLP (``optimal.circuit.solve_from``) and followed by
   a plan tracker with ``REPLAN_MARGIN`` in hand and the finish guard ``END_GUARD``; its
   samples are coasts and drives, the drives above ``V_MIN_DRIVE``.

A re-plan from the start instead would put the car behind or ahead of the new schedule's
clock, and that catch-up costs more than knowing the day saves (docs/circuit_metrics.md
section 6).

Only the observation and the nominal car are used: the env's draw is not read. It is a
policy (obs -> action) with per-row state, like the circuit baselines.
"""

from __future__ import annotations

import math

import numpy as np

from agents.drivers.policy import BasePolicy, ObsDecoder
from agents.optimal.circuit import solve_from
from agents.optimal.circuit_spec import CircuitSpecError, race_from_env
from agents.optimal.freewheel import WINDY_DRIVER, ScheduleDriver, qs_car, reference
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar, coast_accel, drive_accel
from agents.plan_drivers.plan_tracker import PLAN_DS, PlanTracker, plan_for
from mvm_env.conditions import WIND_RANGES, Wind, wind_components
from mvm_env.config import RANDOMIZE_RANGES

REPLAN_AT = (150.0, 250.0, 400.0, 600.0, 800.0, 1000.0)   # [m] one lap
REPLAN_AT_PAPER = (150.0, 400.0, 800.0)   # [m] the paper car's (each re-plan ~3x as long)
REPLAN_FIRST_RACE = 400.0  # [m] a race of laps, then at the ends of laps 1 and 2
MIN_SAMPLES = 60       # glide periods needed to fit (else it keeps the schedule)
BOUNDS = {"m_driver": (50.0, 100.0), "roll_scale": (0.6, 1.5)}
W_MAX = 8.0            # [m/s] bound of each wind component
#: a glide's acceleration error [m/s^2] (the fits' rms) and how long the gusts keep it [s]:
#: samples within T_CORR are one measurement, not many
SIGMA_A, T_CORR = 0.015, 5.0
#: a sample's kind: a freewheel car's decoupled glide, the paper car's coupled coast (rotor
#: and chain drag), or a drive at the torque of the measured current
GLIDE, COAST, DRIVE = 0, 1, 2
I_MIN = 2.0            # [A] a drive sample's current at both ends of its period
V_MIN = 2.0            # [m/s] a sample's least speed
#: [m/s] a drive sample's least speed: below it a launch's current still follows the driver's
#: voltage steps (and the tyre its launch slip), and the quasi-steady torque of the period's
#: end currents misses the car's acceleration by 5-25 % (a few samples, but a launch's, so
#: they pulled the fitted mass 3-5 kg low on a calm day)
V_MIN_DRIVE = 3.0
SAMPLE_KEYS = ("s", "v", "a", "grade", "kappa", "kind", "M_em", "omega")
REPLAN_MARGIN = 0.3    # [s] the paper car's re-planned tracker finishes this early
END_GUARD = 0.1        # [s] and its finish guard (plan_tracker.PlanTracker end_guard)
#: the re-plan's DP grid (dv [m/s], ds [m]): the freewheel car's, the paper car's
#: (the paper car cruises: its plan needs the finer speed grid, and 4 m steps do as well as 2)
DP_GRID, DP_GRID_PAPER = (0.05, 1.0), (0.025, 4.0)


def prior_sd():
    """The prior's standard deviations: the env's uniform draws (mvm_env.config
    RANDOMIZE_RANGES, mvm_env.conditions WIND_RANGES) as a team knows them; each wind
    component of a speed U(0, b) in a uniform direction has sd b / sqrt(6)."""
    sd = {k: (RANDOMIZE_RANGES[k][1] - RANDOMIZE_RANGES[k][0]) / math.sqrt(12.0)
          for k in ("m_driver", "roll_scale")}
    sd["wind"] = WIND_RANGES["speed"][1] / math.sqrt(6.0)
    return sd


def fit_day(samples: dict, params, track, fit_mass=True, dt=None) -> dict:
    """The most probable (m_driver, roll_scale, U, W) given samples {s, v, a, grade, kappa}
    (and for the paper's car: kind, M_em, omega) and the prior (``prior_sd``, centred on the
    nominal car and no wind): least squares on the reduced model's acceleration (a glide, a
    coupled coast, or a drive at the measured current's torque: ``GLIDE``, ``COAST``,
    ``DRIVE``), each sample weighted 1 / (SIGMA_A sqrt(T_CORR / dt)) (dt: the sampling
    period; None: independent samples). fit_mass False: m_driver stays the nominal car's."""
    from scipy.optimize import least_squares

    s, v, a = (np.asarray(samples[k], float) for k in ("s", "v", "a"))
    grade, kappa = np.asarray(samples["grade"], float), np.asarray(samples["kappa"], float)
    kind = np.asarray(samples.get("kind", np.full(len(v), GLIDE)), int)
    M_em = np.asarray(samples.get("M_em", np.zeros(len(v))), float)
    om = np.asarray(samples.get("omega", np.zeros(len(v))), float)
    sg = np.arange(track.n) * track.ds
    h = np.interp(s % track.length if track.closed else s, sg, np.asarray(track.heading))
    # the head wind is linear in the wind vector: U x (a unit wind from 0 deg) + W x (from 90)
    e0, e90 = (wind_components(Wind(speed=1.0, from_deg=b), h)[0] for b in (0.0, 90.0))
    m0 = float(params.body.m_driver)
    sd = prior_sd()
    w_data = 1.0 / (SIGMA_A * math.sqrt(max(1.0, T_CORR / dt) if dt else 1.0))

    def model(th):
        m, roll, U, W = th if fit_mass else (m0, *th)
        car = QSCar.from_params(params.replace(m_driver=float(m), roll_scale=float(roll)))
        c, (Mx, My), (rx, ry) = car.c, car.M_res, car.mu_roll
        w = U * e0 + W * e90
        return np.array([drive_accel(v[i], M_em[i], om[i], grade[i], kappa[i], w[i], c, Mx, My,
                                     rx, ry) if kind[i] == DRIVE else
                         coast_accel(v[i], grade[i], kappa[i], w[i], kind[i] == COAST, c, Mx,
                                     My, rx, ry) for i in range(len(v))])

    x0 = [float(params.tyre.roll_scale), 0.0, 0.0]
    lo = [BOUNDS["roll_scale"][0], -W_MAX, -W_MAX]
    hi = [BOUNDS["roll_scale"][1], W_MAX, W_MAX]
    prior = [sd["roll_scale"], sd["wind"], sd["wind"]]
    if fit_mass:
        x0, lo, hi = [m0] + x0, [BOUNDS["m_driver"][0]] + lo, [BOUNDS["m_driver"][1]] + hi
        prior = [sd["m_driver"]] + prior
    th0, prior = np.array(x0), np.array(prior)

    def residuals(th):
        return np.concatenate([w_data * (model(th) - a), (th - th0) / prior])

    r = least_squares(residuals, x0, bounds=(lo, hi), x_scale=prior, loss="soft_l1",
                      f_scale=3.0)
    m, roll, U, W = r.x if fit_mass else (m0, *r.x)
    rms = float(np.sqrt(np.mean((r.fun[:len(v)] / w_data) ** 2)))
    return {"m_driver": float(m), "roll_scale": float(roll),
            "wind_speed": math.hypot(U, W), "wind_from_deg": math.degrees(math.atan2(W, U)) % 360,
            "rms": rms, "n": int(len(v))}


class ReplanDriver(BasePolicy):
    """The nominal schedule, re-planned at each of ``replan_at`` (module docstring)."""

    def __init__(self, decoder: ObsDecoder, replan_at=None, fit_mass=True, name="replan",
                 log=None, dp_grid=None, nlp=True, margin=REPLAN_MARGIN,
                 end_guard=END_GUARD):
        if decoder.course is None:
            raise ValueError(f"ReplanDriver: {decoder.format!r} is not a circuit format")
        self.freewheel = bool(decoder.params.powertrain.freewheel)
        self.fit_mass = True if fit_mass is None else bool(fit_mass)
        self.dp_grid = tuple(dp_grid or (DP_GRID if self.freewheel else DP_GRID_PAPER))
        self.dec, self.name, self.log, self.nlp = decoder, name, log, bool(nlp)
        self.margin, self.end_guard = float(margin), end_guard
        race = race_from_env(decoder.config)
        if replan_at is None:       # a race of laps: its first lap is a small part of it
            L = race.lap_length
            one = REPLAN_AT if self.freewheel else REPLAN_AT_PAPER
            at = one if race.laps == 1 else (REPLAN_FIRST_RACE, L, 2 * L)
            replan_at = [x for x in at if x < race.distance]    # a short track: fewer
        self.replan_at = np.sort(np.asarray(replan_at, float))
        if not (np.all(np.isfinite(self.replan_at)) and np.all(self.replan_at > 0.0)
                and np.all(self.replan_at < race.distance)):
            raise ValueError(f"ReplanDriver: replan_at = {replan_at!r}: distances in "
                             f"(0, {race.distance:.1f}) m")
        if self.freewheel:
            self.nominal = ScheduleDriver(reference(decoder.format, decoder.params,
                                                    config=decoder.config), decoder,
                                          **WINDY_DRIVER)
        else:                       # the paper's car: the plan tracker, one per row (it has state)

            self.nominal_plan = plan_for(decoder.config, decoder.params)
            self._L_sr = QSCar.from_params(decoder.params).L_sr    # the motor is the team's own
        self.reset()

    def reset(self):
        self._rows = None
        self.fits = {}                  # row -> its first episode's fits, in order

    def _fresh(self):
        if self.freewheel:
            driver = self.nominal
        else:
            driver = PlanTracker(self.dec, plan=self.nominal_plan)
        return {"driver": driver, "prev": None, "next": 0, "fits": [],
                "samples": {k: [] for k in SAMPLE_KEYS}}

    def M_em(self, I):
        """The series motor's torque L_sr(I) I^2 [N*m] at a measured current I [A]."""
        return float(np.interp(I, *self._L_sr)) * I * I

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
            k = row["next"]
            if k < self.replan_at.size and d["x"][j] >= self.replan_at[k]:
                row["next"] = int(np.searchsorted(self.replan_at, d["x"][j], side="right"))
                self._replan(row, d, j)
            out[j] = row["driver"].act(obs[j:j + 1])[0]
            row["prev"] = (d["x"][j], d["v"][j], out[j].copy(), d["grade_0m"][j],
                           d["kappa_0m"][j], d["s_lap"][j], d["I"][j], d["omega_motor"][j])
        return out

    def _kind(self, a_prev, I0, I1, coupled):
        """The period's sample kind (GLIDE, COAST, DRIVE) or None: no brake, and a freewheel
        car's decoupled glide; the paper car's coast at no current or drive at some."""
        if a_prev[1] > 0.0:
            return None
        off = a_prev[0] <= -1.0 + 1e-6
        if self.freewheel:
            return GLIDE if off and coupled < 0.5 else None
        if off and max(I0, I1) < 0.5:
            return COAST
        if not off and min(I0, I1) > I_MIN:
            return DRIVE
        return None

    def _record(self, row, d, j):
        p = row["prev"]
        if p is None:
            return
        x0, v0, a_prev, g0, k0, s0, I0, om0 = p
        kind = self._kind(a_prev, I0, d["I"][j], d["coupled"][j])
        v_min = V_MIN_DRIVE if kind == DRIVE else V_MIN
        if kind is None or min(v0, d["v"][j]) <= v_min or \
                max(abs(k0), abs(d["kappa_0m"][j])) >= 0.02:
            return
        sm = row["samples"]
        sm["s"].append(s0 + 0.5 * (d["x"][j] - x0))
        sm["v"].append(0.5 * (v0 + d["v"][j]))
        sm["a"].append((d["v"][j] - v0) / self.dec.control_dt)
        sm["grade"].append(0.5 * (g0 + d["grade_0m"][j]))
        sm["kappa"].append(0.5 * (k0 + d["kappa_0m"][j]))
        sm["kind"].append(kind)
        sm["M_em"].append(0.5 * (self.M_em(I0) + self.M_em(d["I"][j])) if kind == DRIVE
                          else 0.0)
        sm["omega"].append(0.5 * (om0 + d["omega_motor"][j]))

    def day(self, row, j):
        """The fitted day {m_driver, roll_scale, wind_speed, wind_from_deg, ...}, or None
        while the glides are too few."""
        sm = row["samples"]
        if len(sm["v"]) < MIN_SAMPLES:
            return None
        return fit_day(sm, self.dec.params, self.dec.course.track, fit_mass=self.fit_mass,
                       dt=self.dec.control_dt)

    def _tracker(self, res, old):
        """The paper car's plan tracker on the re-planned rest of the race (the DP's speed,
        clock and drive voltage), carrying on the old tracker's stop state; its PI integral
        starts again."""
        V = np.where(np.asarray(res.I) > 1e-3, res.V, 0.0)
        # the rest of the plan uses all the time left: keep time in hand, but never more
        # than half of what is left
        T_left = float(self.dec.task.time_limit) - float(res.t[0])
        new = PlanTracker(self.dec, plan={"x": res.x, "v": res.v, "t": res.t, "V": V},
                          margin=min(self.margin, 0.5 * T_left), end_guard=self.end_guard)
        if old._state is not None:
            new._state = {k: v.copy() for k, v in old._state.items()}
            # the PI integral learnt the old plan's offset from the day; the new plan's
            # feed-forward is the fitted day's, so it starts again from zero
            new._state["i"][:] = 0.0
        return new

    def _polish(self, race, car, res, d, j):
        """The paper car's DP rest of a one-lap race polished by the NLP on the plan's own
        step (its DP grid costs ~0.1 % on a lap); the DP's if IPOPT does not converge."""
        if not self.nlp or race.laps > 1:   # a race of laps: ~7000 NLP steps a re-plan
            return res
        out = solve_from(race, car, float(d["x"][j]), float(d["v"][j]), float(d["t"][j]),
                         warm={"x": res.x, "v": res.v, "I": res.I}, ds=PLAN_DS)
        return _Rest(out) if out["success"] else res

    def _replan(self, row, d, j):
        """Re-solve the rest of the race from the car's state for the day fitted so far."""
        day = self.day(row, j)
        # the rollout steps a finished row on into its next episode: keep the first's fits
        if not row["fits"]:
            self.fits.setdefault(j, row["fits"])
        if day is None:
            row["fits"].append({"x": float(d["x"][j]), "n": len(row["samples"]["v"]),
                                "kept": "schedule"})
            return
        p = self.dec.params
        car = p.replace(m_driver=day["m_driver"], roll_scale=day["roll_scale"])
        race = race_from_env(self.dec.config, wind_speed=day["wind_speed"],
                             wind_from_deg=day["wind_from_deg"])
        dv, ds = self.dp_grid
        try:
            res = DP(race, qs_car(car), dv=dv, ds=ds).solve_from(
                float(d["x"][j]), float(d["v"][j]), float(d["t"][j]),
                bool(d["coupled"][j] > 0.5))
        except CircuitSpecError as e:     # too late for any schedule: the pace floor's job
            row["fits"].append(dict(day, x=float(d["x"][j]), kept="schedule", error=str(e)))
            return
        if self.freewheel:
            row["driver"] = ScheduleDriver(res, self.dec, **WINDY_DRIVER)
        else:
            res = self._polish(race, qs_car(car), res, d, j)
            row["driver"] = self._tracker(res, row["driver"])
        row["fits"].append(dict(day, x=float(d["x"][j]), J_rest_Wh=res.Wh,
                                rest="nlp" if isinstance(res, _Rest) else "dp"))
        if self.log:
            self.log(f"[replan] row {j} at {d['x'][j]:.0f} m: {day} -> rest {res.Wh:.3f} Wh")


class _Rest:
    """An NLP rest of the race in the DP result's terms (x, v, t, V, I, Wh)."""

    def __init__(self, out: dict):
        self.x, self.v, self.t = out["x"], out["v"], out["t"]
        self.V, self.I, self.Wh = out["V"], out["I"], out["Wh"]
