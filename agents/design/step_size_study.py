"""Step-size convergence study: fixed-step RK4 against a stiff reference solver.

Scenario: the launch from exact rest at full voltage (V_batt = 50.9 V) with i12 = 8 and its
wheel spin, 20 s. The reference is scipy's ``solve_ivp(method="Radau")`` on the very same
compiled right-hand side (``mvm_env.physics.evaluate``), restricted to the five dynamic states
(x, v, omega_f, omega_b, I): the energies do not feed back into the dynamics.

    python -m agents step-size-study --out out/study   # convergence.csv, convergence.png, tables

The RHS has kinks (the max() in the slip denominator, the Coulomb holds at rest, the
piecewise-linear lookup tables), so the reference integrates the first millisecond (current
rise, wheels released) separately with small steps, caps the step at 10 ms elsewhere, and
gets a central-difference Jacobian with sensible increments (scipy's own estimate overflows
on the constant x column and spoils the solution). Its own error is checked at rtol = 1e-10.
The kinks make the launch's observed order erratic (their local error is O(dt^2) and depends
on where a node falls inside a step); the order is measured again on 10-20 s, after the last
table node is crossed, against a Radau run at rtol = 1e-12 from the same state.

Stiffness: the stiffest mode is the front axle's tyre coupling at low speed,
lambda ~ -mu'(s) F_nf R^2 / (J_f max(v, omega_f R, v_eps)), mu'(0) = c1 c2 c3 ~ 10 (up to ~14
near s = 0.045), estimated along the trajectory with a finite-difference Jacobian; dt_stab is
where RK4's amplification |R(dt lambda)| first exceeds 1 (2.785 / |lambda| on the real axis).
It is largest at v <= v_eps: when the front wheels start to roll in the launch, and, stiffer
still (larger F_nf and mu'), just before the car comes to rest under braking; so v_eps, not the
wheel spin, sets the usable step. Above the limit RK4 does not blow up there: the front wheel
falls into a spurious bounded cycle (Pacejka saturates, omega_f >= 0 is projected), which
``meaningful`` detects from the front slip.
"""

from __future__ import annotations

import csv
import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from mvm_env.params import CarParams
from mvm_env.physics import DEFAULT_DT, N_STATE, evaluate, pack, rk4_advance
from mvm_env.physics import layout as L
from mvm_env.simulate import PhysicsError, simulate

DTS = (2e-3, 1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)   # [s] RK4 steps of the table
V_EPS_VALUES = (0.1, 0.2, 0.5, 1.0)                            # [m/s] slip-denominator floors
T_END = 20.0            # [s] launch duration
T_SPLIT = 1e-3          # [s] the reference integrates [0, T_SPLIT] on its own (kinks at rest)
T_WINDOW = 10.0         # [s] start of the smooth window: wheel spin long over and no lookup
                        # table node crossed after 8.1 s (omega_motor = 400 rad/s in M_res)
GRID_DT = 1e-3          # [s] common comparison grid
RK4_REAL_LIMIT = 2.785  # |z| where RK4's stability region meets the negative real axis
N_DYN = 5               # x, v, omega_f, omega_b, I
STATE_SCALE = np.array([1.0, 0.1, 0.4, 0.4, 1.0])   # [m, m/s, rad/s, rad/s, A] atol = rtol * scale
BRAKE_FROM, BRAKE_TORQUE, BRAKE_DURATION = 5.0, 300.0, 10.0  # [s, N*m, s] braking check
BRAKE_V_STOP = 0.1      # [v_eps] the braking reference ends at v = 0.1 v_eps: the wheels still
                        # roll (their slip is below 0.1) and the holds at rest are not reached
BRAKE_SCAN = (100.0, 150.0, 200.0, 250.0, 300.0, 350.0, 400.0)   # [N*m] front wheels roll
SLIP_TOL = 0.01         # a run is "meaningful" if the front slip stays within this of the reference


