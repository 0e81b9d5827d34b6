"""The physics of ``mvm_env.physics`` (v2) transcribed in CasADi (for the reference optimum).

Same equations, same order of operations, same non-smooth rules as the numba kernels of
physics v2 (``derivatives._rhs`` and ``_at_load``; docs/physics.md):

- road (g_n, g_t) and corner (mu_y, friction ellipse e, cornering drag cd): the formats the
  optimum serves are on the flat straight, so these are the constants (g, 0, 0, 1, 0); they
  enter the rest only as values (``road``), so a later road needs only their expressions
- slip = (omega R - v_s) / max(omega R, v_s, v_eps)           (tyre.slip, fmax)
- Pacejka mu (times e), air F_air = 1/2 C A rho v_rel |v_rel|, rolling with mu_roll(F_n / 2)
  per wheel, motor X / XII with L_sr(I), L_s(I) + L_r(I), M_res(omega_motor) lookups: clamped
  linear interpolation (a sum of clamped ramps: equal to the kernel's ``interp`` up to rounding)
- the load-transfer loop: everything after the normal loads is a function of the trial N_b
  (``at_load``, a casadi.Function: axle loads, tyre forces, rest / static hold, front and rear
  wheels with the chain factor k and the held-wheel torques, the body couple of the car's
  ``model.body``, and the N_b that IX then asks for). The kernel's secant iteration on N_b is
  unrolled: the static start, one fixed-point step, then ``LOOP_SECANT`` secant steps, each
  frozen (if_else) once |residual| <= 1e-13 m_tot g as the kernel stops there. The iterates
  carry no derivatives; N_b gets the implicit function's (at the root), see ``rhs_expr``
- chain factor, held wheels, rest rules, the current's floor I >= 0 as if_else, and the RK4
  step's projection of v, omega_f, omega_b, I onto >= 0 (and the stick band) as the kernel's
- XII with R_m = R_s + R_r + R_wire and the battery R_batt d^2, d = V / V_batt (averaged buck,
  ``model.battery == "buck"``) or R_batt (the paper's circuit)

State of the CasADi model: y = (x, v_s, omega_f, omega_b, I, E_batt) -- the dynamic states and
the battery energy; the other audit energies of ``layout`` are not needed for optimisation.
Controls u = (V, M_brake). Parameters are baked in as constants from ``pack(params)``.

    >>> m = CasadiModel()                       # default car
    >>> m.rhs([0, 5, 20, 21, 100, 0], [50.9, 0]) # dy/dt, a casadi.DM
    >>> F = m.interval(n_sub=1000, dt=1e-4)     # RK4 over one 0.1 s control period
"""

from __future__ import annotations

import numpy as np

try:
    import casadi as ca
except ImportError as e:                                      # pragma: no cover
    raise ImportError("agents.optimal.casadi_model needs CasADi: pip install casadi "
                      "(the 'optimal' extra)") from e

from mvm_env import CarParams
from mvm_env.physics import layout as L
from mvm_env.physics import pack
from mvm_env.physics.rk4 import TINY, V_STICK

#: indices of the CasADi state vector
X, V_S, OMEGA_F, OMEGA_B, I_M, E_BATT = range(6)
N_Y = 6
STATE_NAMES = ("x", "v", "omega_f", "omega_b", "I", "E_batt")
#: the physics layout index of each CasADi state
LAYOUT_INDEX = (L.X, L.V_S, L.OMEGA_F, L.OMEGA_B, L.I_M, L.E_BATT)

#: secant steps after the fixed-point step (``at_load`` evaluations: 2 + LOOP_SECANT). The
#: kernel stops after at most 3 on the test's random states, 1 in the paper's body form (its
#: loop is affine but for mu_roll), and after 4, rarely 5, on states at rest or with held
#: wheels (braking hard; 1 in 2e4 needs 5, the 5th changing a_s by ~3e-7). Each step is one
#: ``at_load`` per rhs (~1/8 of its cost).
LOOP_SECANT = 5
#: the kernel's stopping rule, relative to m_tot g
LOOP_TOL = 1e-13

