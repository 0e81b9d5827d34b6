"""The reference optimum of a circuit race: a distance-domain NLP of the quasi-steady model
(CasADi / IPOPT), warm-started from the DP of ``dp``, and its replay through the full physics.

Transcription (docs/circuits.md)
--------------------------------
Nodes x_0..x_N of ``course.course`` (uniform steps between the stops). Decision variables: the
speed v_k at every node, and per step the motor current I_k >= 0 and a brake force Fb_k >= 0.
Per step, with a = (v_(k+1)^2 - v_k^2) / (2 ds), v = (v_k + v_(k+1)) / 2, dt = 2 ds / (v_k +
v_(k+1)) (constant acceleration over the step: the DP's own step):

    i12 / R chain(L_sr(I) I^2 - M_res(omega_m) - J_r i12 a / R) = m_w a + F_res(v) + Fb
    V = 2 c / (1 + sqrt(1 - 4 R_batt I c / V_batt^2)),  c = R_m I + L_sr(I) I omega_m  <= V_batt
    m_w a + F_res <= c1 e F_nb (grip),  mu_y = v^2 |kappa| / g_n <= 0.95 c1 (the corner)
    sum_k dt_k <= T_limit;   minimise sum_k V_k I_k dt_k

with the quasi-steady model (chain(M) = eta M driving, M / eta driven, smoothed over 0.01 N*m;
the freewheel option: only eta max(M, 0), smoothed). L_sr, M_res are the car's tables
(clamped linear, agents.optimal.casadi_model.interp). Standing start v_0 = 0, stops v = 0, a flying
lap v_0 = v_N. IPOPT (MUMPS, exact Hessian), tol 1e-8 on the scaled problem.

Replay: a speed-tracking driver on the optimum's v(x) (``ReplayDriver``, on the tracking law
of ``agents.drivers.tracking``: feed-forward, the optimum's V per step; a proportional
correction on the speed error; a time-keeping term that speeds the reference up by the lag
behind the optimum's t(x); into a stop it brakes once stopping at the point needs
tracking.A_STOP, as the optimum does, and relaunches with the voltage of the optimum's first
step after it) drives the full physics (mvm_env.physics.rk4_period on the track, from
exact rest); its recorded V, brake schedule is then run through
``mvm_env.simulate(track=...)``, which gives the result: energy at the line, time, any
PhysicsError.

    python -m agents circuit-optimum --race lap            # one lap: solve, refine, replay
    python -m agents circuit-optimum --race race           # the 11-lap race
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from agents.drivers.tracking import creep, plan_clock, speed_reference, stop_brake
from agents.optimal.circuit_spec import CircuitRace, CircuitSpecError
from agents.optimal.course import course, rest_start
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import (
    C_BUCK,
    C_C1,
    C_CAIR,
    C_CS,
    C_ETA,
    C_FNB,
    C_FNF,
    C_G,
    C_I12,
    C_J_R,
    C_M_TOT,
    C_M_W,
    C_R,
    C_R_B,
    C_R_M,
    C_ROLL,
    C_SLIP,
    C_V_B,
    C_V_WIND,
    QSCar,
)
from mvm_env import CarParams
from mvm_env.physics import N_STATE, pack, rk4_period
from mvm_env.physics import layout as PL
from mvm_env.simulate import PhysicsError, simulate
from mvm_env.tasks import WH
from mvm_env.track import Track, get_track

EPS_CHAIN = 0.01       # [N*m] smoothing of the chain's kink (eta driving, 1/eta driven)
EPS_FORCE = 1.0        # [N] smoothing of max(F, 0) in the slip
CORNER_MARGIN = 0.95   # mu_y <= this * c1
V_FLOOR = 0.05         # [m/s] lower bound of a free node's speed (dt = 2 ds / (v0 + v1))

# the replay (``ReplayDriver``, ``replay``)
I_DRIVES = 1e-3        # [A] a step drives if the optimum's current exceeds this (else V_ff = 0)
FB_BRAKES = 1.0        # [N] a step brakes if the optimum's brake force exceeds this
V_OVER = 0.3           # [m/s] over the reference by more, with no drive asked: brake
K_BRAKE = 200.0        # [N s/m] brake force on the speed over the reference, on the optimum's
#: [m] at rest within this before the stop point the stop is made (the creep ends there too)
STOP_REACH_M = 3.0
#: the relaunch holds the optimum's launch voltage until LAUNCH_M [m] past the stop point and
#: V_LAUNCHED [m/s]: nearer, and slower, the speed feedback would ask for the voltage of a
#: step the car has not reached
LAUNCH_M = 1.0
V_LAUNCHED = 1.0
#: the replay gives up after this many time limits (a car that cannot finish stops somewhere)
MAX_LIMITS = 3.0
#: [m] the straight road of a straight race: at least this long, and RUN_OUT_M past the line
STRAIGHT_M = 2000.0
RUN_OUT_M = 100.0
STOP_TOL_M = 5.0       # [m] the scoring counts a stop at rest within this of the stop point


def _ca():
    import casadi as ca
    try:
        ca.GlobalOptions.setNumpyMode(-1)     # the legacy behaviour, without its notice
    except AttributeError:
        pass
    return ca


def smooth_interp(xs, ys, q, frac=0.05):
    """The clamped piecewise-linear table (xs, ys) at q with every kink rounded: a sum of
    ramps max(q - x_j, 0), each replaced by 0.5 (d + sqrt(d^2 + eps_j^2)) with eps_j = frac
    times the shorter neighbouring knot spacing (C-infinity, so IPOPT's Newton steps see
    no kink; off the table by at most |slope change| eps_j / 2 at a knot). Below the first
    knot and above the last the table's end slopes continue (the model stays inside)."""
    ca = _ca()
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    n = len(xs)
    if n == 1:
        return ys[0] + 0.0 * q
    s = np.diff(ys) / np.diff(xs)
    out = ys[0] + s[0] * (q - xs[0])
    h = np.diff(xs)
    for j in range(1, n - 1):
        ds_ = s[j] - s[j - 1]
        if abs(ds_) <= 1e-12 * max(abs(s[j]), abs(s[j - 1])):
            continue
        eps = frac * min(h[j - 1], h[j])
        d = q - xs[j]
        out = out + ds_ * 0.5 * (d + ca.sqrt(d * d + eps * eps))
    return out