# ---------------------------------------------------------------------------------------------
# right-hand side and reference
# ---------------------------------------------------------------------------------------------
def _rhs5(p, tab, V, M=0.0):
    """f(t, y5) and a central-difference Jacobian for the five dynamic states."""
    buf = np.zeros(N_STATE)

    def f(t, y):
        buf[:N_DYN] = y
        return evaluate(buf, V, M, p, tab)[0][:N_DYN].copy()

    def jac(t, y):
        J = np.zeros((N_DYN, N_DYN))          # column 0 (x) stays zero: nothing depends on x
        for j in range(1, N_DYN):
            h = 1e-7 * max(abs(y[j]), STATE_SCALE[j])
            e = np.zeros(N_DYN)
            e[j] = h
            J[:, j] = (f(t, y + e) - f(t, y - e)) / (2.0 * h)
        return J

    return f, jac


@dataclass
class Reference:
    """Dense Radau solution; ``ref(t)`` -> (5, n) states."""

    parts: list          # [(t0, t1, OdeSolution)]
    rtol: float
    n_rhs: int
    n_steps: int
    seconds: float
    V: float = 0.0
    M_brake: float = 0.0

    def __call__(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((N_DYN, t.size))
        for k, (t0, t1, sol) in enumerate(self.parts):
            m = (t <= t1) if k == 0 else (t > t0)
            if m.any():
                out[:, m] = sol(t[m])
        return out

    @property
    def t0(self):
        return self.parts[0][0]

    @property
    def t_end(self):
        return self.parts[-1][1]

    def state(self, t):
        """Full 18-state vector at t (energies zero), to restart RK4 from."""
        y = np.zeros(N_STATE)
        y[:N_DYN] = self(t)[:, 0]
        return y

    def time_to(self, distance):
        """First time x(t) = distance [s] (root of the dense output)."""
        from scipy.optimize import brentq
        if self(self.t_end)[0, 0] < distance:
            return math.nan
        return brentq(lambda t: self(t)[0, 0] - distance, self.t0, self.t_end, xtol=1e-12)


def reference(params=None, voltage=None, t_end=T_END, rtol=1e-9, max_step=1e-2, brake=0.0,
              y0=None, t0=0.0, v_stop=None):
    """Radau on the compiled RHS, from exact rest (the first T_SPLIT seconds separately) or
    from the state y0 at t0; with v_stop it ends when v falls to v_stop (before the stop's
    Coulomb switches)."""
    from scipy.integrate import solve_ivp

    params = params or CarParams()
    V = params.battery.V_batt if voltage is None else float(voltage)
    p, tab = pack(params)
    f, jac = _rhs5(p, tab, V, float(brake))
    count = [0]

    def fc(t, y):
        count[0] += 1
        return f(t, y)

    kw = dict(method="Radau", rtol=rtol, atol=rtol * STATE_SCALE, jac=jac, dense_output=True)
    start = time.perf_counter()
    if y0 is None:
        # current rise and the release of both wheels happen inside the first millisecond
        spans = ((t0, t0 + T_SPLIT, 1e-5, 1e-8), (t0 + T_SPLIT, t_end, max_step, None))
        y = np.zeros(N_DYN)
    else:
        spans = ((t0, t_end, max_step, None),)
        y = np.asarray(y0, dtype=float)[:N_DYN].copy()
    if v_stop is not None:
        def stop(t, y):
            return y[1] - v_stop
        stop.terminal, stop.direction = True, -1
        kw["events"] = stop
    parts, steps = [], 0
    for a, b, ms, first in spans:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = solve_ivp(fc, (a, b), y, max_step=ms, first_step=first, **kw)
        if sol.status not in (0, 1):
            raise RuntimeError(f"Radau reference failed on [{a}, {b}] s: {sol.message}")
        parts.append((a, float(sol.t[-1]), sol.sol))
        steps += sol.t.size - 1
        y = sol.y[:, -1]
    return Reference(parts, rtol, count[0], steps, time.perf_counter() - start, V, float(brake))


# ---------------------------------------------------------------------------------------------
# RK4 runs and errors
# ---------------------------------------------------------------------------------------------
def _grid(dt):
    """Comparison grid: the smallest multiple of dt that is at least GRID_DT."""
    return dt * max(1, math.ceil(GRID_DT / dt - 1e-9))


def rk4_run(dt, params=None, voltage=None, t_end=T_END, y0=None, t0=0.0, brake=0.0,
            record_dt=None):
    """RK4 at step dt through ``simulate``: (t, Y5) every record_dt (default max(1 ms, dt)),
    or None if the run left the model's domain (non-finite state, lifted wheel)."""
    params = params or CarParams()
    V = params.battery.V_batt if voltage is None else float(voltage)
    rec = _grid(dt) if record_dt is None else record_dt
    try:
        tel = simulate(t_end - t0, V, brake_torque=brake, params=params, dt=dt,
                       control_dt=10 * rec, record_dt=rec, y0=y0)
    except PhysicsError:
        return None
    return tel.t + t0, tel.states[:, :N_DYN].T


def errors(run, ref):
    """max |RK4 - reference| of each of the five states (x, v, omega_f, omega_b, I)."""
    if run is None:
        return np.full(N_DYN, math.inf)
    t, Y = run
    m = (t >= ref.t0) & (t <= ref.t_end)
    return np.max(np.abs(Y[:, m] - ref(t[m])), axis=1)


def observed_order(e1, e2, dt1, dt2):
    """log(e1/e2) / log(dt1/dt2); nan if either error is not finite and positive."""
    if not (0 < e1 < math.inf and 0 < e2 < math.inf):
        return math.nan
    return math.log(e1 / e2) / math.log(dt1 / dt2)


# ---------------------------------------------------------------------------------------------
# stiffness and stability
# ---------------------------------------------------------------------------------------------
def rk4_amplification(z):
    return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)