#: outputs of ``CasadiModel.at_load`` (the kernel's ``_at_load``, in its order)
AT_LOAD_NAMES = ("N_b_next", "a_s", "N_f", "F_nf", "F_nb", "F_tf", "F_tb", "F_cf", "F_cb",
                 "M_rollf", "M_rollb", "M_brakef_act", "M_brakeb_act", "eps_f", "eps_b", "M_load",
                 "M_wheel", "M_body", "rolled_back")
AT_LOAD_INPUTS = ("N_b", "v_s", "omega_f", "omega_b", "mu_f", "mu_b", "cd", "e", "g_n", "g_t",
                  "F_air", "M_em", "M_res", "M_brakef", "M_brakeb")



def interp(xs, ys, q):
    """Clamped piecewise-linear lookup (mvm_env.physics.lookup.interp) as a sum of ramps.

    y = y_0 + s_1 (q_c - x_0) + sum_j (s_j - s_(j-1)) max(q_c - x_(j-1), 0), q_c = q clamped to
    [x_0, x_n]: equal to the kernel's segment formula up to rounding, with ~4 operations per
    breakpoint instead of a chain of if_else (the lookups dominate the RK4 step's cost). A
    change of slope at the level of the slopes' rounding (a linear table given by its knots,
    as mu_roll) is no breakpoint.
    """
    n = len(xs)
    if n == 1:
        return ys[0] + 0.0 * q
    s = [(ys[j] - ys[j - 1]) / (xs[j] - xs[j - 1]) for j in range(1, n)]
    qc = ca.fmin(ca.fmax(q, xs[0]), xs[-1])
    out = ys[0] + s[0] * (qc - xs[0])
    for j in range(1, n - 1):
        if abs(s[j] - s[j - 1]) > 1e-12 * max(abs(s[j]), abs(s[j - 1])):
            out = out + (s[j] - s[j - 1]) * ca.fmax(qc - xs[j], 0.0)
    return out


def _no_grad(a):
    """a with a zero derivative (SX has no stop_diff): floor parts, exact for |a| >= 1 (else
    to 2^-52 absolute): floor(a) + (a - floor(a)), the fraction cut to integers of 2^-52."""
    f = ca.floor(a)
    return f + ca.floor((a - f) * 4503599627370496.0) * 2.220446049250313e-16


def _clip(a, lo, hi):
    return ca.fmin(ca.fmax(a, lo), hi)