def step_function(car: QSCar):
    """casadi Function (v0, v1, I, Fb, q) -> (residual [N], V [V], grip [N], mu_y, E [J],
    dt [s]) of one step; q = (ds, grade, kappa, w_head, F_roll, F_nb, g_n)."""
    ca = _ca()
    interp = smooth_interp
    c = car.c
    v0, v1, I, Fb = (ca.SX.sym(n) for n in ("v0", "v1", "I", "Fb"))
    q = ca.SX.sym("q", 7)
    ds, grade, kappa, wh, F_roll, F_nb, g_n = (q[i] for i in range(7))
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    vs = v0 + v1
    v = 0.5 * vs
    a = (v1 * v1 - v0 * v0) / (2 * ds)
    dt = 2 * ds / vs
    vr = v + wh + c[C_V_WIND]
    F_air = c[C_CAIR] * vr * ca.sqrt(vr * vr + 1e-4)
    mu_y = v * v * kappa / g_n
    F_c = mu_y * mu_y / c[C_CS] * c[C_M_TOT] * g_n
    F_res = F_roll + F_air + F_c + c[C_M_TOT] * c[C_G] * grade
    e = ca.sqrt(ca.fmax(1 - (mu_y / c[C_C1]) ** 2, 1e-6))
    F_req = c[C_M_W] * a + F_res
    F_pos = 0.5 * (F_req + ca.sqrt(F_req * F_req + EPS_FORCE ** 2))
    slip = F_pos / (c[C_CS] * e * F_nb) if c[C_SLIP] else 0.0
    omega_m = i12 * v / (R * (1 - slip))
    Lx, Ly = car.L_sr
    L_sr = interp(Lx, Ly, I)
    M_em = L_sr * I * I
    M_res = interp(car.M_res[0], car.M_res[1], omega_m)
    M_in = M_em - M_res - c[C_J_R] * i12 * a / R
    root = ca.sqrt(M_in * M_in + EPS_CHAIN ** 2)
    if car.freewheel:
        chain = eta * 0.5 * (M_in + root)
    else:
        chain = 0.5 * (eta + 1 / eta) * M_in + 0.5 * (eta - 1 / eta) * root
    resid = i12 / R * chain - (F_req + Fb)
    cc = c[C_R_M] * I + L_sr * I * omega_m
    if c[C_BUCK]:
        aq = c[C_R_B] * I / c[C_V_B] ** 2
        V = 2 * cc / (1 + ca.sqrt(ca.fmax(1 - 4 * aq * cc, 1e-9)))
    else:
        V = cc + c[C_R_B] * I
    grip = F_req - c[C_C1] * e * F_nb
    E = V * I * dt
    return ca.Function("step", [v0, v1, I, Fb, q], [resid, V, grip, mu_y, E, dt],
                       ["v0", "v1", "I", "Fb", "q"], ["resid", "V", "grip", "mu_y", "E", "dt"])