def rk4_step_limit(lam):
    """Largest dt with |R(dt lam)| <= 1 for eigenvalues with Re(lam) < 0 (inf otherwise);
    vectorised bisection (the region's boundary is crossed once along each ray)."""
    lam = np.asarray(lam, dtype=complex)
    damped = lam.real < 0
    lo = np.zeros(lam.shape)
    hi = np.where(damped, 4.0 / np.where(damped, np.abs(lam), 1.0), 0.0)   # region in |z| < 3
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = rk4_amplification(mid * lam) <= 1.0
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return np.where(damped, lo, np.inf)


def _stiffness_grid(t0, t1):
    # fine where the wheels are released and the front is stiffest, coarse on the cruise
    g = [np.arange(0.0, 0.01, 2e-5), np.arange(0.01, 2.0, 5e-4), np.arange(2.0, 1e4, 2e-2)]
    t = np.concatenate(g) + t0
    return np.unique(np.append(t[t < t1], t1))


@dataclass
class Stiffness:
    t: np.ndarray           # [s]
    rho: np.ndarray         # [1/s] max |lambda| over the damped modes (Re < 0)
    dt_limit: np.ndarray    # [s] RK4 limit at each t
    t_star: float           # [s] where dt_limit is smallest
    lam_star: complex       # [1/s] the eigenvalue that sets it
    v_star: float           # [m/s] vehicle speed there
    F_nf_star: float        # [N] front normal force there
    slip_f_star: float      # [-] front slip there
    lam_formula: float      # [1/s] mu'(s) F_nf R^2 / (J_f max(v, omega_f R, v_eps)) at t_star
    lam_unstable: float     # [1/s] largest Re(lambda) > 0 (physical wheel-spin growth)

    @property
    def rho_max(self):
        return float(np.max(self.rho))

    @property
    def dt_stab(self):
        return float(np.min(self.dt_limit))

    @property
    def dt_stab_real(self):
        """2.785 / max|lambda|, the real-axis estimate."""
        return RK4_REAL_LIMIT / self.rho_max

    def window(self, t0):
        """Smallest RK4 limit from t0 on [s]."""
        return float(np.min(self.dt_limit[self.t >= t0]))