class CasadiModel:
    """CasADi functions of the car's right-hand side and its RK4 integrator."""

    def __init__(self, params: CarParams | None = None, *, n_secant: int = LOOP_SECANT):
        self.params = params or CarParams()
        self.p, _ = pack(self.params)
        self.body_paper = bool(self.p[L.P_BODY_PAPER] != 0.0)
        self.buck = bool(self.p[L.P_BUCK] != 0.0)
        self.n_secant = int(n_secant)
        if self.n_secant < 1:
            raise ValueError(f"n_secant = {n_secant}: must be >= 1")
        m, t = self.params.motor, self.params.tyre
        self.tables = {name: (tuple(float(a) for a in tb.x), tuple(float(a) for a in tb.y))
                       for name, tb in (("L_sr", m.L_sr), ("L_s", m.L_s), ("L_r", m.L_r),
                                        ("M_res", m.M_res), ("mu_roll", t.mu_roll))}
        xs, ys_s = self.tables["L_s"]
        if xs == self.tables["L_r"][0]:          # one table for L_s + L_r (same grid): fewer ops
            self.tables["L_dyn"] = (xs, tuple(a + b for a, b in zip(ys_s, self.tables["L_r"][1])))
        self.V_max = float(self.p[L.P_V_BATT])
        self.M_max = float(self.p[L.P_M_BRAKE_MAX])
        ins = [ca.SX.sym(n) for n in AT_LOAD_INPUTS]
        outs = self._at_load_expr(*ins)
        #: the loop body (N_b, ...) -> AT_LOAD_NAMES, and (N_b_next, its slope in N_b). rhs
        #: calls them on SX, which inlines them: the CSE'd graph evaluates ~2x faster than
        #: never_inline call nodes (VM and JIT), the one-at_load growth per step is linear
        self.at_load = ca.Function("at_load", ins, list(outs), list(AT_LOAD_INPUTS),
                                   list(AT_LOAD_NAMES), {"cse": True})
        self.at_load_slope = ca.Function(
            "at_load_slope", ins, [outs[0], ca.jacobian(outs[0], ins[0])], list(AT_LOAD_INPUTS),
            ["N_b_next", "dN_b_next_dN_b"], {"cse": True})
        y = ca.SX.sym("y", N_Y)
        u = ca.SX.sym("u", 2)
        dy, outs = self.rhs_expr(y, u)
        self.rhs = ca.Function("rhs", [y, u], [dy], ["y", "u"], ["dy"], {"cse": True})
        self.outputs = ca.Function("outputs", [y, u], [ca.vertcat(*outs.values())],
                                   ["y", "u"], ["o"])
        self.output_names = tuple(outs)
        self._steps = {}

    # --- the right-hand side -------------------------------------------------------------
    def _lookup(self, name, q):
        xs, ys = self.tables[name]
        return interp(xs, ys, q)

    def _rolling(self, F_n_axle):
        """rolling.rolling_torque: per-wheel table at F_n / 2."""
        p = self.p
        F_n = ca.fmax(F_n_axle, 0.0)
        return p[L.P_R] * p[L.P_ROLL_SCALE] * self._lookup("mu_roll", 0.5 * F_n) * F_n

    def road(self, x, v_s):
        """(g_n, g_t, mu_y, e, cd) at x (derivatives._rhs): the flat straight (grade = kappa =
        0 exactly), i.e. the constants (g, 0, 0, 1, 0). A road would give grade(x), kappa(x)
        here; the formulas below are the kernel's for any grade and |kappa|."""
        p = self.p
        g, c1 = p[L.P_G], p[L.P_C1]
        grade, kappa = 0.0, 0.0
        if grade == 0.0 and kappa == 0.0:
            return g, 0.0, 0.0, 1.0, 0.0
        g_t = g * grade                                          # pragma: no cover (no road yet)
        g_n = g * ca.sqrt(1.0 - grade * grade)
        mu_y = v_s * v_s * kappa / g_n
        e = ca.if_else(mu_y > 0.0,
                       ca.if_else(mu_y >= c1, 0.0, ca.sqrt(1.0 - (mu_y / c1) ** 2)), 1.0)
        cd = ca.if_else(mu_y > 0.0, mu_y * mu_y / (c1 * p[L.P_C2] * p[L.P_C3]), 0.0)
        return g_n, g_t, mu_y, e, cd

    def _at_load_expr(self, N_b, v_s, omega_f, omega_b, mu_f, mu_b, cd, e, g_n, g_t, F_air,
                      M_em, M_res, M_brakef, M_brakeb):
        """derivatives._at_load: everything that follows from a trial N_b."""
        p = self.p
        R, i12, eta = p[L.P_R], p[L.P_I12], p[L.P_ETA]
        m0, m_f, m_b = p[L.P_M0], p[L.P_M_F], p[L.P_M_B]
        m_tot = m0 + m_f + m_b
        N_f = m0 * g_n - N_b                                 # VIII
        F_nf = N_f + m_f * g_n                               # II
        F_nb = N_b + m_b * g_n                               # V
        F_tf = -mu_f * F_nf                                  # Pacejka, backward positive
        F_tb = mu_b * F_nb
        F_cf = cd * F_nf                                     # cornering drag at the contacts
        F_cb = cd * F_nb
        M_rollf = self._rolling(F_nf)
        M_rollb = self._rolling(F_nb)
        a_s = (F_tb - F_tf - F_air - F_cf - F_cb - m_tot * g_t) / m_tot   # I + IV + VII

        # rest (v_s <= 0): static friction holds the car where brakes, rolling and motor can
        rest = ca.logic_and(v_s <= 0.0, a_s != 0.0)
        at_rest = ca.logic_and(omega_f <= 0.0, omega_b <= 0.0)
        H_f = M_brakef + M_rollf
        H_b = M_brakeb + M_rollb + eta * i12 * M_res
        drive = eta * i12 * M_em
        need = -m_tot * a_s                                  # extra forward ground force
        back = need > 0.0
        #   uphill / decelerating: the forward ground force the wheels can add, rear first
        hi_b = ca.if_else(omega_b <= 0.0, (drive + H_b) / R, e * p[L.P_C1] * F_nb)
        lo_f = ca.if_else(omega_f <= 0.0, -H_f / R, -e * p[L.P_C1] * F_nf)
        room_b = ca.fmax(hi_b - F_tb, 0.0)
        room_f = ca.fmax(F_tf - lo_f, 0.0)
        held_back = need <= room_b + room_f
        dG_b = ca.fmin(need, room_b)
        #   downhill / pushed, both wheels at rest: the backward one they can hold
        push = -need
        room_b2 = ca.fmax(F_tb - (drive - H_b) / R, 0.0)
        room_f2 = ca.fmax(H_f / R - F_tf, 0.0)
        held_fwd = push <= room_b2 + room_f2
        dG_b2 = ca.fmin(push, room_b2)
        c_back = ca.logic_and(ca.logic_and(rest, back), held_back)
        c_fwd = ca.logic_and(ca.logic_and(rest, ca.logic_and(ca.logic_not(back), at_rest)),
                             held_fwd)
        F_tb = ca.if_else(c_back, F_tb + dG_b, ca.if_else(c_fwd, F_tb - dG_b2, F_tb))
        F_tf = ca.if_else(c_back, F_tf - (need - dG_b),
                          ca.if_else(c_fwd, F_tf + (push - dG_b2), F_tf))
        a_s = ca.if_else(ca.logic_or(ca.logic_and(rest, back), c_fwd), 0.0, a_s)
        rolled_back = ca.logic_and(ca.logic_and(rest, back), ca.logic_not(held_back))

        # front wheels I-III (front_wheels.front_wheels): a held wheel reports actual torques
        J_b, J_r = p[L.P_J_B], p[L.P_J_R]
        eps_f = (-M_rollf + F_tf * R - M_brakef) / p[L.P_J_F]
        hold_f = ca.logic_and(omega_f <= 0.0, eps_f < 0.0)
        D = F_tf * R
        brake_f = _clip(D, -M_brakef, M_brakef)
        M_rollf = ca.if_else(hold_f, D - brake_f, M_rollf)
        M_brakef = ca.if_else(hold_f, brake_f, M_brakef)
        eps_f = ca.if_else(hold_f, 0.0, eps_f)

        # rear wheels IV-VI with X, XI (rear_wheels.rear_wheels)
        A = M_em - M_res                                     # net rotor torque before the chain
        B = M_rollb + M_brakeb + F_tb * R                    # resisting torque on the shaft
        k = ca.if_else(A * J_b + J_r * i12 * B >= 0.0, eta, 1.0 / eta)
        eps_b = (k * i12 * A - B) / (J_b + k * J_r * i12 * i12)
        hold_b = ca.logic_and(omega_b <= 0.0, eps_b < 0.0)
        T = k * i12 * M_em - F_tb * R                        # torque the holds must take
        brake_b = _clip(T, -M_brakeb, M_brakeb)
        T = T - brake_b
        cap = k * i12 * M_res
        hold = _clip(T, -cap, cap)
        M_wheel_h = k * i12 * M_em - hold
        M_load_free = A - J_r * i12 * eps_b                  # X
        M_wheel = ca.if_else(hold_b, M_wheel_h, k * i12 * M_load_free)   # XI
        M_load = ca.if_else(hold_b, M_wheel_h / (k * i12), M_load_free)
        M_rollb = ca.if_else(hold_b, T - hold, M_rollb)
        M_brakeb = ca.if_else(hold_b, brake_b, M_brakeb)
        eps_b = ca.if_else(hold_b, 0.0, eps_b)

        # body couple and IX (body.body_couple, body.rear_shaft_load)
        if self.body_paper:
            M_body = M_em
        else:
            M_body = M_wheel + J_r * i12 * eps_b - M_brakef - M_brakeb
        N_b_next = (m0 * g_n * p[L.P_L_F] + p[L.P_W] * (m0 * (a_s + g_t) + F_air) + M_body) / (
            p[L.P_L_F] + p[L.P_L_B])
        return (N_b_next, a_s, N_f, F_nf, F_nb, F_tf, F_tb, F_cf, F_cb, M_rollf, M_rollb,
                M_brakef, M_brakeb, eps_f, eps_b, M_load, M_wheel, M_body, rolled_back)

    def rhs_expr(self, y, u):
        """(dy, outputs) as SX expressions of state y (6) and control u = (V, M_brake)."""
        p = self.p
        v_s, omega_f, omega_b, I = y[V_S], y[OMEGA_F], y[OMEGA_B], y[I_M]
        R, g, i12 = p[L.P_R], p[L.P_G], p[L.P_I12]
        V = ca.fmin(ca.fmax(u[0], 0.0), p[L.P_V_BATT])
        M_brake = ca.fmin(ca.fmax(u[1], 0.0), p[L.P_M_BRAKE_MAX])
        M_brakef = p[L.P_BALANCE] * M_brake
        M_brakeb = M_brake - M_brakef

        g_n, g_t, mu_y, e, cd = self.road(y[X], v_s)

        # tyre: slip with the low-speed floor of the denominator, Pacejka in the ellipse
        v_eps = p[L.P_V_EPS]

        def slip(omega):
            w = omega * R
            return (w - v_s) / ca.fmax(ca.fmax(w, v_s), v_eps)

        def pacejka(s):
            b = p[L.P_C3] * s
            return p[L.P_C1] * ca.sin(p[L.P_C2] * ca.atan(b - p[L.P_C4] * (b - ca.atan(b))))

        slip_f, slip_b = slip(omega_f), slip(omega_b)
        mu_f, mu_b = e * pacejka(slip_f), e * pacejka(slip_b)

        # motor torque X, friction lookup, air
        omega_motor = i12 * omega_b
        L_sr = self._lookup("L_sr", I)
        M_em = L_sr * I * I
        M_res = self._lookup("M_res", ca.fmax(omega_motor, 0.0))
        v_rel = v_s + p[L.P_V_WIND]
        F_air = p[L.P_CAIR] * v_rel * ca.fabs(v_rel)

        # the load-transfer loop: the kernel's secant on N_b, unrolled
        m0 = p[L.P_M0]
        args = (v_s, omega_f, omega_b, mu_f, mu_b, cd, e, g_n, g_t, F_air, M_em, M_res,
                M_brakef, M_brakeb)

        sg = _no_grad

        def at_load(N):
            return self.at_load(N, *args)

        tol = LOOP_TOL * (m0 + p[L.P_M_F] + p[L.P_M_B]) * g
        N0 = m0 * g_n * p[L.P_L_F] / (p[L.P_L_F] + p[L.P_L_B])
        N_next = at_load(N0)[0]
        r0 = N_next - N0
        N1 = ca.if_else(ca.fabs(r0) > tol, N_next, N0)      # the fixed-point step
        for _ in range(self.n_secant):
            N1 = sg(N1)
            r1 = at_load(N1)[0] - N1
            d = r1 - r0
            N2 = ca.if_else(d == 0.0, N1 + r1, N1 - r1 * (N1 - N0) / d)
            N_prev, N0, r0 = N1, N1, r1
            N1 = ca.if_else(ca.fabs(r1) <= tol, N1, N2)     # the kernel stops there
        # The iterates carry no derivatives (sg): N_b's is the implicit function's, dN_b =
        # dG / (1 - dG/dN_b), G = N_b_next at the last-but-one iterate (the root itself once
        # the kernel's rule has stopped the iteration). Its value stays N1 (G - sg(G) = 0).
        # Differentiating the iterates instead is wrong where they cross a kink (a hold, the
        # chain factor), and drags every copy of at_load into the derivatives.
        G, dG_dN = self.at_load_slope(N_prev, *args)
        den = 1.0 - sg(dG_dN)
        N1 = sg(N1) + (G - sg(G)) / ca.if_else(den == 0.0, 1.0, den)
        r = at_load(N1)
        (_, a_s, N_f, F_nf, F_nb, F_tf, F_tb, F_cf, F_cb, M_rollf, M_rollb, M_brakef, M_brakeb,
         eps_f, eps_b, M_load, M_wheel, M_body, rolled_back) = r
        N_b = N1

        # circuit XII: motor loop R_m and the battery behind the chopper
        R_m = p[L.P_R_S] + p[L.P_R_R] + p[L.P_R_WIRE]
        d_duty = V / p[L.P_V_BATT]
        R_batt = p[L.P_R_BATT] * (d_duty * d_duty) if self.buck else p[L.P_R_BATT]
        if "L_dyn" in self.tables:
            L_dyn = self._lookup("L_dyn", I)
        else:
            L_dyn = self._lookup("L_s", I) + self._lookup("L_r", I)
        I_dot = (V - (R_m + R_batt) * I - L_sr * omega_motor * I) / L_dyn
        I_dot = ca.if_else(ca.logic_and(I <= 0.0, I_dot < 0.0), 0.0, I_dot)

        dy = ca.vertcat(v_s, a_s, eps_f, eps_b, I_dot, V * I)
        outs = {"slip_f": slip_f, "slip_b": slip_b, "mu_f": mu_f, "mu_b": mu_b,
                "M_motor": M_em, "M_res": M_res, "F_air": F_air, "N_f": N_f, "N_b": N_b,
                "F_nf": F_nf, "F_nb": F_nb, "F_tf": F_tf, "F_tb": F_tb,
                "M_rollf": M_rollf, "M_rollb": M_rollb, "M_brakef": M_brakef,
                "M_brakeb": M_brakeb, "M_load": M_load, "M_wheel": M_wheel, "M_body": M_body,
                "a": a_s, "eps_f": eps_f, "eps_b": eps_b, "I_dot": I_dot,
                "P_batt": V * I, "P_rbatt": R_batt * I * I, "P_cu": R_m * I * I,
                "omega_motor": omega_motor, "loop_residual": r[0] - N_b,
                "rolled_back": rolled_back}
        return dy, outs

    # --- integration ---------------------------------------------------------------------
    @staticmethod
    def project(y):
        """The RK4 kernel's projection after each step (integrate._project): v, omega_f,
        omega_b, I below the smallest normal float set to 0, and the Karnopp stick band (both
        wheels held and 0 < v < V_STICK: the car stops)."""
        def floor(a):
            return ca.if_else(a < TINY, 0.0, a)

        w_f, w_b, v = floor(y[OMEGA_F]), floor(y[OMEGA_B]), floor(y[V_S])
        held = ca.logic_and(ca.logic_and(w_f == 0.0, w_b == 0.0), v < V_STICK)
        v = ca.if_else(held, 0.0, v)
        return ca.vertcat(y[X], v, w_f, w_b, floor(y[I_M]), y[E_BATT])

    def step(self, dt=None):
        """One RK4 step of size dt (a number, or None for a symbolic dt input)."""
        key = ("step", dt)
        if key not in self._steps:
            y = ca.SX.sym("y", N_Y)
            u = ca.SX.sym("u", 2)
            h = ca.SX.sym("h") if dt is None else float(dt)
            f = self.rhs
            k1 = f(y, u)
            k2 = f(y + 0.5 * h * k1, u)
            k3 = f(y + 0.5 * h * k2, u)
            k4 = f(y + h * k3, u)
            y1 = self.project(y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
            ins = [y, u] + ([h] if dt is None else [])
            self._steps[key] = ca.Function("rk4", ins, [y1], {"cse": True})
        return self._steps[key]

    def interval(self, n_sub, dt=None, name="interval"):
        """Function (y, u[, h]) -> y after n_sub RK4 steps of dt (or of a symbolic h)."""
        step = self.step(dt)
        acc = step.mapaccum("acc", n_sub)          # loops in C/VM; no huge expression graph
        y = ca.MX.sym("y", N_Y)
        u = ca.MX.sym("u", 2)
        if dt is None:
            h = ca.MX.sym("h")
            out = acc(y, ca.repmat(u, 1, n_sub), ca.repmat(h, 1, n_sub))[:, -1]
            return ca.Function(name, [y, u, h], [out])
        out = acc(y, ca.repmat(u, 1, n_sub))[:, -1]
        return ca.Function(name, [y, u], [out])

    def simulate(self, y0, V, M, n_sub, dt):
        """Numerical replay of a schedule with the CasADi integrator (for checks); (N+1, 6)."""
        F = self.interval(n_sub, dt)
        ys = [np.asarray(y0, float)]
        for Vk, Mk in zip(V, M):
            ys.append(np.asarray(F(ys[-1], [Vk, Mk])).ravel())
        return np.array(ys)
