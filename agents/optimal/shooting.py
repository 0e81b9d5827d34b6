"""The multiple-shooting NLP of one race format (CasADi, IPOPT) and its control segments."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import time

import numpy as np

from agents.optimal.casadi_model import LAYOUT_INDEX, N_Y, CasadiModel
from agents.optimal.spec import DISTANCE_MARGIN, ENERGY_MARGIN, RaceSpec
from mvm_env import CarParams, simulate
from mvm_env.physics import DEFAULT_DT


# --- the NLP ----------------------------------------------------------------------------------
def _jit_opts(jit):
    if not jit or shutil.which("gcc") is None and shutil.which("cc") is None:
        return {}, None
    d = tempfile.mkdtemp(prefix="mvm_opt_jit_")
    atexit.register(shutil.rmtree, d, True)
    cc = "gcc" if shutil.which("gcc") else "cc"
    return {"jit": True, "compiler": "shell", "jit_temp_suffix": True,
            "jit_options": {"compiler": cc, "flags": ["-O2"], "directory": d + os.sep,
                            "verbose": False}}, d


def segments(spec, n_periods, *, fine_control=2.0, fine_integrator=1.0, block=None,
             dt_coarse=None):
    """Control segments [(periods, n_sub per period, dt)] covering n_periods control periods.

    Launch window (t < fine_control): one segment per control period, so traction control has
    the env's full resolution. Later: blocks of ``block`` periods (a schedule that holds V over
    several periods is still an env schedule). RK4 substeps: DEFAULT_DT for t < fine_integrator
    (the stiff launch: slip denominators at low speed), dt_coarse later (the replay at DEFAULT_DT
    measures the difference; ~1e-6 relative on pulse-and-glide, ~1e-13 at full voltage).
    """
    c = spec.control_dt
    if block is None:
        block = {"min_time": 5, "max_distance": 10, "min_energy": 10}[spec.objective]
    if dt_coarse is None:   # the long energy races: 1e-3 s (RK4 h*lambda <= ~2 after launch)
        long = spec.objective == "min_energy" or spec.energy_budget is not None
        dt_coarse = 1e-3 if long else 5e-4
    n_fine = int(round(c / DEFAULT_DT))
    n_coarse = max(1, int(round(c / dt_coarse)))
    last_single = spec.objective == "min_time"
    n_main = n_periods - 1 if last_single else n_periods
    segs, k = [], 0
    while k < n_periods:
        if k >= n_main:
            segs.append((1, n_fine if k * c < fine_integrator - 1e-9 else n_coarse,
                         c / (n_fine if k * c < fine_integrator - 1e-9 else n_coarse)))
            k += 1
            continue
        t = k * c
        p = 1 if t < fine_control - 1e-9 else min(block, n_main - k)
        if t < fine_integrator - 1e-9:
            segs.append((p, n_fine, c / n_fine))
        else:
            segs.append((p, n_coarse, c / n_coarse))
        k += p
    return segs


class ShootingNLP:
    """Multiple-shooting NLP of one race format: one node per control segment."""

    def __init__(self, spec: RaceSpec, params: CarParams, n_ctrl: int, *, segs=None,
                 jit=True, hessian="limited-memory", preroll=0):
        import casadi as ca
        self.ca = ca
        self.spec, self.params = spec, params
        self.model = m = CasadiModel(params)
        c = spec.control_dt
        self.segs = segs if segs is not None else segments(spec, int(n_ctrl))
        self.periods = np.array([s[0] for s in self.segs])
        self.n_periods = int(self.periods.sum())
        S = self.N = len(self.segs)
        self.preroll = int(preroll)
        D = spec.distance or 1000.0
        self.sy = sy = np.array([max(D, 100.0), 20.0, 80.0, 80.0, 500.0, 1e5])
        self.su = su = np.array([m.V_max, m.M_max])
        Zy = ca.MX.sym("Zy", N_Y, S)            # scaled states at the ends of the segments
        Zu = ca.MX.sym("Zu", 2, S)              # scaled controls of the segments
        y0 = ca.MX.sym("y0", N_Y)               # start state (parameter)
        SY = ca.repmat(ca.DM(sy), 1, S)
        Yn = Zy * SY
        Yprev = ca.horzcat(y0, Yn[:, : S - 1])
        Uphys = Zu * ca.repmat(ca.DM(su), 1, S)
        # consecutive identical segments share one mapped integrator
        outs, j = [], 0
        while j < S:
            k = j
            while k + 1 < S and self.segs[k + 1] == self.segs[j]:
                k += 1
            p, n_sub, dt = self.segs[j]
            F = m.interval(p * n_sub, dt).map(k - j + 1)
            outs.append(F(Yprev[:, j: k + 1], Uphys[:, j: k + 1]))
            j = k + 1
        Ynext = ca.horzcat(*outs)
        g = [ca.vec((Ynext - Yn) / SY)]
        lbg, ubg = [np.zeros(N_Y * S)], [np.zeros(N_Y * S)]
        w = [ca.vec(Zy), ca.vec(Zu)]
        yN = Yn[:, S - 1]
        T_ref = spec.time_limit or 20.0
        if spec.objective == "min_time":
            # the env's rule: the finishing time is interpolated linearly inside the control
            # period in which the line is crossed -- here the last one (nodes N-1 -> N)
            if self.segs[-1][0] != 1:
                raise ValueError("min_time needs a last segment of one control period")
            x_a = Yn[0, S - 2] if S > 1 else y0[0]
            x_b = yN[0]
            f = ((self.n_periods - 1) * c + c * (spec.distance - x_a) / (x_b - x_a)) / T_ref
            g.append(ca.vertcat(x_a - spec.distance, x_b - spec.distance) / sy[0])
            lbg.append([-np.inf, 0.0]), ubg.append([0.0, np.inf])
        elif spec.objective == "max_distance":
            f = -yN[0] / sy[0]
            if spec.energy_budget is not None:
                g.append(yN[5] / spec.energy_budget)
                lbg.append([-np.inf]), ubg.append([1.0 - ENERGY_MARGIN])
        else:
            f = yN[5] / sy[5]
            g.append((yN[0] - spec.distance) / sy[0])
            lbg.append([DISTANCE_MARGIN / sy[0]]), ubg.append([np.inf])
        self.w = ca.vertcat(*w)
        self.g = ca.vertcat(*g)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        # bounds: v, omega, I >= 0 (the kernel projects onto these); controls in their boxes
        lby = np.array([-np.inf, 0.0, 0.0, 0.0, 0.0, -np.inf])
        lbw = [np.tile(lby, S), np.zeros(2 * S)]
        ubw = [np.full(N_Y * S, np.inf), np.ones(2 * S)]
        if self.preroll:                        # first periods fixed at full voltage, no brake
            k = 2 * self.preroll
            lbw[1][:k:2] = 1.0
            ubw[1][1:k:2] = 0.0
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.f = f
        opts = {"ipopt.linear_solver": "mumps", "ipopt.print_level": 0, "print_time": False,
                "ipopt.sb": "yes", "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-5,
                "ipopt.acceptable_iter": 5, "ipopt.acceptable_obj_change_tol": 1e-10,
                "ipopt.max_iter": 1000,
                "ipopt.mu_strategy": "adaptive", "ipopt.nlp_scaling_method": "gradient-based"}
        if hessian == "limited-memory":
            opts["ipopt.hessian_approximation"] = "limited-memory"
            opts["ipopt.limited_memory_max_history"] = 20
        jo, self._jit_dir = _jit_opts(jit)
        opts.update(jo)
        self.base_opts = opts
        self.nlp = {"x": self.w, "p": y0, "f": f, "g": self.g}
        self._solvers = {}

    def set_margin(self, margin):
        """Margin of the last constraint: [m] beyond the distance (min_energy) or fraction of
        the budget left unused (energy budget); bounds only, no rebuild."""
        if self.spec.objective == "min_energy":
            self.lbg[-1] = margin / self.sy[0]
        elif self.spec.energy_budget is not None:
            self.ubg[-1] = 1.0 - margin

    def solver(self, **ipopt):
        key = tuple(sorted(ipopt.items()))
        if key not in self._solvers:
            opts = dict(self.base_opts)
            opts.update({f"ipopt.{k}": v for k, v in ipopt.items()})
            self._solvers[key] = self.ca.nlpsol("opt", "ipopt", self.nlp, opts)
        return self._solvers[key]

    # per-period schedules <-> segments
    def to_segments(self, V, M):
        """Mean of per-period values over each segment (and the partial period for min_time)."""
        V, M = np.asarray(V, float), np.asarray(M, float)
        idx = np.r_[0, np.cumsum(self.periods)]
        Vs = np.array([V[a:b].mean() for a, b in zip(idx[:-1], idx[1:])])
        Ms = np.array([M[a:b].mean() for a, b in zip(idx[:-1], idx[1:])])
        return Vs, Ms

    def to_periods(self, Vs, Ms):
        V = np.repeat(Vs[: self.N], self.periods)
        M = np.repeat(Ms[: self.N], self.periods)
        return V, M

    def pack_guess(self, V, M):
        """w0 from a per-period schedule: averaged onto the segments, states by simulation."""
        Vs, Ms = self.to_segments(V, M)
        Vp, Mp = self.to_periods(Vs, Ms)
        c = self.spec.control_dt
        Y = simulate(len(Vp) * c, Vp, Mp, params=self.params, control_dt=c,
                     record_dt=c).states[:, list(LAYOUT_INDEX)]
        nodes = np.cumsum(self.periods)
        zy = (Y[nodes] / self.sy).ravel()
        zu = np.clip(np.c_[Vs[: self.N], Ms[: self.N]] / self.su, 0, 1).ravel()
        return np.concatenate([zy, zu])

    def unpack(self, w):
        """(node states (S, 6), per-period V, per-period M, tau)."""
        w = np.asarray(w).ravel()
        S = self.N
        Y = w[: N_Y * S].reshape(S, N_Y) * self.sy
        U = w[N_Y * S: N_Y * S + 2 * S].reshape(S, 2) * self.su
        Vs, Ms = U[:, 0], U[:, 1]
        tau = None
        if self.spec.objective == "min_time":     # where in the last period the line is
            x_a = Y[-2, 0] if S > 1 else 0.0
            tau = float((self.spec.distance - x_a) / (Y[-1, 0] - x_a) * self.spec.control_dt)
        V, M = self.to_periods(Vs, Ms)
        # the box is exact; clip rounding of IPOPT's interior iterates
        return Y, np.clip(V, 0, self.model.V_max), np.clip(M, 0, self.model.M_max), tau

    def solve(self, w0, y0=None, **ipopt):
        y0 = np.zeros(N_Y) if y0 is None else np.asarray(y0, float)
        S = self.solver(**ipopt)
        t0 = time.perf_counter()
        r = S(x0=w0, p=y0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        st = S.stats()
        Y, V, M, tau = self.unpack(r["x"])
        return {"w": np.asarray(r["x"]).ravel(), "f": float(r["f"]), "V": V, "M": M, "tau": tau,
                "Y": Y, "status": st.get("return_status"), "success": bool(st.get("success")),
                "iterations": int(st.get("iter_count", -1)), "wall_time": wall}

    def close(self):
        """Drop the solvers; CasADi deletes its JIT files, the folder goes at exit."""
        self._solvers.clear()


# --- solve one format -------------------------------------------------------------------------