def stiffness(ref, params=None, t=None):
    """Eigenvalues of a finite-difference Jacobian of the RHS along the reference trajectory.

    States held at rest (a wheel, the car, the current) are left out of the Jacobian: there
    the RHS switches (Coulomb hold), which a difference quotient reads as a huge spurious
    eigenvalue, while RK4 meets the hold through the projection after each step.
    """
    params = params or CarParams()
    p, tab = pack(params)
    f, jac = _rhs5(p, tab, ref.V, ref.M_brake)
    t = _stiffness_grid(ref.t0, ref.t_end) if t is None else np.asarray(t)
    Y = ref(t)
    lam = np.zeros((t.size, N_DYN - 1), complex)       # x is a pure integrator: left out
    active = Y[1:] > 2e-7 * STATE_SCALE[1:, None]        # held states are frozen: left out
    for i in range(t.size):
        a = np.nonzero(active[:, i])[0] + 1
        if a.size:
            lam[i, :a.size] = np.linalg.eigvals(jac(t[i], Y[:, i])[np.ix_(a, a)])
    steps = rk4_step_limit(lam)                       # inf for held points and Re >= 0
    damped = lam.real < 0
    rho = np.max(np.where(damped, np.abs(lam), 0.0), axis=1)
    k = np.argmin(steps, axis=1)
    lim = steps[np.arange(t.size), k]
    lam_at = lam[np.arange(t.size), k]
    grow = float(np.max(lam.real))
    i = int(np.argmin(lim))
    y = np.zeros(N_STATE)
    y[:N_DYN] = Y[:, i]
    _, o = evaluate(y, ref.V, ref.M_brake, p, tab)
    v, w_f = Y[1, i], Y[2, i]
    s = o[L.O_SLIP_F]
    lam_formula = _pacejka_slope(s, p) * o[L.O_F_NF] * p[L.P_R] ** 2 / (
        p[L.P_J_F] * max(v, w_f * p[L.P_R], p[L.P_V_EPS]))
    return Stiffness(t, rho, lim, float(t[i]), complex(lam_at[i]), float(v),
                     float(o[L.O_F_NF]), float(s), float(lam_formula), grow)


def table_crossings(ref, params=None, t=None):
    """[(table, node, t)] where the trajectory crosses a node of a piecewise-linear lookup
    table: each is a kink of the RHS, where RK4's local error drops to O(dt^2). (The tyre's
    C1 Hermite table of the Pacejka curve has no kinks.)"""
    params = params or CarParams()
    p, tab = pack(params)
    t = np.arange(ref.t0, ref.t_end, GRID_DT) if t is None else t
    Y = ref(t)
    F_n = np.empty((2, t.size))
    y = np.zeros(N_STATE)
    for i in range(t.size):
        y[:N_DYN] = Y[:, i]
        o = evaluate(y, ref.V, ref.M_brake, p, tab)[1]
        F_n[:, i] = o[L.O_F_NF], o[L.O_F_NB]
    m, ty = params.motor, params.tyre
    lookups = (("L(I)", m.L_sr.x + m.L_s.x + m.L_r.x, Y[4]),
               ("M_res(omega_motor)", m.M_res.x, Y[3] * params.powertrain.i12),
               ("mu_roll(F_nf/2)", ty.mu_roll.x, F_n[0] / 2),
               ("mu_roll(F_nb/2)", ty.mu_roll.x, F_n[1] / 2))
    out = []
    for name, nodes, q in lookups:
        for node in np.unique(nodes):
            for j in np.nonzero(np.diff(np.sign(q - node)) != 0)[0]:
                out.append((name, float(node), float(t[j + 1])))
    return sorted(out, key=lambda r: r[2])


def _pacejka_slope(s, p, h=1e-7):
    c1, c2, c3, c4 = p[L.P_C1], p[L.P_C2], p[L.P_C3], p[L.P_C4]

    def mu(q):
        b = c3 * q
        return c1 * math.sin(c2 * math.atan(b - c4 * (b - math.atan(b))))
    return (mu(s + h) - mu(s - h)) / (2 * h)


def _front_slip(Y, v_eps, R):
    u, v = Y[2] * R, Y[1]
    return (u - v) / np.maximum(np.maximum(u, v), v_eps)


