"""The quasi-steady model of the car (docs/circuits.md derives it from the full physics).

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

The car is the constant vector ``QSCar.c`` (indices C_*) and its tables, in the argument order
of the numba kernels (``QSCar.args``). The course the car drives is ``agents.optimal.course``;
the DP over it is ``agents.optimal.dp``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mvm_env import CarParams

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
def interp(q, xs, ys):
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
    F_roll = c[C_ROLL] * (interp(0.5 * F_nf, rx, ry) * F_nf + interp(0.5 * F_nb, rx, ry) * F_nb)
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
    # invert M_em = L_sr(I) I^2 on the fine monotone grid (it starts at I = 0, M_em = 0)
    if M_em >= Mg[Mg.size - 1]:
        return -1.0, 0.0, 0.0
    I = interp(M_em, Mg, Ig)
    emf = interp(I, Lx, Ly) * I * omega_m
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
    M_em = M_in + interp(omega_m, Mx, My) + c[C_J_R] * i12 * a / R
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
    M_res = interp(i12 * v / R, Mx, My)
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
    M_res = interp(omega_m, Mx, My)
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
