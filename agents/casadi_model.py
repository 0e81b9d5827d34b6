"""The physics of ``mvm_env.physics`` transcribed in CasADi (for the reference optimum).

Same equations, same order of operations, same non-smooth rules as the numba kernels:

- slip = (omega R - v_s) / max(omega R, v_s, v_eps)           (tyre.slip, fmax)
- Pacejka mu, air F_air = 1/2 C A rho v_rel |v_rel|, rolling with mu_roll(F_n / 2) per wheel
- motor X / XII with L_sr(I), L_s(I), L_r(I), M_res(omega_motor) lookups, clamped linear
  interpolation (a sum of clamped ramps: equal to the kernel's ``interp`` up to rounding)
- chain factor k = eta or 1/eta by the sign of A J_b + J_r i12 B               (if_else)
- body loop (a_s, N_f, N_b) solved exactly; front/rear wheel equations I-VI
- stick rules at rest (v_s, omega <= 0, I <= 0) as if_else, and the RK4 step's projection
  of v, omega_f, omega_b, I onto >= 0 as fmax (both act only at rest)

State of the CasADi model: y = (x, v_s, omega_f, omega_b, I, E_batt) -- the dynamic states and
the battery energy; the other audit energies of ``layout`` are not needed for optimisation.
Controls u = (V, M_brake). Parameters are baked in as constants from ``pack(params)``.

    >>> m = CasadiModel()                       # default car
    >>> m.rhs([0, 5, 20, 21, 100, 0], [50.9, 0]) # dy/dt, a casadi.DM
    >>> F = m.interval(n_sub=1000, dt=1e-4)     # RK4 over one 0.1 s control period
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

try:
    import casadi as ca
except ImportError as e:                                      # pragma: no cover
    raise ImportError("agents.casadi_model needs CasADi: pip install casadi "
                      "(the 'optimal' extra)") from e

from mvm_env import CarParams
from mvm_env.physics import layout as L
from mvm_env.physics import pack

try:
    from mvm_env.physics.integrate import V_STICK
except ImportError:                                            # older physics: no stick band
    V_STICK = 0.0

#: indices of the CasADi state vector
X, V_S, OMEGA_F, OMEGA_B, I_M, E_BATT = range(6)
N_Y = 6
STATE_NAMES = ("x", "v", "omega_f", "omega_b", "I", "E_batt")
#: the physics layout index of each CasADi state
LAYOUT_INDEX = (L.X, L.V_S, L.OMEGA_F, L.OMEGA_B, L.I_M, L.E_BATT)


def params_hash(params: CarParams | None = None) -> str:
    """sha256 of the car's parameter dict (JSON, sorted keys): identifies cached optima."""
    params = params or CarParams()
    blob = json.dumps(params.to_dict(), sort_keys=True, default=float).encode()
    return hashlib.sha256(blob).hexdigest()


def interp(xs, ys, q):
    """Clamped piecewise-linear lookup (mvm_env.physics.lookup.interp) as a sum of ramps.

    y = y_0 + s_1 (q_c - x_0) + sum_j (s_j - s_(j-1)) max(q_c - x_(j-1), 0), q_c = q clamped to
    [x_0, x_n]: equal to the kernel's segment formula up to rounding, with ~4 operations per
    breakpoint instead of a chain of if_else (the lookups dominate the RK4 step's cost).
    """
    n = len(xs)
    if n == 1:
        return ys[0] + 0.0 * q
    s = [(ys[j] - ys[j - 1]) / (xs[j] - xs[j - 1]) for j in range(1, n)]
    qc = ca.fmin(ca.fmax(q, xs[0]), xs[-1])
    out = ys[0] + s[0] * (qc - xs[0])
    for j in range(1, n - 1):
        if s[j] != s[j - 1]:
            out = out + (s[j] - s[j - 1]) * ca.fmax(qc - xs[j], 0.0)
    return out