def step_params(car: QSCar, cr) -> np.ndarray:
    """(7, N) numeric step parameters q of a course."""
    c = car.c
    r = cr.road_id
    grade = cr.grade[r]
    g_n = c[C_G] * np.sqrt(1 - grade ** 2)
    F_nf, F_nb = c[C_FNF] * g_n / c[C_G], c[C_FNB] * g_n / c[C_G]
    rx, ry = car.mu_roll
    F_roll = c[C_ROLL] * (np.interp(0.5 * F_nf, rx, ry) * F_nf + np.interp(0.5 * F_nb, rx, ry)
                          * F_nb)
    return np.vstack([cr.ds, grade, cr.kappa[r], cr.w_head[r], F_roll, F_nb, g_n])


class CircuitNLP:
    """The NLP of one race on one grid (see the module docstring); start: (x, v, t) of a car,
    for the rest of the race from there (``course.rest_start``; x, t and T are the race's)."""

    V_SCALE, I_SCALE, F_SCALE, R_SCALE = 10.0, 100.0, 100.0, 100.0

    def __init__(self, spec: CircuitRace, car: QSCar | None = None, ds=1.0, v_max=None,
                 start=None):
        ca = _ca()
        self.spec, self.car, self.ds = spec, car or QSCar.from_params(), ds
        self.cr = cr = course(spec, ds)
        T_lim, self.t0 = spec.time_limit, 0.0
        if start is not None:       # the rest of the race from a car at x, v, t
            x0, v0, t = start
            ks, self.t0 = rest_start(cr, x0, v0, t)
            fixed = cr.fixed[ks:].copy()
            fixed[0] = v0
            self.cr = cr = replace(cr, x=cr.x[ks:], ds=cr.ds[ks:], fixed=fixed,
                                   road_id=cr.road_id[ks:])
            T_lim = spec.time_limit - self.t0
        N = self.N = len(cr.ds)
        c = self.car.c
        self.v_max = v_max or min(max(2.0 * spec.distance / spec.time_limit, 8.0), 16.0)
        self.q = step_params(self.car, cr)
        self.step = step_function(self.car)
        Fm = self.step.map(N)
        w = ca.MX.sym("w", 3 * N + 1)
        v = w[:N + 1] * self.V_SCALE
        I = w[N + 1:2 * N + 1] * self.I_SCALE
        Fb = w[2 * N + 1:] * self.F_SCALE
        resid, V, grip, mu_y, E, dt = Fm(v[:-1].T, v[1:].T, I.T, Fb.T, self.q)
        self.E_scale = max(50.0 * spec.distance, 1.0)       # ~ the energy [J]
        f = ca.sum2(E) / self.E_scale
        g = [resid.T / self.R_SCALE, V.T, grip.T / self.R_SCALE, mu_y.T, ca.sum2(dt)]
        lbg = [np.zeros(N), np.full(N, -np.inf), np.full(N, -np.inf), np.full(N, -np.inf),
               [-np.inf]]
        ubg = [np.zeros(N), np.full(N, c[C_V_B]), np.zeros(N),
               np.full(N, CORNER_MARGIN * c[C_C1]), [T_lim]]
        if spec.start == "flying" and start is None:    # the rest of a race ends free
            g.append(v[0] - v[-1])
            lbg.append([0.0])
            ubg.append([0.0])
        self.g_fun = ca.Function("g", [w], [ca.vertcat(*g)])
        self.parts = ca.Function("parts", [w], [v, I, Fb, V.T, E.T, dt.T, resid.T, grip.T])
        self.nlp = {"x": w, "f": f, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbx = np.concatenate([np.full(N + 1, V_FLOOR / self.V_SCALE), np.zeros(2 * N)])
        ubx = np.concatenate([np.full(N + 1, self.v_max / self.V_SCALE),
                              np.full(N, float(self.car.L_sr[0][-1]) / self.I_SCALE),
                              np.full(N, 3000.0 / self.F_SCALE)])
        for k, fv in enumerate(cr.fixed):
            if not np.isnan(fv):
                lbx[k] = ubx[k] = fv / self.V_SCALE
        self.lbx, self.ubx = lbx, ubx
        self._solver = None

    def solver(self, tol=1e-8, max_iter=3000):
        ca = _ca()
        if self._solver is None:
            opts = {"ipopt.linear_solver": "mumps", "ipopt.print_level": 0, "print_time": False,
                    "ipopt.sb": "yes", "ipopt.tol": tol, "ipopt.max_iter": max_iter,
                    "ipopt.mu_strategy": "adaptive", "ipopt.acceptable_iter": 0,
                    "expand": True}
            self._solver = ca.nlpsol("circuit", "ipopt", self.nlp, opts)
        return self._solver

    def warm_from(self, x, v, x_step=None, I_step=None):
        """Initial w from a speed profile v(x) (and a current per step, else 0)."""
        cr, N = self.cr, self.N
        vn = np.interp(cr.x, x, v)
        lb, ub = self.lbx[:N + 1] * self.V_SCALE, self.ubx[:N + 1] * self.V_SCALE
        vn = np.clip(vn, lb, ub)
        fixed = ~np.isnan(cr.fixed)
        vn[fixed] = cr.fixed[fixed]
        xm = 0.5 * (cr.x[1:] + cr.x[:-1])
        In = np.zeros(N) if I_step is None else np.interp(xm, x_step, I_step)
        res = np.asarray(self.step.map(N)(vn[:-1], vn[1:], In, np.zeros(N), self.q)[0]).ravel()
        Fb = np.maximum(res, 0.0)
        return np.concatenate([vn / self.V_SCALE, In / self.I_SCALE, Fb / self.F_SCALE])

    def solve(self, w0, tol=1e-8, max_iter=3000) -> dict:
        S = self.solver(tol, max_iter)
        t0 = time.perf_counter()
        r = S(x0=w0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        sec = time.perf_counter() - t0
        st = S.stats()
        w = np.asarray(r["x"]).ravel()
        v, I, Fb, V, E, dt, resid, grip = (np.asarray(a).ravel() for a in self.parts(w))
        g = np.asarray(self.g_fun(w)).ravel()
        viol = float(np.max(np.concatenate([np.maximum(self.lbg - g, 0),
                                            np.maximum(g - self.ubg, 0)])))
        it = st.get("iterations", {})
        return dict(status=st["return_status"], success=bool(st["success"]),
                    iterations=int(st["iter_count"]), seconds=sec, w=w, J=float(E.sum()),
                    Wh=float(E.sum() / WH), T=self.t0 + float(dt.sum()), x=self.cr.x, v=v,
                    I=I, Fb=Fb, V=V, E=E, dt=dt,
                    t=self.t0 + np.concatenate([[0.0], np.cumsum(dt)]),
                    max_resid=float(np.abs(resid).max()), max_violation=viol,
                    inf_pr=float(it["inf_pr"][-1]) if it else math.nan,
                    inf_du=float(it["inf_du"][-1]) if it else math.nan, ds=self.ds, N=self.N)


def solve_circuit(spec: CircuitRace, car: QSCar | None = None, ds=1.0, dp_grid=(0.05, 2.0),
                  warm=None, tol=1e-8, log=print) -> dict:
    """The NLP optimum on step ds, warm-started from the DP on dp_grid (dv, ds) or from a
    previous result ``warm`` (a dict of this function)."""
    car = car or QSCar.from_params()
    t0 = time.perf_counter()
    dp_info = None
    if warm is None:
        dp = DP(spec if spec.laps == 1 else spec, car, dv=dp_grid[0], ds=dp_grid[1])
        res = dp.solve()
        xm = 0.5 * (res.x[1:] + res.x[:-1])
        warm = dict(x=res.x, v=res.v, xm=xm, I=res.I)
        dp_info = dict(J=res.E, Wh=res.Wh, seconds=res.seconds, dv=dp_grid[0], ds=dp_grid[1])
        log(f"[{spec.name}] DP warm start ({dp_grid}): {res.Wh:.3f} Wh in {res.seconds:.1f} s")
    else:
        warm = dict(x=warm["x"], v=warm["v"], xm=0.5 * (warm["x"][1:] + warm["x"][:-1]),
                    I=warm["I"])
    nlp = CircuitNLP(spec, car, ds)
    t1 = time.perf_counter()
    w0 = nlp.warm_from(warm["x"], warm["v"], warm["xm"], warm["I"])
    out = nlp.solve(w0, tol=tol)
    out["build_seconds"] = t1 - t0 - (dp_info["seconds"] if dp_info else 0.0)
    out["total_seconds"] = time.perf_counter() - t0
    out["dp"] = dp_info
    log(f"[{spec.name}] NLP ds = {ds} m (N = {nlp.N}): {out['status']} after "
        f"{out['iterations']} iterations, {out['seconds']:.1f} s; J* = {out['Wh']:.4f} Wh, "
        f"T = {out['T']:.3f} s, inf_pr {out['inf_pr']:.1e}, inf_du {out['inf_du']:.1e}")
    return out


def solve_from(spec: CircuitRace, car: QSCar, x, v, t, warm, ds=2.0, tol=1e-8) -> dict:
    """The NLP optimum of the rest of the race from a car at x [m] with speed v [m/s] at
    time t [s] (as ``dp.DP.solve_from``: from the next node, reached at v, or from the node
    before a stop just ahead), warm-started from ``warm`` (x, v, I: a DP's rest). Its x and t
    are the race's; T the time at the line."""
    nlp = CircuitNLP(spec, car, ds, start=(x, float(v), t))
    x_w = np.asarray(warm["x"], float)
    w0 = nlp.warm_from(x_w, warm["v"], 0.5 * (x_w[1:] + x_w[:-1]), warm["I"])
    return nlp.solve(w0, tol=tol)


def refine(spec, car=None, ds_list=(2.0, 1.0, 0.5), log=print) -> list:
    """The NLP on successively halved steps (each warm-started from the previous)."""
    out, prev = [], None
    for ds in ds_list:
        r = solve_circuit(spec, car, ds, warm=prev, log=log)
        out.append(r)
        prev = r
    return out


# --- replay through the full model ------------------------------------------------------------
def replay(opt: dict, spec: CircuitRace, params: CarParams | None = None, control_dt=0.05,
           k_v=0.5, k_t=0.05, time_margin=0.2, log=print, head_wind=None) -> dict:
    """Drive the optimum's v(x) with a speed-tracking driver on the full physics, then run
    the recorded schedule through ``mvm_env.simulate`` on the track; returns the result.

    The driver (``ReplayDriver``, run by ``drive_full_model``): V = V_ff(x) + k_v V_batt
    (v_ref - v), v_ref = v_opt(x + v dt / 2) (1 + k_t lag), lag = t - t_opt(x) (T_limit -
    time_margin) / T_opt (time-keeping on a schedule that finishes time_margin seconds early:
    behind it by 1 s raises the reference by k_t); brake where the optimum brakes or the car
    is above the reference by V_OVER with no drive asked. The result: ``score_replay``.

    head_wind: a function (x [m], t [s]) -> head wind [m/s] written into the car's
    ``P_V_WIND`` before every control period (as the env's ``apply_wind`` does);
    ``mvm_env.simulate`` has no position-dependent wind, so then only the schedule is returned
    (V, M, periods) and the caller runs it in the env (``agents.optimal.episode``).
    """
    params = params or CarParams()
    track = replay_track(spec)
    if spec.start != "standing" or spec.start_at != 0.0:
        raise CircuitSpecError(f"{spec.name}: the replay starts from rest at the lap line "
                               "(start='standing', start_at=0)")
    driver = ReplayDriver(opt, spec, params, control_dt, k_v, k_t, time_margin)
    n_max = int(MAX_LIMITS * spec.time_limit / control_dt)
    V, M, y = drive_full_model(driver, params, track, spec.distance, n_max, head_wind)
    out = dict(periods=len(V), control_dt=control_dt, V=V, M=M)
    if head_wind is not None:
        out.update(driver_x=float(y[PL.X]), driver_T=len(V) * control_dt,
                   driver_E=float(y[PL.E_BATT]), driver_fault=float(y[PL.FAULT]))
        return out
    out.update(score_replay(V, M, opt, spec, params, track, control_dt, log))
    return out


def replay_track(spec: CircuitRace) -> Track:
    """The road the replay drives: the race's track, or a straight one past the line."""
    if spec.track == "straight":
        return Track.straight(max(STRAIGHT_M, spec.distance + RUN_OUT_M))
    return get_track(spec.track)


class ReplayDriver:
    """The speed-tracking driver of an NLP optimum, for one car in the full model.

    The tracking law of ``agents.drivers.tracking`` on the optimum's v(x) and its clock
    stretched to end time_margin s before the limit (lag floor LAG_MIN, no cap; the creep
    from 15 m to STOP_REACH_M before a stop point); V = V_ff(x) + k_v V_batt (v_ref - v),
    V_ff the optimum's voltage per step where it drives (current > I_DRIVES). Braking where
    the optimum brakes (Fb > FB_BRAKES) or the car runs V_OVER over the reference with no
    drive asked: the optimum's brake force plus K_BRAKE per m/s over, as a torque. Into a
    stop the drivers' stop brake (``tracking.stop_brake``); at rest within STOP_REACH_M of
    the point the stop is made, and the relaunch holds the voltage of the optimum's first
    step after it (LAUNCH_M past the point, V_LAUNCHED). ``act`` keeps that stop state.
    """

    def __init__(self, opt: dict, spec: CircuitRace, params: CarParams, control_dt=0.05,
                 k_v=0.5, k_t=0.05, time_margin=0.2):
        self.x, self.v = opt["x"], opt["v"]
        self.t = plan_clock(opt["t"], spec.time_limit - time_margin)
        self.n_step = len(self.x) - 1
        self.V_ff, self.Fb = opt["V"] * (opt["I"] > I_DRIVES), opt["Fb"]
        self.stops = spec.stop_positions()
        self.params, self.dt, self.k_v, self.k_t = params, control_dt, k_v, k_t
        self.V_batt, self.M_max = params.battery.V_batt, params.brakes.M_brake_max
        self.R = params.tyre.R
        self.stop_i, self.launching, self.V_launch, self.x_prev = 0, False, 0.0, -math.inf

    def act(self, x, v, t) -> tuple:
        """(V [V], M_brake [N*m]) for the car at x [m], v [m/s], time t [s]."""
        k = int(np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, self.n_step - 1))
        x_s = self.stops[self.stop_i] if self.stop_i < len(self.stops) else math.inf
        v_ref = speed_reference(x, v, t, self.x, self.v, self.t, self.dt, self.k_t).v_ref
        v_ref = float(creep(v_ref, x_s - x, d_near=STOP_REACH_M)[0])
        Vc = self.V_ff[k] + self.k_v * self.V_batt * (v_ref - v)   # V* per step, as the NLP
        Vc = min(max(Vc, 0.0), self.V_batt)
        Mc = 0.0
        if self.Fb[k] > FB_BRAKES or (self.V_ff[k] == 0.0 and v > v_ref + V_OVER):
            Mc = min(self.M_max, max(0.0, (self.Fb[k] + K_BRAKE * (v - v_ref)) * self.R))
            Vc = 0.0
        # the stop: the optimum carries its speed and brakes hard over its last metres
        hard, f_stop = stop_brake(v, x_s - x, self.params)
        if hard or (x > x_s - STOP_REACH_M and v <= 0.0):
            if v > 0.0:
                Vc, Mc = 0.0, float(f_stop) * self.M_max
            else:
                self.stop_i, self.launching, self.x_prev = self.stop_i + 1, True, x_s
                k_launch = min(np.searchsorted(self.x, x_s), self.n_step - 1)
                self.V_launch = float(self.V_ff[k_launch])
        if self.launching:      # the optimum's first step after its stop
            Vc, Mc = self.V_launch, 0.0
            self.launching = v < V_LAUNCHED or x < self.x_prev + LAUNCH_M
        return Vc, Mc


def drive_full_model(driver: ReplayDriver, params: CarParams, track: Track, distance: float,
                     n_max: int, head_wind=None) -> tuple:
    """(V, M_brake, final state): the driver on the full physics (``rk4_period`` on the track,
    from exact rest), one control period of driver.dt at a time, until the line, n_max periods
    or a fault. head_wind: (x, t) -> head wind [m/s] written into the car before each period."""
    p, tab = pack(params, track=track)
    y = np.zeros(N_STATE)
    Vs, Ms = [], []
    t = 0.0
    while y[PL.X] < distance and len(Vs) < n_max:
        x, v = y[PL.X], y[PL.V_S]
        Vc, Mc = driver.act(x, v, t)
        Vs.append(Vc)
        Ms.append(Mc)
        if head_wind is not None:
            p[PL.P_V_WIND] = head_wind(x, t)
        rk4_period(y, Vc, Mc, p, tab, driver.dt, 0)
        t += driver.dt
        if y[PL.FAULT] != 0.0:
            break
    return np.array(Vs), np.array(Ms), y


def score_replay(V, M, opt: dict, spec: CircuitRace, params: CarParams, track: Track,
                 control_dt: float, log=print) -> dict:
    """A recorded schedule run open loop through ``mvm_env.simulate`` on the track: finished,
    T, within_limit, J / Wh at the line, stops_made, and the gap to the optimum's reduced J*
    (or finished False and the crash)."""
    try:
        tel = simulate(len(V) * control_dt, V, M, params=params, control_dt=control_dt,
                       track=track)
    except PhysicsError as e:
        log(f"[{spec.name}] replay: crash: {e}")
        return dict(finished=False, crash=str(e))
    T = tel.time_to(spec.distance)
    E = float(np.interp(T, tel.t, tel.E_batt)) if math.isfinite(T) else float(tel.E_batt[-1])
    stops_ok = all(np.any((np.abs(tel.x - xs) < STOP_TOL_M) & (tel.v == 0.0))
                   for xs in spec.stop_positions())
    out = dict(finished=bool(math.isfinite(T)), T=T, within_limit=bool(T <= spec.time_limit),
               J=E, Wh=E / WH, stops_made=stops_ok, v_max=float(tel.v.max()),
               slip_max=float(np.max(np.abs(tel.slip_b))),
               audit_rel=float(tel.energy_audit().residual_rel), crash=None,
               J_reduced=opt["J"], gap=(E - opt["J"]) / opt["J"])
    log(f"[{spec.name}] replay (full model, {control_dt} s periods): T = {T:.2f} s (limit "
        f"{spec.time_limit:.2f}), E = {E / WH:.3f} Wh vs reduced J* {opt['J'] / WH:.3f} Wh "
        f"({100 * out['gap']:+.2f} %), stops made: {stops_ok}, audit {out['audit_rel']:.1e}")
    return out