def meaningful(dt, ref, params=None, duration=1.0):
    """Does RK4 at dt track the reference through the stiff low-speed phase of ``ref``?

    Finite states and a front slip within SLIP_TOL of the reference after every millisecond
    (above the limit a spurious front-wheel limit cycle appears; the projection to
    omega_f >= 0 and the Pacejka saturation keep it bounded, so finiteness is not the test).
    """
    params = params or CarParams()
    p, tab = pack(params)
    span = ref.t_end - ref.t0 if duration is None else min(duration, ref.t_end - ref.t0)
    n = int(math.floor(span / dt + 1e-9))             # never past the reference's end
    y = ref.state(ref.t0)
    chunk = max(1, int(round(1e-3 / dt)))
    Y, t = [], []
    k = 0
    while k < n:
        m = min(chunk, n - k)
        rk4_advance(y, ref.V, ref.M_brake, p, tab, dt, m)
        k += m
        if not np.all(np.isfinite(y)):
            return False
        Y.append(y[:N_DYN].copy())
        t.append(ref.t0 + k * dt)
    Y = np.array(Y).T
    s = _front_slip(Y, p[L.P_V_EPS], p[L.P_R])
    s_ref = _front_slip(ref(np.array(t)), p[L.P_V_EPS], p[L.P_R])
    return bool(np.max(np.abs(s - s_ref)) < SLIP_TOL)


def largest_meaningful_dt(ref, params=None, lo=2.5e-5, hi=2e-3, rel=0.01, duration=1.0):
    """Bisection (in log dt) for the largest dt that is still meaningful."""
    if not meaningful(lo, ref, params, duration):
        return math.nan
    if meaningful(hi, ref, params, duration):
        return hi
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        if meaningful(mid, ref, params, duration):
            lo = mid
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------
def launch_reference(params=None, rtol=1e-9):
    return reference(params, rtol=rtol)


def window_reference(ref, params=None, rtol=1e-12):
    """Tight Radau over the smooth window from the launch reference's state at T_WINDOW."""
    return reference(params, ref.V, ref.t_end, rtol=rtol, y0=ref.state(T_WINDOW), t0=T_WINDOW)


def braking_reference(ref, params=None, t_brake=BRAKE_FROM, brake=BRAKE_TORQUE,
                      duration=BRAKE_DURATION, rtol=1e-9):
    """Radau for a stop from the launch state at t_brake: V = 0, constant braking torque, up
    to v = BRAKE_V_STOP v_eps (the stiffest part is v <= v_eps, just before the stop)."""
    params = params or CarParams()
    return reference(params, 0.0, t_brake + duration, rtol=rtol, brake=brake,
                     y0=ref.state(t_brake), t0=t_brake, v_stop=BRAKE_V_STOP * params.tyre.v_eps)


def braking_grid(bref):
    return np.arange(bref.t0, bref.t_end, 1e-3)


def braking_scan(ref, params=None, torques=BRAKE_SCAN):
    """[(M_brake, Stiffness)] for stops at several braking torques: the stiffest point is the
    front axle just before the stop, at the torque where mu'(s) F_nf peaks."""
    return [(M, stiffness(b, params, braking_grid(b)))
            for M in torques for b in [braking_reference(ref, params, brake=M)]]


# ---------------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------------
@dataclass
class Row:
    dt: float
    dv: float           # [m/s] max |v - v_ref| over the launch 0..20 s
    dx: float           # [m]
    dI: float           # [A]
    order_v: float
    order_x: float
    dv_w: float         # same on the smooth window T_WINDOW..20 s, restarted from ref(T_WINDOW)
    dx_w: float
    dI_w: float
    order_v_w: float
    order_x_w: float
    order_I_w: float
    finite: bool
    meaningful: bool
    margin: float       # dt_stab / dt at the launch's stiffest point
    t100: float         # [s] t(100 m) of this run
    seconds: float      # wall time of the 20 s run through simulate()


def _t_at(t, x, distance):
    j = int(np.argmax(x >= distance))
    if x[j] < distance or j == 0:
        return math.nan
    return float(t[j - 1] + (distance - x[j - 1]) / (x[j] - x[j - 1]) * (t[j] - t[j - 1]))