class CasadiModel:
    """CasADi functions of the car's right-hand side and its RK4 integrator."""

    def __init__(self, params: CarParams | None = None):
        self.params = params or CarParams()
        self.p, _ = pack(self.params)
        m, t = self.params.motor, self.params.tyre
        self.tables = {name: (tuple(float(a) for a in tb.x), tuple(float(a) for a in tb.y))
                       for name, tb in (("L_sr", m.L_sr), ("L_s", m.L_s), ("L_r", m.L_r),
                                        ("M_res", m.M_res), ("mu_roll", t.mu_roll))}
        xs, ys_s = self.tables["L_s"]
        if xs == self.tables["L_r"][0]:          # one table for L_s + L_r (same grid): fewer ops
            self.tables["L_dyn"] = (xs, tuple(a + b for a, b in zip(ys_s, self.tables["L_r"][1])))
        self.V_max = float(self.p[L.P_V_BATT])
        self.M_max = float(self.p[L.P_M_BRAKE_MAX])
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

    def rhs_expr(self, y, u):
        """(dy, outputs) as SX expressions of state y (6) and control u = (V, M_brake)."""
        p = self.p
        v_s, omega_f, omega_b, I = y[V_S], y[OMEGA_F], y[OMEGA_B], y[I_M]
        R, g, i12 = p[L.P_R], p[L.P_G], p[L.P_I12]
        V = ca.fmin(ca.fmax(u[0], 0.0), p[L.P_V_BATT])
        M_brake = ca.fmin(ca.fmax(u[1], 0.0), p[L.P_M_BRAKE_MAX])
        M_brakef = p[L.P_BALANCE] * M_brake
        M_brakeb = M_brake - M_brakef

        # tyre: slip with the low-speed floor of the denominator, Pacejka
        v_eps = p[L.P_V_EPS]

        def slip(omega):
            w = omega * R
            return (w - v_s) / ca.fmax(ca.fmax(w, v_s), v_eps)

        def pacejka(s):
            b = p[L.P_C3] * s
            return p[L.P_C1] * ca.sin(p[L.P_C2] * ca.atan(b - p[L.P_C4] * (b - ca.atan(b))))

        slip_f, slip_b = slip(omega_f), slip(omega_b)
        mu_f, mu_b = pacejka(slip_f), pacejka(slip_b)

        # motor torque X, friction lookup, air
        omega_motor = i12 * omega_b
        L_sr = self._lookup("L_sr", I)
        M_em = L_sr * I * I
        M_res = self._lookup("M_res", ca.fmax(omega_motor, 0.0))
        v_rel = v_s + p[L.P_V_WIND]
        F_air = p[L.P_CAIR] * v_rel * ca.fabs(v_rel)

        # body VII-IX: the (a_s, N_b) loop solved exactly
        m0, m_f, m_b = p[L.P_M0], p[L.P_M_F], p[L.P_M_B]
        l_f, l_b, w = p[L.P_L_F], p[L.P_L_B], p[L.P_W]
        l = l_f + l_b
        c = F_air * w + m0 * g * l_f + M_em
        d_mu = mu_b - mu_f
        a_s = (d_mu * c / l + mu_b * m_b * g + mu_f * (m0 + m_f) * g - F_air) / (
            m0 + m_f + m_b - d_mu * m0 * w / l)
        # at rest the car cannot roll backwards, and with both wheels at rest their static
        # friction holds it (it starts only through a turning wheel)
        at_rest = ca.logic_and(omega_f <= 0.0, omega_b <= 0.0)
        a_s = ca.if_else(ca.logic_and(v_s <= 0.0, ca.logic_or(a_s < 0.0, at_rest)), 0.0, a_s)
        N_b = (m0 * w * a_s + c) / l
        N_f = m0 * g - N_b

        # rolling: per-wheel table at F_n / 2
        def rolling(F_n_axle):
            F_n = ca.fmax(F_n_axle, 0.0)
            return R * p[L.P_ROLL_SCALE] * self._lookup("mu_roll", 0.5 * F_n) * F_n

        F_nf = N_f + m_f * g
        F_nb = N_b + m_b * g
        M_rollf, M_rollb = rolling(F_nf), rolling(F_nb)

        # front wheels I-III
        F_tf = -mu_f * F_nf
        eps_f = (-M_rollf + F_tf * R - M_brakef) / p[L.P_J_F]
        eps_f = ca.if_else(ca.logic_and(omega_f <= 0.0, eps_f < 0.0), 0.0, eps_f)

        # rear wheels IV-VI with X, XI (chain factor by the direction of power flow)
        J_b, J_r, eta = p[L.P_J_B], p[L.P_J_R], p[L.P_ETA]
        F_tb = mu_b * F_nb
        A = M_em - M_res
        B = M_rollb + M_brakeb + F_tb * R
        k = ca.if_else(A * J_b + J_r * i12 * B >= 0.0, eta, 1.0 / eta)
        eps_b = (k * i12 * A - B) / (J_b + k * J_r * i12 * i12)
        eps_b = ca.if_else(ca.logic_and(omega_b <= 0.0, eps_b < 0.0), 0.0, eps_b)

        # circuit XII
        R_total = p[L.P_R_S] + p[L.P_R_R] + p[L.P_R_BATT] + p[L.P_R_WIRE]
        if "L_dyn" in self.tables:
            L_dyn = self._lookup("L_dyn", I)
        else:
            L_dyn = self._lookup("L_s", I) + self._lookup("L_r", I)
        I_dot = (V - R_total * I - L_sr * omega_motor * I) / L_dyn
        I_dot = ca.if_else(ca.logic_and(I <= 0.0, I_dot < 0.0), 0.0, I_dot)

        dy = ca.vertcat(v_s, a_s, eps_f, eps_b, I_dot, V * I)
        outs = {"slip_f": slip_f, "slip_b": slip_b, "mu_f": mu_f, "mu_b": mu_b,
                "M_motor": M_em, "F_air": F_air, "N_f": N_f, "N_b": N_b, "F_tb": F_tb,
                "P_batt": V * I, "omega_motor": omega_motor}
        return dy, outs

    # --- integration ---------------------------------------------------------------------
    @staticmethod
    def project(y):
        """The RK4 kernel's projection after each step: v, omega_f, omega_b, I >= 0, and the
        Karnopp stick band (both wheels held and 0 < v < V_STICK: the car stops)."""
        w_f, w_b = ca.fmax(y[OMEGA_F], 0.0), ca.fmax(y[OMEGA_B], 0.0)
        v = ca.fmax(y[V_S], 0.0)
        held = ca.logic_and(ca.logic_and(w_f == 0.0, w_b == 0.0), v < V_STICK)
        v = ca.if_else(held, 0.0, v)
        return ca.vertcat(y[X], v, w_f, w_b, ca.fmax(y[I_M], 0.0), y[E_BATT])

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
