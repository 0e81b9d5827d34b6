"""Independent reference implementation of the "physics v2" model (pure Python + numpy/scipy).

Written from the model spec (physics v2) and the paper (Szántó, Hajdu, Sziki: equations I-XII)
only, as a check on the compiled kernel. Readable rather than fast: one state at a time, the
load-transfer loop solved with Brent's method on N_b (not the kernel's secant).

Conventions (the paper's): x forward along the road, F_tf > 0 backwards (road on the front
wheels), F_tb > 0 forwards (road on the rear wheels), wheel speeds > 0 rolling forwards,
moments > 0 nose-down (= the sense of a wheel rolling forwards). Per-axle values (two wheels):
m_f = 2 * m_f(wheel), J_f = 2 * J_f(wheel), same at the rear.

    car = car_dict(CarParams())
    out = reference_rhs(dict(x=0, v=7, omega_f=28, omega_b=28.2, I=60), 20.0, 0.0, car)
    out["a_s"], out["N_b"], out["P_batt"]

Fault codes (spec): 1 wheel lift, 2 off track, 3 rolls back, 4 out of table, 5 non-finite.

The freewheel (``powertrain.freewheel``): a hybrid system of two modes, integrated by
``reference_simulate_freewheel`` with solve_ivp events at the mode switches (the clutch torque
M_load reaching 0 from above while coupled; omega_r reaching i12 omega_b from below, and the
rotor reaching rest, while free), so every switch is located to the solver's tolerance and an
engagement happens at matched speed, with no impact.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

FAULT_LIFT, FAULT_OFF_TRACK, FAULT_ROLLBACK, FAULT_TABLE, FAULT_NONFINITE = 1, 2, 3, 4, 5

STATE_KEYS = ("x", "v", "omega_f", "omega_b", "I")
POWER_KEYS = ("P_batt", "P_cu", "P_rbatt", "P_mag", "P_res", "P_chain", "P_slipf", "P_slipb",
              "P_rollf", "P_rollb", "P_air", "P_brakef", "P_brakeb", "P_corner", "P_pot")
LOSS_KEYS = ("P_cu", "P_rbatt", "P_res", "P_chain", "P_slipf", "P_slipb", "P_rollf", "P_rollb",
             "P_air", "P_brakef", "P_brakeb", "P_corner")
ENERGY_KEYS = tuple("E_" + k[2:] for k in POWER_KEYS)


class ReferenceFault(RuntimeError):
    """The reference model left its domain (the kernel raises PhysicsError there)."""

    def __init__(self, code, t, state):
        self.code, self.t, self.state = code, t, state
        names = {1: "wheel lift", 2: "off track", 3: "rolls back", 4: "out of table",
                 5: "non-finite state"}
        super().__init__(f"fault {code} ({names.get(code)}) at t = {t} s, state {state}")


# --- the car -------------------------------------------------------------------------------
def car_dict(params):
    """Plain dict of scalars and (x, y) tables from a ``mvm_env.params.CarParams``.

    Axle values are computed here (2 x per wheel); m0 = car + driver - four wheels.
    """
    d = params.to_dict()
    mo, bt, pt = d["motor"], d["battery"], d["powertrain"]
    fw, rw, b, t, a, br = (d["front_wheels"], d["rear_wheels"], d["body"], d["tyre"], d["air"],
                           d["brakes"])

    def table(tab):
        return (np.asarray(tab["x"], dtype=float), np.asarray(tab["y"], dtype=float))

    m_f, m_b = 2.0 * fw["m_f"], 2.0 * rw["m_b"]
    m_tot = b["m_car"] + b["m_driver"]
    return dict(
        R_s=mo["R_s"], R_r=mo["R_r"], J_r=mo["J_r"],
        L_sr=table(mo["L_sr"]), L_s=table(mo["L_s"]), L_r=table(mo["L_r"]),
        M_res=table(mo["M_res"]),
        V_batt=bt["V_batt"], R_batt=bt["R_batt"], R_wire=bt["R_wire"],
        i12=pt["i12"], eta=pt["eta"],
        m_f=m_f, J_f=2.0 * fw["J_f"], m_b=m_b, J_b=2.0 * rw["J_b"],
        m0=m_tot - m_f - m_b, m_tot=m_tot,
        l_f=b["l_f"], l_b=b["l_b"], w=b["w"], g=b["g"],
        R=t["R"], c1=t["c1"], c2=t["c2"], c3=t["c3"], c4=t["c4"], v_eps=t["v_eps"],
        mu_roll=table(t["mu_roll"]), roll_scale=t["roll_scale"],
        cair=0.5 * a["C"] * a["A"] * a["rho"], v_wind=a["v_wind"],
        M_brake_max=br["M_brake_max"], brake_balance=br["balance"],
        freewheel=bool(pt.get("freewheel", False)),
    )


def interp(q, tab):
    """Piecewise-linear table, clamped at both ends (params.Table convention)."""
    return float(np.interp(q, tab[0], tab[1]))


def pacejka(s, c1, c2, c3, c4):
    """Section 3.2: mu = c1 sin(c2 atan(c3 s - c4 (c3 s - atan(c3 s)))), s as a fraction."""
    u = c3 * s
    return c1 * math.sin(c2 * math.atan(u - c4 * (u - math.atan(u))))


def _clip(z, lo, hi):
    return min(max(z, lo), hi)


# --- one evaluation of the right-hand side ---------------------------------------------------
def reference_rhs(state, V, M_brake, car, road=(0.0, 0.0), balance="whole_car", battery="buck",
                  corner_pitch=True, N_b_given=None, free=False):
    """Every quantity of the v2 model at one state.

    state: dict(x, v, omega_f, omega_b, I); V: supply voltage command [V]; M_brake: total
    braking torque command [N m]; road: (grade = sin(theta), kappa [1/m]).
    balance: "whole_car" (body moment from the whole-car balance) or "paper" (IX as printed).
    battery: "buck" (averaged chopper) or "paper" (XII as printed with V for V_batt).
    corner_pitch: the body moment gets -R*F_c, the pitch couple of the lateral tyre forces
    (docs/physics.md, section 5; the spec's correction of 21:58, in both body modes). False
    gives the spec as first printed, whose N_b misses the whole-car balance by R*F_c / l.
    N_b_given: evaluate at this N_b instead of solving the loop (diagnosis; then
    out["loop_residual"] says how far it is from the solution).
    free: a freewheel car whose clutch overruns: the rotor turns at state["omega_r"] on its
    own (J_r eps_r = M_em - M_res(omega_r)), the rear wheel without chain torque.
    Returns a dict: a_s, eps_f, eps_b, dI, loads, forces, torques, powers, fault (0 = none;
    with several faults the first of 2, 4, 1, 3) and faults (the set of all of them).
    """
    c = car
    v, wf, wb, I = (float(state[k]) for k in ("v", "omega_f", "omega_b", "I"))
    grade, kappa = (float(q) for q in road)
    out = dict(fault=0, faults=set())
    if not all(math.isfinite(q) for q in (v, wf, wb, I, float(state["x"]), V, M_brake, grade,
                                          kappa)):
        out["fault"] = FAULT_NONFINITE
        out["faults"] = {FAULT_NONFINITE}
        return out

    R, i12, eta, J_r = c["R"], c["i12"], c["eta"], c["J_r"]
    m0, m_f, m_b, m_tot = c["m0"], c["m_f"], c["m_b"], c["m_tot"]
    J_f, J_b = c["J_f"], c["J_b"]
    l_f, l_b, w = c["l_f"], c["l_b"], c["w"]
    c1, c2, c3, c4 = c["c1"], c["c2"], c["c3"], c["c4"]

    # controls: clipped; brake capacities split by the brake balance
    V = _clip(V, 0.0, c["V_batt"])
    M_brake = _clip(M_brake, 0.0, c["M_brake_max"])
    Mbf0 = c["brake_balance"] * M_brake
    Mbb0 = M_brake - Mbf0

    # road: grade = dz/ds = sin(theta); g_n normal, g_t along the road (uphill > 0)
    g_n = c["g"] * math.sqrt(1.0 - grade * grade)
    g_t = c["g"] * grade

    # tyres (section 3.2): slip with the low-speed floor v_eps, Pacejka, friction ellipse
    slip_f = (wf * R - v) / max(wf * R, v, c["v_eps"])
    slip_b = (wb * R - v) / max(wb * R, v, c["v_eps"])
    mu_y = v * v * abs(kappa) / g_n                 # lateral demand per unit normal load
    if mu_y >= c1:
        out["faults"].add(FAULT_OFF_TRACK)
        e = 0.0
    else:
        e = math.sqrt(1.0 - (mu_y / c1) ** 2)
    mu_f = e * pacejka(slip_f, c1, c2, c3, c4)
    mu_b = e * pacejka(slip_b, c1, c2, c3, c4)
    C_alpha = c1 * c2 * c3                          # d mu / d slip at 0 (cornering stiffness)
    k_c = mu_y * mu_y / C_alpha                     # cornering drag per unit normal load
    F_c = k_c * m_tot * g_n                         # total cornering drag (spec)

    # motor (X, XII) and chopper
    w_m = max(float(state["omega_r"]), 0.0) if free else i12 * wb   # omega_motor
    if w_m > c["M_res"][0][-1]:
        out["faults"].add(FAULT_TABLE)
    L_sr = interp(I, c["L_sr"])
    L_d = interp(I, c["L_s"]) + interp(I, c["L_r"])
    M_em = L_sr * I * I                             # X: M_motor = L_sr(I) I^2
    M_res = interp(w_m, c["M_res"])
    d = V / c["V_batt"]                             # duty of the chopper
    R_m = c["R_s"] + c["R_r"] + c["R_wire"]
    if battery == "buck":                           # XII, averaged buck converter
        R_bat_eff = d * d * c["R_batt"]
    elif battery == "paper":                        # XII as printed (V in place of V_batt)
        R_bat_eff = c["R_batt"]
    else:
        raise ValueError(f"battery = {battery!r}")
    dI = (V - R_bat_eff * I - R_m * I - L_sr * w_m * I) / L_d
    if I <= 0.0 and dI < 0.0:                       # I >= 0 (the chopper's diode)
        dI = 0.0

    v_rel = v + c["v_wind"]                         # head wind > 0
    F_air = c["cair"] * v_rel * abs(v_rel)

    def roll(F_n):                                  # section 3.2, table per wheel
        return R * c["roll_scale"] * interp(0.5 * F_n, c["mu_roll"]) * max(F_n, 0.0)

    def mechanics(N_b):
        """All mechanical quantities for a trial N_b (body load on the rear shaft)."""
        q = {}
        Mbf, Mbb = Mbf0, Mbb0                       # the driver's hill hold may add to them
        N_f = m0 * g_n - N_b                        # VIII (with grade)
        F_nf = N_f + m_f * g_n                      # II
        F_nb = N_b + m_b * g_n                      # V
        F_tf = -mu_f * F_nf                         # F_tf > 0 backwards
        F_tb = mu_b * F_nb
        F_cf, F_cb = k_c * F_nf, k_c * F_nb
        M_rollf, M_rollb = roll(F_nf), roll(F_nb)
        # sum of I, IV, VII: the car along the road
        a = (F_tb - F_tf - F_air - F_c - m_tot * g_t) / m_tot
        rest = 0
        if v <= 0.0 and a < 0.0:
            # at rest, pushed backwards: static friction holds the car if the wheels can
            F_need = -m_tot * a
            if wb <= 0.0:
                cap_b = (Mbb + M_rollb + (0.0 if free else eta * i12 * (M_em + M_res))) / R
            else:
                cap_b = c1 * e * F_nb - F_tb
            cap_f = (Mbf + M_rollf) / R
            dG_b = min(F_need, max(cap_b, 0.0))
            dG_f = min(F_need - dG_b, max(cap_f, 0.0))
            F_tb += dG_b
            F_tf -= dG_f
            short = F_need - dG_b - dG_f
            if short > 0.0 and wf <= 0.0 and wb <= 0.0 and V > 0.0:
                # hill hold: the driver brakes while the current builds, if the motor's torque
                # at the stall current of this V, less its friction, will lift the car
                I_stall = V / (R_m + R_bat_eff)
                M_stall = interp(I_stall, c["L_sr"]) * I_stall ** 2
                if eta * i12 * (M_stall - M_res) > R * F_need + M_rollf + M_rollb:
                    bal = c["brake_balance"]
                    Mbf, Mbb = Mbf + bal * short * R, Mbb + (1.0 - bal) * short * R
                    F_tf -= bal * short
                    F_tb += (1.0 - bal) * short
                    short = 0.0
            if short > 0.0:
                rest = FAULT_ROLLBACK
                a = (F_tb - F_tf - F_air - F_c - m_tot * g_t) / m_tot
            else:
                rest = -1
                a = 0.0
        elif v <= 0.0 and wf <= 0.0 and wb <= 0.0 and a > 0.0:
            # at rest, pushed forwards (downhill, tail wind): held if the wheels can; the
            # rear's window as in the held-wheel rule (M_res through eta; the spec reads
            # "M_res/eta..."; the kernel's author chose eta*i12*M_res, as the hold rule does)
            F_need = m_tot * a
            chain = 0.0 if free else eta * i12 * (M_res - M_em)
            cap_b = max((Mbb + M_rollb + chain) / R, 0.0)
            cap_f = max((Mbf + M_rollf) / R, 0.0)
            if F_need <= cap_b + cap_f:
                dG_b = min(F_need, cap_b)
                F_tb -= dG_b
                F_tf += F_need - dG_b
                a = 0.0
                rest = -2
        # III: front wheels
        eps_f = (-M_rollf + F_tf * R - Mbf) / J_f
        Mbf_act, Mrf_act, held_f = Mbf, M_rollf, False
        if wf <= 0.0 and eps_f < 0.0:               # held front wheels: actual torques
            eps_f, held_f = 0.0, True
            D = F_tf * R
            Mbf_act = _clip(D, -Mbf, Mbf)
            Mrf_act = D - Mbf_act
        # VI + X + XI: rear wheels with the rotor through the chain
        A = M_em - M_res
        B = M_rollb + Mbb + F_tb * R
        Mbb_act, Mrb_act, held_b = Mbb, M_rollb, False
        if free:                                    # VI without the chain; the rotor alone
            k, M_load, M_wheel = 1.0, 0.0, 0.0
            eps_b = -B / J_b
            eps_r = A / J_r
            if w_m <= 0.0 and eps_r < 0.0:          # a rotor at rest: its friction holds it
                eps_r = 0.0
            if wb <= 0.0 and eps_b < 0.0:
                eps_b, held_b = 0.0, True
                T = -F_tb * R
                Mbb_act = _clip(T, -Mbb, Mbb)
                Mrb_act = T - Mbb_act
        else:
            k = eta if (A * J_b + J_r * i12 * B) >= 0.0 else 1.0 / eta   # sign of M_load
            eps_b = (k * i12 * A - B) / (J_b + k * J_r * i12 * i12)
            M_load = A - J_r * i12 * eps_b              # X
            M_wheel = k * i12 * M_load                  # XI
        if not free and wb <= 0.0 and eps_b < 0.0:     # held rear wheels: actual torques
            eps_b, held_b = 0.0, True               # k of the free axle: continuous
            T = k * i12 * M_em - F_tb * R
            Mbb_act = _clip(T, -Mbb, Mbb)
            T -= Mbb_act
            hold_res = _clip(T, -k * i12 * M_res, k * i12 * M_res)
            T -= hold_res
            Mrb_act = T
            M_wheel = k * i12 * M_em - hold_res
            M_load = M_wheel / (k * i12)
        if not free:
            eps_r = i12 * eps_b
        # I, IV: loads on the shafts along the road
        T_f = m_f * (a + g_t) + F_tf + F_cf
        T_b = F_tb - F_cb - m_b * (a + g_t)
        # IX generalised: the moment the body receives from the drive train and brakes
        if balance == "whole_car":
            M_body = M_wheel + J_r * eps_r - (Mbf_act + Mbb_act)   # rotor: J_r d omega_r/dt
        elif balance == "paper":
            M_body = M_em
        else:
            raise ValueError(f"balance = {balance!r}")
        moment = m0 * g_n * l_f + w * (m0 * (a + g_t) + F_air) + M_body
        if corner_pitch:                            # the lateral forces' pitch couple
            moment -= R * F_c
        q.update(N_f=N_f, N_b=N_b, F_nf=F_nf, F_nb=F_nb, F_tf=F_tf, F_tb=F_tb, F_cf=F_cf,
                 F_cb=F_cb, a_s=a, eps_f=eps_f, eps_b=eps_b, eps_r=eps_r, M_rollf=Mrf_act,
                 M_rollb=Mrb_act,
                 M_brakef=Mbf_act, M_brakeb=Mbb_act, M_load=M_load, M_wheel=M_wheel, k=k,
                 T_f=T_f, T_b=T_b, M_body=M_body, held_f=held_f, held_b=held_b, rest=rest,
                 N_b_body=moment / (l_f + l_b))
        return q

    # the algebraic loop: N_b = N_b_body(N_b), bracketed and solved by Brent's method
    def G(N_b):
        return mechanics(N_b)["N_b_body"] - N_b

    N0 = m0 * g_n * l_f / (l_f + l_b)
    g0 = 0.0 if N_b_given is not None else G(N0)
    if N_b_given is not None:
        N_b = float(N_b_given)
    elif g0 == 0.0:
        N_b = N0
    else:
        step = abs(g0) + 1.0
        direction = 1.0 if g0 > 0.0 else -1.0
        lo, glo = N0, g0
        for _ in range(200):
            hi = N0 + direction * step
            ghi = G(hi)
            if (ghi > 0.0) != (glo > 0.0) or ghi == 0.0:
                break
            lo, glo, step = hi, ghi, 2.0 * step
        else:
            raise RuntimeError("no bracket for N_b")
        a_, b_ = (lo, hi) if lo < hi else (hi, lo)
        N_b = brentq(G, a_, b_, xtol=1e-300, rtol=8.9e-16, maxiter=400)
    q = mechanics(N_b)
    out.update(q)
    out["loop_residual"] = q["N_b_body"] - N_b
    if q["F_nf"] < 0.0 or q["F_nb"] < 0.0:
        out["faults"].add(FAULT_LIFT)
    if q["rest"] == FAULT_ROLLBACK:
        out["faults"].add(FAULT_ROLLBACK)
    # several faults at once: reported in this order (the spec sets no priority)
    out["fault"] = next((f for f in (FAULT_OFF_TRACK, FAULT_TABLE, FAULT_LIFT, FAULT_ROLLBACK)
                         if f in out["faults"]), 0)

    # powers (energy audit): P_batt = dKE/dt + P_pot + P_mag + losses
    held_f, held_b = q["held_f"], q["held_b"]
    P = dict(
        P_batt=V * I,
        P_cu=R_m * I * I,
        P_rbatt=R_bat_eff * I * I,
        P_mag=L_d * I * dI,
        P_res=M_res * w_m,
        P_chain=q["M_load"] * w_m - q["M_wheel"] * wb,
        P_slipf=-q["F_tf"] * (wf * R - v),          # = mu_f F_nf (omega_f R - v_s)
        P_slipb=q["F_tb"] * (wb * R - v),
        P_rollf=0.0 if held_f else q["M_rollf"] * wf,
        P_rollb=0.0 if held_b else q["M_rollb"] * wb,
        P_air=F_air * v,
        P_brakef=0.0 if held_f else q["M_brakef"] * wf,
        P_brakeb=0.0 if held_b else q["M_brakeb"] * wb,
        P_corner=F_c * v,
        P_pot=m_tot * g_t * v,
    )
    if held_b and not free:
        P["P_res"] = 0.0
        P["P_chain"] = 0.0
    out.update(P)
    out.update(
        dx=v, dv=q["a_s"], domega_f=q["eps_f"], domega_b=q["eps_b"], dI=dI,
        domega_r=q["eps_r"], free=free,
        V=V, M_brake=M_brake, d=d, g_n=g_n, g_t=g_t, slip_f=slip_f, slip_b=slip_b,
        mu_f=mu_f, mu_b=mu_b, mu_y=mu_y, e=e, F_c=F_c, F_air=F_air, omega_motor=w_m,
        M_em=M_em, M_res=M_res, L_sr=L_sr, L_d=L_d, R_m=R_m,
        M_brakef_cap=Mbf0, M_brakeb_cap=Mbb0,
    )
    return out


def kinetic_energy(state, car):
    """KE = 1/2 m_tot v^2 + 1/2 J_f omega_f^2 + 1/2 (J_b + J_r i12^2) omega_b^2 (freewheel:
    1/2 J_b omega_b^2 + 1/2 J_r omega_r^2, the rotor at its own speed)."""
    c = car
    if "omega_r" in state:
        return (0.5 * c["m_tot"] * state["v"] ** 2 + 0.5 * c["J_f"] * state["omega_f"] ** 2
                + 0.5 * c["J_b"] * state["omega_b"] ** 2 + 0.5 * c["J_r"] * state["omega_r"] ** 2)
    return (0.5 * c["m_tot"] * state["v"] ** 2 + 0.5 * c["J_f"] * state["omega_f"] ** 2
            + 0.5 * (c["J_b"] + c["J_r"] * c["i12"] ** 2) * state["omega_b"] ** 2)


def whole_car_residuals(out, car):
    """Whole-car balances (spec "Whole-car check") from returned quantities only.

    Returns (moment, force, normal, scale): residuals of the moment about the ground point
    below the body CoG, of the forces along the road and normal to it, and a scale for each.
    """
    c = car
    R, g_n, g_t, a = c["R"], out["g_n"], out["g_t"], out["a_s"]
    lhs = c["l_b"] * out["F_nb"] - c["l_f"] * out["F_nf"]
    terms = [(R + c["w"]) * (c["m0"] * (a + g_t) + out["F_air"]),
             R * (c["m_f"] + c["m_b"]) * (a + g_t),
             c["J_f"] * out["eps_f"], (c["J_b"] + c["J_r"] * c["i12"]) * out["eps_b"],
             out["M_rollf"], out["M_rollb"], c["l_b"] * c["m_b"] * g_n, -c["l_f"] * c["m_f"] * g_n]
    moment = lhs - sum(terms)
    m_scale = max(abs(c["l_b"] * out["F_nb"]), abs(c["l_f"] * out["F_nf"]),
                  *(abs(t) for t in terms))
    f_terms = [out["F_tb"], -out["F_tf"], -out["F_air"], -out["F_c"], -c["m_tot"] * g_t]
    force = c["m_tot"] * a - sum(f_terms)
    f_scale = max(abs(c["m_tot"] * a), *(abs(t) for t in f_terms), c["m_tot"] * c["g"] * 1e-3)
    normal = out["F_nf"] + out["F_nb"] - c["m_tot"] * g_n
    return moment, force, normal, (m_scale, f_scale, c["m_tot"] * g_n)


# --- integration -----------------------------------------------------------------------------
def _clamped(y):
    """The state with the negative values of v, omega_f, omega_b, I replaced by 0.

    The model's domain is v, omega, I >= 0 (rest, held wheels, the chopper's diode); a
    variable-step solver may probe slightly negative values (in its stages or Newton iterations)
    and between the kinks of these rules, so the rhs evaluates the model at the clamped state.
    Along the accepted solution the clamp only acts within the solver's tolerance of 0.
    """
    return dict(x=y[0], v=max(y[1], 0.0), omega_f=max(y[2], 0.0), omega_b=max(y[3], 0.0),
                I=max(y[4], 0.0))


def reference_simulate(duration, V_of_t, M_of_t=None, car=None, road_fn=None,
                       balance="whole_car", battery="buck", rtol=1e-10, atol=None,
                       method="DOP853", max_step=0.01, t_eval=None, breaks=(), corner_pitch=True):
    """Integrate (x, v, omega_f, omega_b, I) and the energy integrals from exact rest.

    V_of_t(t), M_of_t(t): controls; road_fn(x) -> (grade, kappa) (None: flat straight).
    breaks: times at which a control jumps (the integration restarts there).
    Returns a dict of arrays: t, the states (v, omega, I clamped at 0 as the model sees them),
    every E_* and, at the output times, a_s, N_b, fault.
    Raises ReferenceFault if the model faults at an output time.

    Method. The model is only mildly stiff (tyre slip and motor circuit, |lambda| ~ 3e3 1/s),
    but the held-wheel rule makes the rhs discontinuous at omega = 0 (eps jumps from -c to 0).
    Implicit solvers (Radau, LSODA) chatter there: their Newton iterations straddle the jump
    and a locked-wheel stop under full braking ran at ~1e-8 s steps (no progress in 250 s).
    The explicit DOP853 with error control crosses the jump once, after which the clamped state
    stays put; on a 10 s launch it agrees with Radau (rtol 1e-12) to 2e-9 m/s. Radau/BDF still
    work (with a finite-difference Jacobian over the 5 dynamic states) where no wheel locks.
    """
    if car is None:
        from mvm_env.params import CarParams
        car = car_dict(CarParams())
    if M_of_t is None:
        def M_of_t(t):
            return 0.0
    if road_fn is None:
        def road_fn(x):
            return (0.0, 0.0)
    n_e = len(ENERGY_KEYS)
    n = 5 + n_e
    if atol is None:
        # x [m], v [m/s], omega [rad/s], I [A], energies [J]
        atol = np.array([1e-9, 1e-11, 1e-10, 1e-10, 1e-8] + [1e-8] * n_e)

    def f(t, y):
        st = _clamped(y)
        o = reference_rhs(st, V_of_t(t), M_of_t(t), car, road_fn(y[0]), balance, battery,
                          corner_pitch)
        dy = np.empty(n)
        dy[:5] = (st["v"], o["a_s"], o["eps_f"], o["eps_b"], o["dI"])
        dy[5:] = [o[k] for k in POWER_KEYS]
        return dy

    def jac(t, y):
        # energies do not feed back: differentiate by the 5 dynamic states only
        J = np.zeros((n, n))
        f0 = f(t, y)
        for j in range(5):
            h = 1e-7 * max(abs(y[j]), 1.0)
            yp = y.copy()
            yp[j] += h
            J[:, j] = (f(t, yp) - f0) / h
        return J

    y0 = np.zeros(n)
    edges = [0.0] + sorted(b for b in breaks if 0.0 < b < duration) + [float(duration)]
    ts, ys = [], []
    for t0, t1 in zip(edges[:-1], edges[1:]):
        te = None
        if t_eval is not None:
            te = np.asarray([s for s in t_eval if t0 <= s <= t1])
        kw = dict(method=method, rtol=rtol, atol=atol, t_eval=te, max_step=max_step,
                  first_step=1e-8 if t0 == 0.0 else None)
        if method in ("Radau", "BDF"):
            kw["jac"] = jac
        sol = solve_ivp(f, (t0, t1), y0, **kw)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{t0}, {t1}]: {sol.message}")
        keep = slice(1, None) if (ts and sol.t.size and sol.t[0] == ts[-1][-1]) else slice(None)
        ts.append(sol.t[keep])
        ys.append(sol.y[:, keep])
        y0 = sol.y[:, -1].copy()
    t = np.concatenate(ts)
    Y = np.concatenate(ys, axis=1)
    res = dict(t=t)
    for i, k in enumerate(STATE_KEYS):
        res[k] = Y[i] if i == 0 else np.maximum(Y[i], 0.0)
    for i, k in enumerate(ENERGY_KEYS):
        res[k] = Y[5 + i]
    a, N_b, fault = [], [], []
    for j in range(t.size):
        st = _clamped(Y[:, j])
        o = reference_rhs(st, V_of_t(t[j]), M_of_t(t[j]), car, road_fn(Y[0, j]), balance,
                          battery, corner_pitch)
        a.append(o["a_s"])
        N_b.append(o["N_b"])
        fault.append(o["fault"])
        if o["fault"]:
            raise ReferenceFault(o["fault"], t[j], st)
    res.update(a_s=np.array(a), N_b=np.array(N_b), fault=np.array(fault))
    return res


def reference_simulate_freewheel(duration, V_of_t, M_of_t=None, car=None, road_fn=None,
                                 balance="whole_car", battery="buck", rtol=1e-10, atol=None,
                                 method="Radau", max_step=0.01, t_eval=None, breaks=()):
    """As reference_simulate for a car with a freewheel, from exact rest (coupled).

    The state is (x, v, omega_f, omega_b, I, omega_r) and the energy integrals. Coupled, the
    paper's equations hold and omega_r = i12 omega_b is carried along; the clutch overruns
    (terminal event) when M_load, the torque the chain would carry from the rotor, falls
    through 0 with the rear wheel free to turn. Overrunning, the rotor follows
    J_r eps_r = M_em - M_res(omega_r), and the clutch engages (terminal event) when
    omega_r - i12 omega_b rises through 0, at matched speed. A rotor that spins down to rest
    also ends a segment (its friction then holds it). At every segment start the mode is
    decided again from the state and the inputs. The controls are piecewise constant between
    breaks, V_of_t and M_of_t taken at each break (the kernel's control periods are).

    Returns the dict of reference_simulate plus omega_r, free (0/1 per output time),
    switches: a list of (t, "release" | "engage" | "rotor at rest").
    """
    if car is None:
        from mvm_env.params import CarParams
        car = car_dict(CarParams().replace(freewheel=True))
    if M_of_t is None:
        def M_of_t(t):
            return 0.0
    if road_fn is None:
        def road_fn(x):
            return (0.0, 0.0)
    i12 = car["i12"]
    n_e = len(ENERGY_KEYS)
    nd = 6
    n = nd + n_e
    if atol is None:
        atol = np.array([1e-9, 1e-11, 1e-10, 1e-10, 1e-8, 1e-10] + [1e-8] * n_e)

    def state_of(y, free):
        st = _clamped(y)
        st["omega_r"] = max(y[5], 0.0) if free else i12 * st["omega_b"]
        return st

    u = [0.0, 0.0]                                    # the segment's (V, M_brake)

    def evaluate(t, y, free):
        return reference_rhs(state_of(y, free), u[0], u[1], car, road_fn(y[0]), balance,
                             battery, True, free=free)

    def f_mode(free):
        def f(t, y):
            o = evaluate(t, y, free)
            st = state_of(y, free)
            dy = np.empty(n)
            dy[:nd] = (st["v"], o["a_s"], o["eps_f"], o["eps_b"], o["dI"], o["eps_r"])
            dy[nd:] = [o[k] for k in POWER_KEYS]
            return dy
        return f

    def jac_mode(f):
        def jac(t, y):
            J = np.zeros((n, n))
            f0 = f(t, y)
            for j in range(nd):
                h = 1e-7 * max(abs(y[j]), 1.0)
                yp = y.copy()
                yp[j] += h
                J[:, j] = (f(t, yp) - f0) / h
            return J
        return jac

    def clutch_torque(t, y):
        o = evaluate(t, y, False)
        return 1.0 if o["held_b"] else o["M_load"]
    clutch_torque.terminal, clutch_torque.direction = True, -1

    def slip(t, y):
        return y[5] - i12 * y[3]
    slip.terminal, slip.direction = True, 1

    def rotor_speed(t, y):
        return y[5]
    rotor_speed.terminal, rotor_speed.direction = True, -1

    def releases(t, y):
        o = evaluate(t, y, False)
        return (not o["held_b"]) and o["M_load"] < 0.0

    y = np.zeros(n)
    edges = [0.0] + sorted(b for b in breaks if 0.0 < b < duration) + [float(duration)]
    ts, ys, modes, switches = [], [], [], []
    free, last_t = False, -math.inf
    grace = 0.0       # after a switch, the new mode runs this long before its exit event is armed
    GRACE = 1e-6      # [s] (at the switch the exit function is 0 to the event's tolerance)
    for t0, t1 in zip(edges[:-1], edges[1:]):
        t = t0
        u[:] = V_of_t(t0), M_of_t(t0)
        while t < t1:
            if not free and releases(t, y):
                free = True
                switches.append((t, "release"))
            if free and y[5] - i12 * y[3] > 0.0:       # caught up exactly at a segment edge
                free = False
                switches.append((t, "engage"))
            if not free:
                y[5] = i12 * max(y[3], 0.0)
            events = [clutch_torque] if not free else [slip]
            t_seg = t1
            if grace > 0.0:
                events, t_seg = [], min(t1, t + grace)
            if free and y[5] > 0:
                events = events + [rotor_speed]
            grace = 0.0
            te, wanted = None, None
            if t_eval is not None:                     # (t1 too: the segment's end state)
                wanted = {float(s) for s in t_eval if t <= s <= t_seg}
                te = np.asarray(sorted(wanted | {float(t_seg)}))
            f = f_mode(free)
            kw = dict(method=method, rtol=rtol, atol=atol, t_eval=te, max_step=max_step,
                      first_step=1e-8 if t == 0.0 else None, events=events)
            if method in ("Radau", "BDF"):
                kw["jac"] = jac_mode(f)
            sol = solve_ivp(f, (t, t_seg), y, **kw)
            if sol.status < 0:
                raise RuntimeError(f"solve_ivp failed on [{t}, {t_seg}]: {sol.message}")
            st = np.atleast_1d(np.asarray(sol.t, dtype=float))
            keep = np.nonzero((st > last_t) & (np.isin(st, list(wanted)) if wanted is not None
                                               else True))[0]   # a segment edge only once
            if keep.size:
                last_t = st[keep[-1]]
            ts.append(st[keep])
            ys.append(np.asarray(sol.y).reshape(n, -1)[:, keep])
            modes.append(np.full(keep.size, 1.0 if free else 0.0))
            if sol.status == 0:
                y = np.asarray(sol.y).reshape(n, -1)[:, -1].copy()
                t_end = float(t_seg)
            if sol.status == 1:                        # an event ended the segment
                y = next(ye[0] for ye in sol.y_events if len(ye)).copy()
                t_end = next(tv[0] for tv in sol.t_events if len(tv))
                which = next(j for j, tv in enumerate(sol.t_events) if len(tv))
                ev = events[which]
                if ev is clutch_torque:
                    free, grace = True, GRACE
                    y[5] = i12 * max(y[3], 0.0)
                    switches.append((t_end, "release"))
                elif ev is slip:
                    free, grace = False, GRACE
                    y[5] = i12 * max(y[3], 0.0)
                    switches.append((t_end, "engage"))
                else:
                    y[5] = 0.0
                    switches.append((t_end, "rotor at rest"))
                if t_end <= t:                          # no progress: a chattering switch
                    raise RuntimeError(f"mode switch without progress at t = {t}")
            t = t_end
    t = np.concatenate(ts)
    Y = np.concatenate(ys, axis=1)
    F = np.concatenate(modes)
    res = dict(t=t, free=F, switches=switches)
    for i, k in enumerate(STATE_KEYS):
        res[k] = Y[i] if i == 0 else np.maximum(Y[i], 0.0)
    res["omega_r"] = np.where(F > 0, np.maximum(Y[5], 0.0), i12 * res["omega_b"])
    for i, k in enumerate(ENERGY_KEYS):
        res[k] = Y[nd + i]
    return res