def convergence(dts=DTS, params=None, ref=None, wref=None, stiff=None):
    """One Row per dt (largest first), errors against the launch and the window references."""
    params = params or CarParams()
    ref = ref or launch_reference(params)
    wref = wref or window_reference(ref, params)
    stiff = stiff or stiffness(ref, params)
    rows = []
    y_w = wref.state(T_WINDOW)
    for dt in sorted(dts, reverse=True):
        start = time.perf_counter()
        run = rk4_run(dt, params, ref.V, ref.t_end)
        sec = time.perf_counter() - start
        e = errors(run, ref)
        e_w = errors(rk4_run(dt, params, ref.V, ref.t_end, y0=y_w, t0=T_WINDOW), wref)
        ok = run is not None and bool(np.all(np.isfinite(run[1])))
        rows.append(Row(dt, e[1], e[0], e[4], math.nan, math.nan, e_w[1], e_w[0], e_w[4],
                        math.nan, math.nan, math.nan, ok, ok and meaningful(dt, ref, params),
                        stiff.dt_stab / dt,
                        _t_at(run[0], run[1][0], 100.0) if ok else math.nan, sec))
    for a, b in zip(rows, rows[1:]):
        b.order_v = observed_order(a.dv, b.dv, a.dt, b.dt)
        b.order_x = observed_order(a.dx, b.dx, a.dt, b.dt)
        b.order_v_w = observed_order(a.dv_w, b.dv_w, a.dt, b.dt)
        b.order_x_w = observed_order(a.dx_w, b.dx_w, a.dt, b.dt)
        b.order_I_w = observed_order(a.dI_w, b.dI_w, a.dt, b.dt)
    return rows


def self_error(ref, tighter):
    """max |ref - tighter| of each state on the 1 ms grid of ref's interval."""
    t = np.arange(ref.t0, ref.t_end + 1e-12, GRID_DT)
    return np.max(np.abs(ref(t) - tighter(t)), axis=1)


