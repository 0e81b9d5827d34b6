"""The distance-domain dynamic-programming optimum of a race on the quasi-steady car.

Nodes every ds (uniform between the stops), speeds on a uniform grid of dv including 0;
transitions between grid speeds with a in [a_min, a_max] (driving, or braking), and the free
coast (no current, no brake; freewheel: decoupled) to its exact end speed, whose cost-to-go
is interpolated (a glide's 0.03 m/s a metre is below any practical dv). The time limit enters
through a Lagrange multiplier: the DP minimises E + lambda T; lambda is bisected until
T <= T_limit, and the energy at exactly T_limit is the linear interpolation between the two
bracketing solutions (the convex hull of the discrete Pareto front). Standing start: v = 0 at x = 0;
flying (periodic) lap: v(0) = v(D) = v0, v0 optimised by a golden-section search on the grid.

A freewheel car's state is (v, coupled): re-coupling pays the rotor's spin-up
(``quasi_steady.spin_up_energy``). The car is ``agents.optimal.quasi_steady``, the grid
``agents.optimal.course``; the baselines the optimum is compared with, ``agents.optimal.cruise``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from agents.optimal.circuit_spec import CircuitRace, CircuitSpecError
from agents.optimal.course import course, rest_start
from agents.optimal.quasi_steady import C_I12, C_R, QSCar, coast_accel, drive, spin_up_energy
from mvm_env.tasks import WH

INF = 1e300


# --- the DP kernels ---------------------------------------------------------------------------
@njit(cache=True)
def _bands(vg, dv, ds, a_min, a_max):
    """Per start speed j the first reachable i and the count (a within [a_min, a_max])."""
    nv = vg.size
    lo = np.empty(nv, np.int64)
    cnt = np.empty(nv, np.int64)
    for j in range(nv):
        v2 = vg[j] * vg[j]
        l2 = v2 + 2.0 * ds * a_min
        h2 = v2 + 2.0 * ds * a_max
        ilo = 0 if l2 <= 0.0 else int(math.ceil(math.sqrt(l2) / dv - 1e-9))
        ihi = min(nv - 1, int(math.floor(math.sqrt(h2) / dv + 1e-9)))
        lo[j] = ilo
        cnt[j] = max(ihi - ilo + 1, 0)
    return lo, cnt


@njit(cache=True)
def _stage_costs(vg, ds, grade, kappa, w_head, lo, cnt, off, nm, c, Lx, Ly, Mx, My, rx, ry,
                 Ig, Mg):
    """Energy [J] of every band transition of one step, per mode (inf: infeasible)."""
    out = np.empty((nm, off[-1]), np.float64)
    for j in range(vg.size):
        for b in range(cnt[j]):
            i = lo[j] + b
            vs = vg[j] + vg[i]
            if vs <= 0.0:
                for m in range(nm):
                    out[m, off[j] + b] = INF
                continue
            a = (vg[i] * vg[i] - vg[j] * vg[j]) / (2.0 * ds)
            dt = 2.0 * ds / vs
            for m in range(nm):
                P, I, V, st = drive(0.5 * vs, a, grade, kappa, w_head, m == 0, c, Lx, Ly, Mx,
                                    My, rx, ry, Ig, Mg)
                out[m, off[j] + b] = INF if st < 0 else P * dt
    return out


@njit(cache=True)
def _coast_targets(vg, ds, grade, kappa, w_head, coupled, c, Mx, My, rx, ry):
    """Per grid speed the speed after a coast of ds with no current and no brake (two
    midpoint iterations); -1 where the car stops within the step."""
    out = np.empty(vg.size)
    for j in range(vg.size):
        v0 = vg[j]
        a = coast_accel(v0, grade, kappa, w_head, coupled, c, Mx, My, rx, ry)
        for _ in range(2):
            v2 = v0 * v0 + 2.0 * ds * a
            if v2 <= 0.0:
                break
            a = coast_accel(0.5 * (v0 + math.sqrt(v2)), grade, kappa, w_head, coupled, c, Mx,
                            My, rx, ry)
        v2 = v0 * v0 + 2.0 * ds * a
        out[j] = math.sqrt(v2) if (v2 > 0.0 and v0 > 0.0) else -1.0
    return out


@njit(cache=True, inline="always")
def _interp_J(J, m, v, dv):
    """J[:, m] linearly interpolated at speed v (INF if a neighbour is)."""
    u = v / dv
    i = int(u)
    if i >= J.shape[0] - 1:
        return INF
    f = u - i
    a, b = J[i, m], J[i + 1, m]
    if a >= INF or b >= INF:
        if f < 1e-9 and a < INF:
            return a
        return INF
    return a + f * (b - a)


@njit(cache=True)
def _dp_pass(vg, dv, ds, road_id, costs, vco, lo, cnt, off, fixed_idx, J_end, lam, spin, nm):
    """Backward DP over the steps; Jall[k, j, mp]: cost-to-go from node k at speed j after a
    step of mode mp. Transitions: grid to grid (driving or braking, stage costs), and the
    free coast (no current, no brake; freewheel: decoupled) to its exact end speed, whose
    cost-to-go is interpolated."""
    N = road_id.size
    nv = vg.size
    mc = nm - 1                                   # the mode of a free coast
    Jall = np.empty((N + 1, nv, nm))
    Jall[N] = J_end
    for k in range(N - 1, -1, -1):
        J = Jall[k + 1]
        Jn = Jall[k]
        Jn[:, :] = INF
        r = road_id[k]
        fj, fi = fixed_idx[k], fixed_idx[k + 1]
        d = ds[k]
        for j in range(nv):
            if fj >= 0 and j != fj:
                continue
            for b in range(cnt[j]):
                i = lo[j] + b
                if fi >= 0 and i != fi:
                    continue
                vs = vg[j] + vg[i]
                if vs <= 0.0:
                    continue
                dt = 2.0 * d / vs
                for mn in range(nm):
                    e = costs[r, mn, off[j] + b]
                    if e >= INF or J[i, mn] >= INF:
                        continue
                    base = e + lam * dt + J[i, mn]
                    for mp in range(nm):
                        cst = base + (spin[j] if (mp == 1 and mn == 0) else 0.0)
                        if cst < Jn[j, mp]:
                            Jn[j, mp] = cst
            v1 = vco[r, j]
            if fi < 0 and v1 > 0.0:
                Jc = _interp_J(J, mc, v1, dv)
                if Jc < INF:
                    cst = lam * 2.0 * d / (vg[j] + v1) + Jc
                    for mp in range(nm):
                        if cst < Jn[j, mp]:
                            Jn[j, mp] = cst
    return Jall


@njit(cache=True)
def _forward_pass(vg, dv, ds, road_id, grade, kappa, w_head, Jall, fixed_idx, lam, spin, nm,
                  a_min, a_max, v_start, mp0, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    """The policy from (v_start, mp0): at each node the best transition against Jall[k+1]
    (grid targets in the acceleration window, or the free coast to its exact speed).
    Returns v (N+1), mode, P, I, V, E_spin per step, and ok."""
    N = road_id.size
    nv = vg.size
    mc = nm - 1
    v = np.zeros(N + 1)
    mode = np.zeros(N, np.int64)
    P = np.zeros(N)
    Iq = np.zeros(N)
    Vq = np.zeros(N)
    Es = np.zeros(N)
    v[0] = v_start
    mp = mp0
    coupled_coast = nm == 1
    for k in range(N):
        r = road_id[k]
        d = ds[k]
        v0 = v[k]
        fi = fixed_idx[k + 1]
        J = Jall[k + 1]
        sp = 0.0
        if nm == 2:
            u = v0 / dv
            i0 = min(int(u), nv - 2)
            sp = spin[i0] + (u - i0) * (spin[i0 + 1] - spin[i0])
        best, bv, bm, bP, bI, bV, bS = INF, -1.0, 0, 0.0, 0.0, 0.0, 0.0
        l2 = v0 * v0 + 2.0 * d * a_min
        h2 = v0 * v0 + 2.0 * d * a_max
        ilo = 0 if l2 <= 0.0 else int(math.ceil(math.sqrt(l2) / dv - 1e-9))
        ihi = min(nv - 1, int(math.floor(math.sqrt(h2) / dv + 1e-9)))
        if fi >= 0:
            ilo, ihi = fi, fi
        for i in range(ilo, ihi + 1):
            vs = v0 + vg[i]
            if vs <= 0.0:
                continue
            a = (vg[i] * vg[i] - v0 * v0) / (2.0 * d)
            if a < a_min - 1e-9 or a > a_max + 1e-9:
                continue
            dt = 2.0 * d / vs
            for mn in range(nm):
                if J[i, mn] >= INF:
                    continue
                Pk, Ik, Vk, st = drive(0.5 * vs, a, grade[r], kappa[r], w_head[r], mn == 0, c,
                                       Lx, Ly, Mx, My, rx, ry, Ig, Mg)
                if st < 0:
                    continue
                S = sp if (mp == 1 and mn == 0) else 0.0
                cst = Pk * dt + S + lam * dt + J[i, mn]
                if cst < best:
                    best, bv, bm, bP, bI, bV, bS = cst, vg[i], mn, Pk, Ik, Vk, S
        if fi < 0 and v0 > 0.0:
            a = coast_accel(v0, grade[r], kappa[r], w_head[r], coupled_coast, c, Mx, My, rx, ry)
            for _ in range(2):
                v2 = v0 * v0 + 2.0 * d * a
                if v2 <= 0.0:
                    break
                a = coast_accel(0.5 * (v0 + math.sqrt(v2)), grade[r], kappa[r], w_head[r],
                                coupled_coast, c, Mx, My, rx, ry)
            v2 = v0 * v0 + 2.0 * d * a
            if v2 > 0.0:
                v1 = math.sqrt(v2)
                Jc = _interp_J(J, mc, v1, dv)
                cst = lam * 2.0 * d / (v0 + v1) + Jc
                if Jc < INF and cst < best:
                    best, bv, bm, bP, bI, bV, bS = cst, v1, mc, 0.0, 0.0, 0.0, 0.0
        if bv < 0.0:
            return v, mode, P, Iq, Vq, Es, False
        v[k + 1], mode[k], P[k], Iq[k], Vq[k], Es[k] = bv, bm, bP, bI, bV, bS
        mp = bm
    return v, mode, P, Iq, Vq, Es, True


# --- the solver -------------------------------------------------------------------------------
@dataclass
class DPResult:
    spec: CircuitRace
    E: float               # [J] at exactly the time limit (hull interpolation)
    E_feasible: float      # [J] of the feasible policy (T <= limit)
    T: float               # [s] of the feasible policy
    x: np.ndarray          # nodes [m]
    v: np.ndarray          # speed at the nodes [m/s]
    t: np.ndarray          # time at the nodes [s]
    mode: np.ndarray       # per step: 0 coupled, 1 decoupled glide
    P: np.ndarray          # per step battery power [W]
    I: np.ndarray
    V: np.ndarray
    a: np.ndarray          # per step acceleration [m/s^2]
    lam: float
    dv: float
    ds: float
    seconds: float
    spin_ups: int = 0

    @property
    def Wh(self) -> float:
        return self.E / WH

    def glides(self):
        """(start x, duration s) of the decoupled glides (freewheel)."""
        out, k = [], 0
        m = self.mode
        while k < len(m):
            if m[k] == 1:
                k0 = k
                while k < len(m) and m[k] == 1:
                    k += 1
                out.append((float(self.x[k0]), float(self.t[k] - self.t[k0])))
            else:
                k += 1
        return out


class DP:
    """Distance-domain DP of one race on one grid (stage costs computed once)."""

    def __init__(self, spec: CircuitRace, car: QSCar | None = None, *, dv=0.05, ds=1.0,
                 v_max=None, a_min=-2.5, a_max=2.5):
        self.spec, self.car = spec, car or QSCar.from_params()
        v_avg = spec.distance / spec.time_limit
        self.v_max = v_max or min(max(2.0 * v_avg, v_avg + 4.0), 16.0)
        if not (0.001 <= dv <= 1.0):
            raise CircuitSpecError(f"dv = {dv!r}: must be in [0.001, 1] m/s")
        self.dv, self.ds = dv, ds
        self.vg = dv * np.arange(int(round(self.v_max / dv)) + 1)
        self.a_min, self.a_max = a_min, min(a_max, self.car.a_grip)
        self.course = course(spec, ds)
        cr = self.course
        self.nm = 2 if self.car.freewheel else 1
        t0 = time.perf_counter()
        # every step of a lap has its own ds (stops split it): bands per unique ds
        lap_ds = cr.ds[:cr.n_lap]
        self._band = {}
        n_lap = cr.n_lap
        costs = None
        for r in range(n_lap):
            key = round(float(lap_ds[r]), 12)
            if key not in self._band:
                lo, cnt = _bands(self.vg, dv, lap_ds[r], self.a_min, self.a_max)
                off = np.concatenate([[0], np.cumsum(cnt)]).astype(np.int64)
                self._band[key] = (lo, cnt, off)
        widths = {k: b[2][-1] for k, b in self._band.items()}
        W = max(widths.values())
        costs = np.full((n_lap, self.nm, W), INF)
        for r in range(n_lap):
            lo, cnt, off = self._band[round(float(lap_ds[r]), 12)]
            costs[r, :, :off[-1]] = _stage_costs(
                self.vg, lap_ds[r], cr.grade[r], cr.kappa[r], cr.w_head[r], lo, cnt, off,
                self.nm, *self.car.args())
        self.costs = costs
        self.vco = np.empty((n_lap, len(self.vg)))
        for r in range(n_lap):
            self.vco[r] = _coast_targets(self.vg, lap_ds[r], cr.grade[r], cr.kappa[r],
                                         cr.w_head[r], not self.car.freewheel, self.car.c,
                                         *self.car.M_res, *self.car.mu_roll)
        self.spin = (spin_up_energy(self.car, self.car.c[C_I12] * self.vg / self.car.c[C_R])
                     if self.car.freewheel else np.zeros(len(self.vg)))
        self.setup_seconds = time.perf_counter() - t0
        self.passes = 0

    def _idx(self, v):
        return int(round(v / self.dv))

    def _pass(self, lam, fixed_idx, J_end, ks=0):
        """Cost-to-go J[k - ks] at the nodes k = ks..N."""
        self.passes += 1
        cr = self.course
        ds, road_id, fixed_idx = cr.ds[ks:], cr.road_id[ks:], fixed_idx[ks:]
        if len(self._band) == 1:
            lo, cnt, off = next(iter(self._band.values()))
            return _dp_pass(self.vg, self.dv, ds, road_id, self.costs, self.vco, lo, cnt,
                            off, fixed_idx, J_end, lam, self.spin, self.nm)
        # runs of steps with equal ds (the laps split at their stops), last run first
        N = len(ds)
        keys = [round(float(d), 12) for d in ds]
        Jall = np.empty((N + 1, len(self.vg), self.nm))
        J = J_end
        k1 = N
        while k1 > 0:
            k0 = k1 - 1
            while k0 > 0 and keys[k0 - 1] == keys[k1 - 1]:
                k0 -= 1
            lo, cnt, off = self._band[keys[k1 - 1]]
            Jall[k0:k1 + 1] = _dp_pass(self.vg, self.dv, ds[k0:k1], road_id[k0:k1],
                                       self.costs, self.vco, lo, cnt, off,
                                       fixed_idx[k0:k1 + 1], J, lam, self.spin, self.nm)
            J = Jall[k0]
            k1 = k0
        return Jall

    def _forward(self, Jall, lam, fixed_idx, v0, mp0, ks=0):
        cr = self.course
        ds = cr.ds[ks:]
        v, mode, P, I, V, Es, ok = _forward_pass(
            self.vg, self.dv, ds, cr.road_id[ks:], cr.grade, cr.kappa, cr.w_head, Jall,
            fixed_idx[ks:], lam, self.spin, self.nm, self.a_min, self.a_max, v0, mp0,
            *self.car.args())
        if not ok:
            raise CircuitSpecError(f"{self.spec.name}: the forward pass found no transition")
        vs = v[1:] + v[:-1]
        dt = 2 * ds / vs
        a = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)
        t = np.concatenate([[0.0], np.cumsum(dt)])
        n_spin = int(np.sum((Es > 0) & (v[:-1] > 0)))
        return dict(E=float(np.sum(P * dt) + Es.sum()), T=float(t[-1]), v=v, t=t, mode=mode,
                    P=P, I=I, V=V, a=a, spin_ups=n_spin)

    def _ends(self, v0=None, v_end=None, end_mode=None):
        """(fixed_idx per node, J_end): the course's fixed speeds, v0 and v_end on the grid."""
        cr = self.course
        fixed_idx = np.full(len(cr.x), -1, np.int64)
        for k, f in enumerate(cr.fixed):
            if not np.isnan(f):
                fixed_idx[k] = self._idx(f)
        if v0 is not None:
            fixed_idx[0] = self._idx(v0)
        if v_end is not None:
            fixed_idx[-1] = self._idx(v_end)
        J_end = np.zeros((len(self.vg), self.nm))
        if fixed_idx[-1] >= 0:
            J_end[:] = INF
            J_end[fixed_idx[-1], :] = 0.0
        if end_mode is not None and self.nm == 2:
            J_end[:, 1 - end_mode] = INF
        return fixed_idx, J_end

    def _bisect(self, run, T_lim, lam_hi=None, tol=1e-5):
        """The least lambda whose run(lambda) finishes within T_lim: (E interpolated to T_lim,
        that run, lambda); None if the guess lam_hi was not above it."""
        hi = lam_hi or 200.0
        r_hi = run(hi)
        while r_hi["T"] > T_lim:
            hi *= 2.0
            if hi > 1e7:
                raise CircuitSpecError(f"{self.spec.name}: no schedule on this grid finishes "
                                       f"within {T_lim} s (v_max = {self.v_max} m/s)")
            r_hi = run(hi)
        lo, r_lo = 0.0, None
        if lam_hi:                       # a guess: try a bracket below it first
            lo = 0.5 * hi
            r_lo = run(lo)
            if r_lo["T"] <= T_lim:
                return None
        for _ in range(50):
            if r_lo is not None and r_lo["T"] - r_hi["T"] < tol * T_lim:
                break
            if hi - lo < 1e-7 * hi:
                break
            mid = 0.5 * (lo + hi)
            r = run(mid)
            if r["T"] <= T_lim:
                hi, r_hi = mid, r
            else:
                lo, r_lo = mid, r
        E = r_hi["E"]
        if r_lo is not None and r_lo["T"] > r_hi["T"]:
            f = (T_lim - r_hi["T"]) / (r_lo["T"] - r_hi["T"])
            E = r_hi["E"] + f * (r_lo["E"] - r_hi["E"])
        return E, r_hi, hi

    def solve_fixed(self, v0=None, v_end=None, mode0=None, end_mode=None, lam_hi=None,
                    tol=1e-5):
        """Least energy within the time limit with v(0) = v0 and v(D) = v_end (None: the
        spec's rule: standing start 0, free end or end_stop 0); mode0, end_mode: a freewheel
        car's coupling before the first and in the last step (None: decoupled at the start,
        free at the end). Returns (E at the limit [J], the feasible run, lambda, lambda_hi)."""
        fixed_idx, J_end = self._ends(v0, v_end, end_mode)
        if fixed_idx[0] < 0:
            raise CircuitSpecError("the start speed is free: give v0 (flying) or a standing "
                                   "start")
        j0 = fixed_idx[0]
        mp0 = (1 if mode0 is None else mode0) if self.nm == 2 else 0

        def run(lam):
            Jall = self._pass(lam, fixed_idx, J_end)
            if Jall[0, j0, mp0] >= INF:
                raise CircuitSpecError(f"{self.spec.name}: no schedule on this grid meets the "
                                       "speed constraints")
            return self._forward(Jall, lam, fixed_idx, self.vg[j0], mp0)

        out = self._bisect(run, self.spec.time_limit, lam_hi, tol)
        if out is None:
            return self.solve_fixed(v0, v_end, mode0, end_mode, None, tol)
        E, r, lam = out
        return E, r, lam, lam

    def solve_from(self, x, v, t, coupled=False) -> DPResult:
        """The rest of the race from a car at x [m] with speed v [m/s] at time t [s] (a
        freewheel car's coupling): the optimum from the next node, reached at v, within the
        time left. Its x and t are the race's (x[0] that node, t[0] the time there)."""
        t_start = time.perf_counter()
        cr = self.course
        ks, t0 = rest_start(cr, x, v, t)
        fixed_idx, J_end = self._ends()
        fixed_idx[ks] = -1                          # the car's own speed, off the grid
        mp0 = (0 if coupled else 1) if self.nm == 2 else 0

        def run(lam):
            return self._forward(self._pass(lam, fixed_idx, J_end, ks), lam, fixed_idx, v,
                                 mp0, ks)

        T_left = self.spec.time_limit - t0
        if T_left * self.v_max < cr.x[-1] - cr.x[ks]:    # not even at v_max all the way
            raise CircuitSpecError(f"{self.spec.name}: no schedule on this grid finishes "
                                   f"{cr.x[-1] - cr.x[ks]:.1f} m in the {T_left:.1f} s left "
                                   f"(v_max = {self.v_max} m/s)")
        E, r, lam = self._bisect(run, T_left)
        return DPResult(self.spec, E, r["E"], t0 + r["T"], cr.x[ks:], r["v"], t0 + r["t"],
                        r["mode"], r["P"], r["I"], r["V"], r["a"], lam, self.dv, self.ds,
                        time.perf_counter() - t_start + self.setup_seconds, r["spin_ups"])

    def solve(self) -> DPResult:
        t0 = time.perf_counter()
        self.passes = 0
        if self.spec.start == "standing":
            E, r, lam, _ = self.solve_fixed()
        else:
            E, r, lam = self._periodic()
        return DPResult(self.spec, E, r["E"], r["T"], self.course.x, r["v"], r["t"],
                        r["mode"], r["P"], r["I"], r["V"], r["a"], lam, self.dv, self.ds,
                        time.perf_counter() - t0 + self.setup_seconds, r["spin_ups"])

    def _periodic(self):
        """Flying lap: v(0) = v(D) = v0 (and, freewheel, the same coupling), the best v0 on the
        grid (golden section on the grid index)."""
        v_avg = self.spec.distance / self.spec.time_limit
        memo = {}
        lam = [None]

        def f(j):
            if j not in memo:
                v0 = j * self.dv
                best = None
                for m in ((0, 1) if self.nm == 2 else (0,)):
                    E, r, lm, _ = self.solve_fixed(v0, v0, m, m, lam[0])
                    lam[0] = lm
                    if best is None or E < best[0]:
                        best = (E, r, lm)
                memo[j] = best
            return memo[j][0]

        a_ = self._idx(max(v_avg - 2.5, self.dv))
        b_ = self._idx(min(v_avg + 2.5, self.v_max))
        g = (math.sqrt(5) - 1) / 2
        while b_ - a_ > 3:
            c_ = int(round(b_ - g * (b_ - a_)))
            d_ = int(round(a_ + g * (b_ - a_)))
            if d_ <= c_:
                d_ = c_ + 1
            if f(c_) <= f(d_):
                b_ = d_
            else:
                a_ = c_
        j = min(range(a_, b_ + 1), key=f)
        return memo[j]


def describe(res: DPResult) -> str:
    """A short text of an optimum: its start speed (flying), pulses or coasting."""
    bits = []
    if res.spec.start == "flying":
        bits.append(f"v0 {3.6 * res.v[0]:.1f} km/h")
    if np.any(res.mode == 1):
        g = res.glides()
        vmin, vmax = 3.6 * res.v[res.v > 0.5].min(), 3.6 * res.v.max()
        bits.append(f"{res.spin_ups} pulses, {vmin:.0f}-{vmax:.0f} km/h, shortest glide "
                    f"{min(d for _, d in g):.1f} s")
    else:
        n_coast = int(np.sum(res.P[res.v[1:] > 0.5] == 0))
        bits.append("never coasts" if n_coast == 0 else f"coasts {n_coast} m")
    return ", ".join(bits)
