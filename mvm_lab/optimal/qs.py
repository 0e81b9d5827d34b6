"""Quasi-steady model of the car and a distance-domain dynamic-programming optimum (issue 11).

The reduced model (docs/circuits.md derives it from the full physics)
--------------------------------------------------------------------
Over a distance step ds the car goes from speed v0 to v1 at constant acceleration
a = (v1^2 - v0^2) / (2 ds) in dt = 2 ds / (v0 + v1); forces are taken at v = (v0 + v1) / 2 and
the road of the step (mean grade = dz/ds over the step, rms curvature, head wind):

    F_res = F_roll + c_air (v + w_h) |v + w_h| + cd m g_n + m g grade        resistance
    F_roll = roll_scale sum_axles mu_roll(F_n / 2) F_n  (static axle loads, times g_n / g)
    cd = mu_y^2 / (c1 c2 c3),  mu_y = v^2 |kappa| / g_n                     cornering drag
    F_w = m_w a + F_res       m_w = m + (J_F + J_B) / R^2                   ground force asked
    M_in = chain^-1(F_w R / i12): F_w R / (eta i12) driving, F_w R eta / i12 driven
    M_em = M_in + M_res(omega_m) + J_r i12 a / R,  omega_m = i12 v / (R (1 - slip))
    slip = F_w / (c1 c2 c3 e F_nb) (the Pacejka slope), e = sqrt(1 - (mu_y / c1)^2)

M_em <= 0: no current (coasting; any further deceleration is braking), energy 0. Otherwise
the current I solves L_sr(I) I^2 = M_em, and the averaged buck chopper V = (R_m + R_batt d^2) I
+ L_sr(I) I omega_m with d = V / V_batt (a quadratic in V) needs V <= V_batt; the battery gives
P = V I. Rejected: F_w above the grip c1 e F_nb, or a corner beyond mu_y = c1.

Freewheel (``freewheel=True``): the rotor transmits only forward torque (M_in >= 0). At zero
drive it decouples: the car coasts with m_w (no rotor inertia, no M_res, no chain), and the
rotor spins down on its own M_res. Re-coupling pays the spin-up of the rotor from rest to
i12 v / R (the least energy over constant currents, ``spin_up_energy``): exact when a glide
lasts longer than the rotor's spin-down (about 9 s from 25 km/h), conservative otherwise.
The DP state is then (v, coupled).

The DP
------
Nodes every ds (uniform between the stops), speeds on a uniform grid of dv including 0;
transitions between grid speeds with a in [a_min, a_max] (driving, or braking), and the free
coast (no current, no brake; freewheel: decoupled) to its exact end speed, whose cost-to-go
is interpolated (a glide's 0.03 m/s a metre is below any practical dv). The time limit enters
through a Lagrange multiplier: the DP minimises E + lambda T; lambda is bisected until
T <= T_limit, and the energy at exactly T_limit is the linear interpolation between the two
bracketing solutions (the convex hull of the discrete Pareto front). Standing start: v = 0 at x = 0;
flying (periodic) lap: v(0) = v(D) = v0, v0 optimised by a golden-section search on the grid.

    python -m mvm_lab.optimal.qs                  # issue 11's table on the default grid
    python -m mvm_lab.optimal.qs --refine         # and the grid refinement of every row
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from mvm_env import CarParams

from .circuit_spec import ISSUE_TABLE_SPECS, CircuitRace, CircuitSpecError

WH = 3600.0
INF = 1e300

# --- the car ----------------------------------------------------------------------------------
# indices of the constant vector c
(C_M_TOT, C_M_W, C_J_R, C_I12, C_ETA, C_R, C_G, C_CAIR, C_R_M, C_R_B, C_V_B, C_BUCK, C_C1, C_CS,
 C_FNF, C_FNB, C_ROLL, C_FREEWHEEL, C_SLIP, C_V_WIND) = range(20)
N_C = 20


@dataclass(frozen=True)
class QSCar:
    """The quasi-steady car: constants c and tables (x, y) for the numba kernels."""

    c: np.ndarray
    L_sr: tuple            # (x, y) mutual inductance [H] vs I [A]
    M_res: tuple           # (x, y) friction torque [N*m] vs omega_motor [rad/s]
    mu_roll: tuple         # (x, y) per wheel vs F_n [N]
    I_grid: np.ndarray     # current grid for the inversion of M_em(I) = L_sr(I) I^2
    M_grid: np.ndarray
    freewheel: bool
    params: CarParams

    @classmethod
    def from_params(cls, params: CarParams | None = None, *, freewheel=False, slip=True):
        p = params or CarParams()
        m, b, pt, t, a = p.motor, p.battery, p.powertrain, p.tyre, p.air
        R = t.R
        J_F, J_B = 2 * p.front_wheels.J_f, 2 * p.rear_wheels.J_b
        N_f, N_b = p.static_normal_loads()
        c = np.zeros(N_C)
        c[C_M_TOT] = p.m_total
        c[C_M_W] = p.m_total + (J_F + J_B) / R ** 2
        c[C_J_R], c[C_I12], c[C_ETA], c[C_R], c[C_G] = m.J_r, pt.i12, pt.eta, R, p.body.g
        c[C_CAIR] = 0.5 * a.C * a.A * a.rho
        c[C_R_M] = m.R_s + m.R_r + b.R_wire
        c[C_R_B], c[C_V_B] = b.R_batt, b.V_batt
        c[C_BUCK] = 1.0 if p.model.battery == "buck" else 0.0
        c[C_C1], c[C_CS] = t.c1, t.c1 * t.c2 * t.c3
        c[C_FNF] = N_f + 2 * p.front_wheels.m_f * p.body.g
        c[C_FNB] = N_b + 2 * p.rear_wheels.m_b * p.body.g
        c[C_ROLL] = t.roll_scale
        c[C_FREEWHEEL] = 1.0 if freewheel else 0.0
        c[C_SLIP] = 1.0 if slip else 0.0
        c[C_V_WIND] = a.v_wind
        tab = lambda tb: (np.asarray(tb.x, float), np.asarray(tb.y, float))  # noqa: E731
        Lx, Ly = tab(m.L_sr)
        I_grid = np.linspace(0.0, float(Lx[-1]), 20001)
        M_grid = np.interp(I_grid, Lx, Ly) * I_grid ** 2
        if np.any(np.diff(M_grid) <= 0):
            raise ValueError("L_sr(I) I^2 is not increasing in I: the quasi-steady model "
                             "cannot invert the motor torque")
        return cls(c, (Lx, Ly), tab(m.M_res), tab(t.mu_roll), I_grid, M_grid, bool(freewheel), p)

    def args(self):
        return (self.c, self.L_sr[0], self.L_sr[1], self.M_res[0], self.M_res[1],
                self.mu_roll[0], self.mu_roll[1], self.I_grid, self.M_grid)

    @property
    def a_grip(self) -> float:
        """Largest acceleration the rear grip allows on the flat [m/s^2]."""
        return self.c[C_C1] * self.c[C_FNB] / self.c[C_M_W]


@njit(cache=True, inline="always")
def _interp(q, xs, ys):
    n = xs.size
    if q <= xs[0]:
        return ys[0]
    if q >= xs[n - 1]:
        return ys[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= q:
            lo = mid
        else:
            hi = mid
    f = (q - xs[lo]) / (xs[hi] - xs[lo])
    return ys[lo] + f * (ys[hi] - ys[lo])


@njit(cache=True)
def resistance(v, grade, kappa, w_head, c, rx, ry):
    """(F_res [N], mu_y, e): rolling, air, cornering drag and grade at speed v."""
    g = c[C_G]
    g_n = g * math.sqrt(1.0 - grade * grade)
    F_nf = c[C_FNF] * g_n / g
    F_nb = c[C_FNB] * g_n / g
    F_roll = c[C_ROLL] * (_interp(0.5 * F_nf, rx, ry) * F_nf + _interp(0.5 * F_nb, rx, ry) * F_nb)
    vr = v + w_head + c[C_V_WIND]
    F_air = c[C_CAIR] * vr * abs(vr)
    mu_y = v * v * abs(kappa) / g_n
    F_c = mu_y * mu_y / c[C_CS] * c[C_M_TOT] * g_n
    e = math.sqrt(1.0 - (mu_y / c[C_C1]) ** 2) if mu_y < c[C_C1] else 0.0
    return F_roll + F_air + F_c + c[C_M_TOT] * g * grade, mu_y, e


@njit(cache=True)
def motor_power(M_em, omega_m, c, Lx, Ly, Ig, Mg):
    """(P [W], I [A], V [V]) of the quasi-steady motor at torque M_em > 0 and speed omega_m;
    P = -1 if the chopper cannot (V > V_batt)."""
    # invert M_em = L_sr(I) I^2 on the fine monotone grid
    n = Mg.size
    if M_em >= Mg[n - 1]:
        return -1.0, 0.0, 0.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if Mg[mid] <= M_em:
            lo = mid
        else:
            hi = mid
    I = Ig[lo] + (M_em - Mg[lo]) / (Mg[hi] - Mg[lo]) * (Ig[hi] - Ig[lo])
    emf = _interp(I, Lx, Ly) * I * omega_m
    cc = c[C_R_M] * I + emf
    Vb = c[C_V_B]
    if c[C_BUCK] != 0.0:
        aq = c[C_R_B] * I / (Vb * Vb)
        disc = 1.0 - 4.0 * aq * cc
        if disc < 0.0:
            return -1.0, I, 0.0
        V = 2.0 * cc / (1.0 + math.sqrt(disc))
    else:
        V = cc + c[C_R_B] * I
    if V > Vb:
        return -1.0, I, V
    return V * I, I, V


@njit(cache=True)
def drive(v, a, grade, kappa, w_head, coupled, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    """Quasi-steady step at mean speed v and acceleration a: (P [W], I [A], V [V], status).

    status 0: driving (P > 0); 1: no current (coasting, braking where more is asked), P = 0;
    -1: infeasible (grip, voltage, corner, or a freewheel car asked for drive torque < 0).
    coupled: False for a freewheel car's decoupled glide (then only status 1 or -1).
    """
    F_res, mu_y, e = resistance(v, grade, kappa, w_head, c, rx, ry)
    if e <= 0.0:
        return 0.0, 0.0, 0.0, -1
    if not coupled:
        if c[C_M_W] * a + F_res <= 0.0:
            return 0.0, 0.0, 0.0, 1
        return 0.0, 0.0, 0.0, -1
    F_w = c[C_M_W] * a + F_res
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    g_n = c[C_G] * math.sqrt(1.0 - grade * grade)
    F_nb = c[C_FNB] * g_n / c[C_G]
    if F_w > c[C_C1] * e * F_nb:
        return 0.0, 0.0, 0.0, -1
    if F_w >= 0.0:
        M_in = F_w * R / (eta * i12)
        slip = F_w / (c[C_CS] * e * F_nb) if c[C_SLIP] != 0.0 else 0.0
        slip = min(slip, 0.5)
    else:
        M_in = F_w * R * eta / i12
        slip = 0.0
    if c[C_FREEWHEEL] != 0.0 and M_in < 0.0:
        return 0.0, 0.0, 0.0, -1
    omega_m = i12 * v / (R * (1.0 - slip))
    M_em = M_in + _interp(omega_m, Mx, My) + c[C_J_R] * i12 * a / R
    if M_em <= 0.0:
        return 0.0, 0.0, 0.0, 1
    P, I, V = motor_power(M_em, omega_m, c, Lx, Ly, Ig, Mg)
    if P < 0.0:
        return 0.0, I, V, -1
    return P, I, V, 0


@njit(cache=True)
def coast_accel(v, grade, kappa, w_head, coupled, c, Mx, My, rx, ry):
    """Acceleration [m/s^2] with no current and no brake (coupled: rotor and chain drag)."""
    F_res, _, _ = resistance(v, grade, kappa, w_head, c, rx, ry)
    if not coupled:
        return -F_res / c[C_M_W]
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    M_res = _interp(i12 * v / R, Mx, My)
    # m_w a + F_res = i12 / R chain(M_in), M_in = -M_res - J_r i12 a / R (< 0: driven, 1/eta)
    a = -(F_res + i12 * M_res / (eta * R)) / (c[C_M_W] + c[C_J_R] * i12 * i12 / (eta * R * R))
    if -M_res - c[C_J_R] * i12 * a / R > 0.0:      # the rotor's inertia drives the wheels
        a = -(F_res + eta * i12 * M_res / R) / (c[C_M_W] + eta * c[C_J_R] * i12 * i12 / (R * R))
    return a


@njit(cache=True)
def drive_accel(v, M_em, omega_m, grade, kappa, w_head, c, Mx, My, rx, ry):
    """Acceleration [m/s^2] of the coupled car at the motor's torque M_em [N*m] (= L_sr(I) I^2,
    from a measured current) and speed omega_m, driving the wheels: the inverse of ``drive``,
    m_w a + F_res = eta i12 / R (M_em - M_res - J_r i12 a / R)."""
    F_res, _, _ = resistance(v, grade, kappa, w_head, c, rx, ry)
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    M_res = _interp(omega_m, Mx, My)
    return (eta * i12 / R * (M_em - M_res) - F_res) / (c[C_M_W] + eta * c[C_J_R] * i12 * i12
                                                       / (R * R))


def spin_up_energy(car: QSCar, omega, currents=None, n=400):
    """Least battery energy [J] to spin the free rotor from rest to each omega [rad/s] at a
    constant current (the best of ``currents``): int V I dt with J_r domega/dt = M_em - M_res."""
    c = car.c
    currents = np.linspace(10.0, 400.0, 79) if currents is None else currents
    omega = np.atleast_1d(np.asarray(omega, float))
    w_max = max(float(omega.max()), 1e-6)
    w = np.linspace(0.0, w_max, n + 1)
    wm = 0.5 * (w[1:] + w[:-1])
    dw = w[1] - w[0]
    Lx, Ly = car.L_sr
    best = np.full(omega.shape, np.inf)
    for I in currents:
        M_em = np.interp(I, Lx, Ly) * I * I
        net = M_em - np.interp(wm, *car.M_res)
        if np.any(net <= 0):
            ok = np.cumprod(net > 0).astype(bool)
        else:
            ok = np.ones_like(net, bool)
        dt = np.where(ok, c[C_J_R] * dw / np.where(net > 0, net, 1.0), np.inf)
        cc = c[C_R_M] * I + np.interp(I, Lx, Ly) * I * wm
        if c[C_BUCK]:
            aq = c[C_R_B] * I / c[C_V_B] ** 2
            V = 2 * cc / (1 + np.sqrt(np.maximum(1 - 4 * aq * cc, 0.0)))
        else:
            V = cc + c[C_R_B] * I
        dE = np.where(V <= c[C_V_B], V * I * dt, np.inf)
        E = np.concatenate([[0.0], np.cumsum(dE)])
        best = np.minimum(best, np.interp(omega, w, E))
    best[omega <= 0] = 0.0
    return best


def spin_down_time(car: QSCar, omega0, n=2000) -> float:
    """Seconds for the decoupled rotor to stop from omega0 on its own M_res."""
    w = np.linspace(0.0, omega0, n + 1)
    wm = 0.5 * (w[1:] + w[:-1])
    return float(np.sum(car.c[C_J_R] * (w[1] - w[0]) / np.interp(wm, *car.M_res)))


# --- the course -------------------------------------------------------------------------------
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
    from mvm_env.track import get_track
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


# --- the cruise baselines ---------------------------------------------------------------------
def _step_energy(car, cr, k, v0, v1, coupled=True):
    """(E [J], dt [s], ok) of one step from v0 to v1 (quasi-steady)."""
    r = cr.road_id[k]
    d = cr.ds[k]
    vs = v0 + v1
    a = (v1 * v1 - v0 * v0) / (2 * d)
    P, _, _, st = drive(0.5 * vs, a, cr.grade[r], cr.kappa[r], cr.w_head[r], coupled,
                        *car.args())
    return P * 2 * d / vs, 2 * d / vs, st >= 0


def _launch(car, cr, k0, I_L, v_c, sub=20):
    """Constant-current launch from rest at node k0 to v_c: (node reached, E, t, v there).
    Integrated in sub-steps of each step; where the chopper's voltage cannot hold I_L, the
    current falls (full voltage)."""
    c = car.c
    E = t = 0.0
    v = 0.0
    k = k0
    Lx, Ly = car.L_sr
    M_em = float(np.interp(I_L, Lx, Ly)) * I_L * I_L
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    while k < len(cr.ds):
        r = cr.road_id[k]
        h = cr.ds[k] / sub
        for q in range(sub):
            F_res, mu_y, e = resistance(max(v, 0.0), cr.grade[r], cr.kappa[r], cr.w_head[r], c,
                                        *car.mu_roll)
            # a (m_w + eta J_r i12^2 / R^2) = eta i12 / R (M_em - M_res) - F_res, grip-capped
            om = i12 * v / R
            Mres = float(np.interp(om, *car.M_res))
            F_grip = c[C_C1] * e * c[C_FNB]
            F_d = min(eta * i12 / R * (M_em - Mres), F_grip)
            a = (F_d - F_res) / (c[C_M_W] + eta * c[C_J_R] * i12 * i12 / R ** 2)
            P, _, Vv = motor_power(M_em, om, c, Lx, Ly, car.I_grid, car.M_grid)
            if P < 0:                       # voltage-limited: this current cannot reach v_c
                return None
            v1 = math.sqrt(max(v * v + 2 * a * h, 0.0))
            dt = 2 * h / (v + v1)
            E += P * dt
            t += dt
            v = v1
            if v >= v_c:                                # the rest of the step at v_c
                rest = cr.ds[k] - (q + 1) * h
                if rest > 0:
                    P, _, _, _ = drive(v_c, 0.0, cr.grade[r], cr.kappa[r], cr.w_head[r], True,
                                       *car.args())
                    E += P * rest / v_c
                    t += rest / v_c
                return k + 1, E, t, v_c
        k += 1
    return k, E, t, v


def cruise_baseline(spec: CircuitRace, car: QSCar | None = None, ds=1.0, currents=None):
    """The best constant-speed cruise of a race [J], and a description.

    Flying lap: constant v = D / T. Standing start: a constant-current launch (the best of
    ``currents``) to v_c, then v_c, and for a stop: a coast (no current; braking only if the
    coast would overrun) into it; v_c is bisected so that the race takes exactly T.
    Eco (flat straight, standing start): the constant voltage that covers D in T.
    """
    car = car or QSCar.from_params()
    cr = course(spec, ds)
    if spec.track == "straight" and spec.start == "standing" and not spec.stops:
        return constant_voltage_baseline(spec, car)
    if spec.start == "flying":
        v = spec.distance / spec.time_limit
        E = 0.0
        for k in range(len(cr.ds)):
            e, _, ok = _step_energy(car, cr, k, v, v)
            E += e
        return E, f"constant {3.6 * v:.2f} km/h"
    best = (math.inf, "")
    for I_L in (currents or (60.0, 80.0, 100.0, 130.0, 160.0, 200.0)):
        lo, hi = spec.distance / spec.time_limit, spec.distance / spec.time_limit * 1.5
        res = None
        for _ in range(30):
            v_c = 0.5 * (lo + hi)
            r = _cruise_run(car, cr, spec, I_L, v_c)
            if r is None or r[1] > spec.time_limit:
                lo = v_c
            else:
                hi, res = v_c, r
        if res is not None and res[0] < best[0]:
            best = (res[0], f"launch at {I_L:g} A, cruise {3.6 * hi:.2f} km/h")
    return best


def _cruise_run(car, cr, spec, I_L, v_c):
    """(E, T) of launch-cruise(-coast into each stop)."""
    N = len(cr.ds)
    stops = [k for k in range(1, N + 1) if cr.fixed[k] == 0.0]
    E = T = 0.0
    k, v = 0, 0.0
    c = car.c
    coupled = not car.freewheel
    for ks in stops + [None]:
        if ks is not None and ks <= k:
            continue
        r = _launch(car, cr, k, I_L, v_c)
        if r is None:
            return None
        k, e, t, v = r
        E, T = E + e, T + t
        end = N if ks is None else ks
        if ks is None:
            while k < end:
                e, dt, ok = _step_energy(car, cr, k, v, v_c)
                E, T, v = E + e, T + dt, v_c
                k += 1
            break
        # coast backwards from the stop: the speed profile a coasting car has there
        k_s = k
        vb = np.zeros(end - k_s + 1)
        for q in range(end - 1, k_s - 1, -1):
            r = cr.road_id[q]
            a = coast_accel(vb[q - k_s + 1], cr.grade[r], cr.kappa[r], cr.w_head[r], coupled, c,
                            *car.M_res, *car.mu_roll)
            vb[q - k_s] = math.sqrt(max(vb[q - k_s + 1] ** 2 - 2 * a * cr.ds[q], 0.0))
        while k < end:
            v1 = min(v_c, vb[k + 1 - k_s])
            if v1 < v_c:                      # coasting (braking only at the very end): no energy
                d = cr.ds[k]
                e, dt = 0.0, 2 * d / (v + v1)
            else:
                e, dt, ok = _step_energy(car, cr, k, v, v1)
            E, T, v = E + e, T + dt, v1
            k += 1
        v = 0.0
    return E, T


@njit(cache=True)
def _accel_at_voltage(v, V, grade, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    """(a [m/s^2], P [W]) at constant voltage V and speed v on the flat (quasi-steady)."""
    i12, R, eta = c[C_I12], c[C_R], c[C_ETA]
    Vb = c[C_V_B]
    Rt = c[C_R_M] + (c[C_R_B] * (V / Vb) ** 2 if c[C_BUCK] != 0.0 else c[C_R_B])
    om = i12 * v / R
    lo, hi = 0.0, V / Rt
    for _ in range(50):                          # V = R_t I + L_sr(I) I omega, increasing in I
        I = 0.5 * (lo + hi)
        if Rt * I + _interp(I, Lx, Ly) * I * om > V:
            hi = I
        else:
            lo = I
    I = 0.5 * (lo + hi)
    M_em = _interp(I, Lx, Ly) * I * I
    F_res = resistance(v, grade, 0.0, 0.0, c, rx, ry)[0]
    Mres = _interp(om, Mx, My)
    F_d = eta * i12 / R * (M_em - Mres)
    F_grip = c[C_C1] * c[C_FNB]
    if F_d > F_grip:                             # wheel spin: the torque the grip takes
        F_d = F_grip
        M_em = F_grip * R / (eta * i12) + Mres
        I = _interp(M_em, Mg, Ig)
    m_e = c[C_M_W] + eta * c[C_J_R] * i12 * i12 / (R * R)
    return (F_d - F_res) / m_e, V * I


@njit(cache=True)
def _voltage_run(V, distance, dt, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg):
    x = v = E = t = 0.0
    while True:
        a1, P1 = _accel_at_voltage(v, V, 0.0, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg)
        vm = max(v + 0.5 * dt * a1, 0.0)
        a2, P2 = _accel_at_voltage(vm, V, 0.0, c, Lx, Ly, Mx, My, rx, ry, Ig, Mg)
        dx = dt * vm
        if dx > 0.0 and x + dx >= distance:
            f = (distance - x) / dx
            return E + f * dt * P2, t + f * dt
        if t > 1e5:
            return E, t
        x, v, t, E = x + dx, max(v + dt * a2, 0.0), t + dt, E + dt * P2


def qs_voltage_run(car: QSCar, V, distance, dt=0.01):
    """(E [J], t [s]) of a constant voltage V from rest over ``distance`` on the flat,
    quasi-steady (the current follows V instantly; wheel spin held at the grip limit);
    midpoint steps of dt."""
    return _voltage_run(float(V), float(distance), dt, *car.args())


def constant_voltage_baseline(spec: CircuitRace, car: QSCar):
    """The constant voltage that covers the distance in exactly the time limit: (E, text)."""
    lo, hi = 5.0, car.c[C_V_B]
    for _ in range(40):
        V = 0.5 * (lo + hi)
        E, t = qs_voltage_run(car, V, spec.distance)
        if t > spec.time_limit:
            lo = V
        else:
            hi = V
    E, t = qs_voltage_run(car, hi, spec.distance)
    return E, f"constant {hi:.2f} V"


# --- the table --------------------------------------------------------------------------------
#: the issue's rows: (key, freewheel, issue's cruise Wh, issue's optimum Wh)
ISSUE_ROWS = (
    ("flying", False, 35.23, 35.17), ("wind", False, 36.05, 35.91), ("lap", False, 38.56, 36.67),
    ("race", False, 390.8, 388.3), ("stop", False, 37.37, 36.76), ("eco", False, 29.67, 27.71),
    ("flying", True, 35.23, 29.59), ("lap", True, 38.56, 30.84), ("stop", True, 37.25, 30.95),
    ("eco", True, 29.57, 23.36),
)

#: default grid of the table, and the refinement
GRID = dict(dv=0.05, ds=1.0)


def row(key, freewheel, dv=0.05, ds=1.0, spec=None, params=None):
    """(cruise J, cruise text, DPResult) of one row."""
    spec = spec or ISSUE_TABLE_SPECS[key]
    car = QSCar.from_params(params, freewheel=freewheel)
    E_c, text = cruise_baseline(spec, car)
    res = DP(spec, car, dv=dv, ds=ds).solve()
    return E_c, text, res


def describe(res: DPResult) -> str:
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


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m mvm_lab.optimal.qs", description=(
        "Issue 11's table: quasi-steady DP optimum vs the best constant-speed cruise."))
    ap.add_argument("--dv", type=float, default=GRID["dv"], help="speed grid [m/s]")
    ap.add_argument("--ds", type=float, default=GRID["ds"], help="distance step [m]")
    ap.add_argument("--refine", action="store_true",
                    help="also solve every row on dv/2 and on ds/2 and print the change")
    ap.add_argument("--rows", default="all",
                    help="comma-separated row numbers (1-10) of the table, default all")
    ap.add_argument("--params", help="car parameter TOML (default: the default car)")
    a = ap.parse_args(argv)
    params = CarParams.from_toml(a.params) if a.params else None
    rows = list(range(len(ISSUE_ROWS))) if a.rows == "all" else \
        [int(r) - 1 for r in a.rows.split(",")]
    print(f"quasi-steady DP, dv = {a.dv} m/s, ds = {a.ds} m\n")
    print("| case | cruise | optimum | headroom | issue: cruise, optimum, headroom | DP s |")
    print("|---|---|---|---|---|---|")
    ref = []
    for n in rows:
        key, fw, ic, io = ISSUE_ROWS[n]
        E_c, text, res = row(key, fw, a.dv, a.ds, params=params)
        name = ISSUE_TABLE_SPECS[key].name + (", freewheel" if fw else "")
        h = (E_c - res.E) / E_c
        print(f"| {name} | {E_c / WH:.2f} Wh ({text}) | {res.Wh:.2f} Wh ({describe(res)}) | "
              f"{100 * h:.2f} % | {ic} / {io} Wh, {100 * (ic - io) / ic:.2f} % | "
              f"{res.seconds:.0f} |", flush=True)
        ref.append((n, name, res))
    if a.refine:
        print("\n| case | J (dv, ds) | J (dv/2, ds) | J (dv, ds/2) | largest change |")
        print("|---|---|---|---|---|")
        for n, name, res in ref:
            key, fw = ISSUE_ROWS[n][:2]
            car = QSCar.from_params(params, freewheel=fw)
            r1 = DP(ISSUE_TABLE_SPECS[key], car, dv=a.dv / 2, ds=a.ds).solve()
            r2 = DP(ISSUE_TABLE_SPECS[key], car, dv=a.dv, ds=a.ds / 2).solve()
            ch = max(abs(r1.E - res.E), abs(r2.E - res.E)) / res.E
            print(f"| {name} | {res.Wh:.3f} | {r1.Wh:.3f} | {r2.Wh:.3f} | {100 * ch:.3f} % |",
                  flush=True)
    return 0


if __name__ == "__main__":
    main()