def v_eps_effect(values=V_EPS_VALUES, params=None, dt=None):
    """Stiffness, stability limits and launch results for each slip-denominator floor."""
    params = params or CarParams()
    dt = DEFAULT_DT if dt is None else dt
    out = []
    for v_eps in values:
        pv = params.replace(v_eps=v_eps)
        ref = launch_reference(pv)
        st = stiffness(ref, pv)
        bref = braking_reference(ref, pv)
        bst = stiffness(bref, pv, braking_grid(bref))
        e = errors(rk4_run(dt, pv, ref.V, ref.t_end), ref)
        eb = errors(rk4_run(dt, pv, 0.0, bref.t_end, y0=bref.state(bref.t0), t0=bref.t0,
                            brake=bref.M_brake), bref)
        out.append(dict(v_eps=v_eps, rho_max=st.rho_max, t_star=st.t_star, dt_stab=st.dt_stab,
                        dt_max=largest_meaningful_dt(ref, pv), dt_stab_brake=bst.dt_stab,
                        dt_max_brake=largest_meaningful_dt(bref, pv, duration=None),
                        v_brake=bst.v_star, t100=ref.time_to(100.0),
                        x_end=float(ref(ref.t_end)[0, 0]), v_end=float(ref(ref.t_end)[1, 0]),
                        dt=dt, dv=e[1], dx=e[0], dv_brake=eb[1], dx_brake=eb[0],
                        margin=st.dt_stab / dt, margin_brake=bst.dt_stab / dt))
    return out


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------
def _fmt(x, spec=".2e"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown_table(rows, floor_w=None):
    """floor_w: window reference self-error (x, v, omega_f, omega_b, I); errors within 10x of
    it make the window order meaningless and are shown as "floor"."""
    head = ("| dt [s] | max\\|dv\\| [m/s] | max\\|dx\\| [m] | order v | order x "
            "| window max\\|dv\\| | window max\\|dx\\| | window max\\|dI\\| [A] "
            "| window order I | dt_stab/dt | stable? |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    prev = None
    for r in rows:
        stable = "yes" if r.meaningful else ("no: spurious front-wheel cycle" if r.finite
                                              else "no: diverges")
        o_I = _fmt(r.order_I_w, ".2f")
        if floor_w is not None and prev is not None and min(r.dI_w, prev.dI_w) < 10 * floor_w[4]:
            o_I = "floor"
        lines.append(f"| {r.dt:.1e} | {_fmt(r.dv)} | {_fmt(r.dx)} | {_fmt(r.order_v, '.2f')} "
                     f"| {_fmt(r.order_x, '.2f')} | {_fmt(r.dv_w)} | {_fmt(r.dx_w)} "
                     f"| {_fmt(r.dI_w)} | {o_I} | {r.margin:.2f} | {stable} |")
        prev = r
    return "\n".join(lines)


def v_eps_table(rows):
    dt = rows[0]["dt"] if rows else DEFAULT_DT
    lines = [f"| v_eps [m/s] | launch max\\|lambda\\| [1/s] | launch dt_stab [s] "
             f"| largest meaningful dt [s] | braking dt_stab [s] | t(100 m) [s] | x(20 s) [m] "
             f"| launch max\\|dv\\|, max\\|dx\\| at {dt:g} s "
             f"| braking max\\|dv\\|, max\\|dx\\| at {dt:g} s "
             f"| margin launch / braking at {dt:g} s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['v_eps']:.1f} | {r['rho_max']:.0f} | {r['dt_stab']:.2e} "
                     f"| {r['dt_max']:.2e} | {r['dt_stab_brake']:.2e} | {r['t100']:.4f} "
                     f"| {r['x_end']:.4f} | {r['dv']:.1e}, {r['dx']:.1e} "
                     f"| {r['dv_brake']:.1e}, {r['dx_brake']:.1e} "
                     f"| {r['margin']:.2f} / {r['margin_brake']:.2f} |")
    return "\n".join(lines)


def write_csv(rows, path):
    names = list(Row.__dataclass_fields__)
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(names)
        for r in rows:
            wr.writerow([getattr(r, n) for n in names])


def plot(rows, stiff, floor, path, dt_stab_brake=None):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("the convergence plot needs matplotlib: "
                          'pip install -e ".[plot]"') from None
    fig, ax = plt.subplots(figsize=(10.5, 5.5))
    ok = [r for r in rows if r.finite]
    dt = np.array([r.dt for r in ok])
    for attr, label, mk in (("dv", "max|dv| [m/s], launch 0-20 s", "o-"),
                            ("dx", "max|dx| [m], launch 0-20 s", "s-"),
                            ("dI_w", f"max|dI| [A], window {T_WINDOW:g}-20 s", "^--"),
                            ("dv_w", f"max|dv| [m/s], window {T_WINDOW:g}-20 s", "o--")):
        y = np.array([getattr(r, attr) for r in ok])
        m = np.isfinite(y)
        ax.loglog(dt[m], y[m], mk, label=label)
    bad = [r for r in ok if not r.meaningful]
    if bad:
        ax.loglog([r.dt for r in bad], [r.dv for r in bad], "rx", ms=11, mew=2,
                  label="spurious front-wheel cycle")
    ref_row = min((r for r in ok if math.isfinite(r.dI_w)), key=lambda r: abs(r.dt - 5e-4))
    ax.loglog(dt, ref_row.dI_w * (dt / ref_row.dt) ** 4, "k:", lw=1, label="slope 4")
    ax.axvline(stiff.dt_stab, color="r", lw=1.5,
               label=f"RK4 limit, launch's stiffest point {stiff.dt_stab:.2e} s")
    ax.axvline(stiff.dt_stab / 3, color="r", ls="--", lw=1, label="launch limit / 3")
    if dt_stab_brake is not None:
        ax.axvline(dt_stab_brake, color="darkorange", lw=1.5,
                   label=f"RK4 limit, braking to rest {dt_stab_brake:.2e} s")
        ax.axvline(dt_stab_brake / 3, color="darkorange", ls="--", lw=1,
                   label="braking limit / 3")
    ax.axvline(DEFAULT_DT, color="g", lw=1.5, label=f"DEFAULT_DT = {DEFAULT_DT:g} s")
    ax.axhline(1e-3, color="0.4", ls="-.", lw=1, label="requirement 1e-3 (m/s, m)")
    ax.axhline(max(floor[0], floor[1]), color="0.6", ls=":", lw=1,
               label="Radau self-error (rtol 1e-9 vs 1e-10), v and x")
    ax.set_xlabel("RK4 step dt [s]")
    ax.set_ylabel("max error against Radau")
    ax.set_title("Launch at 50.9 V, i12 = 8, from rest: RK4 vs Radau")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def rows_at(rows, dt=None):
    """The Row of dt (default DEFAULT_DT)."""
    dt = DEFAULT_DT if dt is None else dt
    return min(rows, key=lambda r: abs(r.dt - dt))
