"""The right-hand side: the structural units composed into dy/dt for the state of layout.py.

Order of evaluation: road (grade, kappa) -> slips (from states) -> Pacejka mu, shrunk by the
friction ellipse of the corner -> motor torque, air force -> the load-transfer loop (a_s and
the axle loads, solved for N_b to rounding error: a step on the loop's own quadratic, then
secant) -> current.
Every power term of the energy audit is integrated with the state. A freewheel car in its
overrun mode (y[FREE] = 1, clutch.py) evaluates the rotor on its own (X') and the rear axle
without the chain (VI'); coupled, and for the paper's car, the arithmetic is the paper's.
"""

import math

from numba import njit

from .air import air_force
from .body import body_couple, rear_shaft_load
from .chopper import battery_resistance
from .clutch import free_rotor
from .front_wheels import front_axle_force, front_wheels
from .layout import (
    E_AIR, E_BATT, E_BRAKEB, E_BRAKEF, E_CHAIN, E_CLUTCH, E_CORNER, E_CU, E_MAG, E_POT, E_RBATT,
    E_RES, E_ROLLB, E_ROLLF, E_SLIPB, E_SLIPF, E_STICK, FAULT, FREE, F_LIFT, F_OFF_TRACK,
    F_ROLLBACK, F_TABLE, I_M, OMEGA_B, OMEGA_F, OMEGA_R, O_A, O_A_LAT, O_EPS_B, O_EPS_F, O_F_AIR,
    O_F_CB, O_F_CF, O_F_NB, O_F_NF, O_F_TB, O_F_TF, O_GRADE, O_I_DOT, O_KAPPA, O_MU_B, O_MU_F,
    O_MU_Y, O_M_BODY, O_M_BRAKEB, O_M_BRAKEF, O_M_LOAD, O_M_MOTOR, O_M_RES, O_M_ROLLB, O_M_ROLLF,
    O_M_WHEEL, O_N_B, O_N_F, O_OMEGA_MOT, O_P_AIR, O_P_BATT, O_P_BRAKEB, O_P_BRAKEF, O_P_CHAIN,
    O_P_CORNER, O_P_CU, O_P_MAG, O_P_POT, O_P_RBATT, O_P_RES, O_P_ROLLB, O_P_ROLLF, O_P_SLIPB,
    O_P_SLIPF, O_SLIP_B, O_SLIP_F, O_T_B, O_T_F, O_V, P_BALANCE, P_BODY_PAPER, P_BUCK, P_C1, P_C2,
    P_C3, P_C4, P_CAIR, P_ETA, P_EXACT_TYRE, P_FREEWHEEL, P_G, P_I12, P_J_B, P_J_F, P_J_R, P_L_B,
    P_L_F, P_M0, P_M_B, P_M_BRAKE_MAX, P_M_F, P_OMEGA_MAX, P_R, P_ROLL_SCALE, P_R_BATT, P_R_R,
    P_R_S, P_R_WIRE, P_V_BATT, P_V_EPS, P_V_WIND, P_W, T_MUROLL, V_S, X,
)
from .motor import current_rate, electromagnetic_torque, friction_torque, inductances
from .powertrain import chain_factor, motor_speed
from .rear_wheels import rear_axle_force, rear_wheels
from .road import road_at
from .rolling import rolling_torque, rolling_torque_slope
from .tyre import friction_coefficient, slip

_LOOP_ITER = 30


@njit(cache=True)
def rhs(y, V, M_brake, p, tab, dy, o):
    """dy/dt at state y under supply voltage V [V] and braking torque M_brake [N*m].

    Writes the derivative into dy and every intermediate quantity into o (layout.OUTPUT_NAMES).
    Returns 0, or the fault code (layout.FAULT_NAMES) this state is in.
    """
    # the mode a run-time flag: one inlined copy of _rhs serves both (not the hot path)
    return _rhs(y, V, M_brake, p, tab, dy, o, True, p[P_FREEWHEEL] != 0.0 and y[FREE] != 0.0)


@njit(cache=True)
def rhs_state(y, V, M_brake, p, tab, dy):
    """As rhs, without the outputs (the integrator's hot path; same arithmetic)."""
    # the clutch's mode as a constant: the paper's car compiles without the overrun branches
    if p[P_FREEWHEEL] != 0.0 and y[FREE] != 0.0:
        return _rhs_overrun(y, V, M_brake, p, tab, dy)
    return rhs_chained(y, V, M_brake, p, tab, dy)        # a call: no third copy of _rhs


@njit(cache=True)
def rhs_chained(y, V, M_brake, p, tab, dy):
    """rhs_state of a car without a freewheel, its rotor always chained: no mode test (the
    paper's car's hot path, rk4.py; the test alone cost it 5 %)."""
    return _rhs(y, V, M_brake, p, tab, dy, dy, False, False)


@njit(cache=True)
def _rhs_overrun(y, V, M_brake, p, tab, dy):
    """rhs_state of a freewheel car whose clutch overruns (a call of its own: the paper's car's
    hot path stays as small as before)."""
    return _rhs(y, V, M_brake, p, tab, dy, dy, False, True)


@njit(cache=True, inline="always")
def _at_load(N_b, p, tab, v_s, omega_f, omega_b, mu_f, mu_b, cd, e, g_n, g_t, F_air, M_em,
             M_res, M_brakef, M_brakeb, J_rc, M_em_body, M_spin, M_stall):
    """Everything that follows from a trial N_b; returns the N_b that IX then asks for first.

    M_em, M_res, J_rc: the rotor as the chain carries it (0, 0, 0 for an overrunning rotor);
    M_em_body: the stator's reaction (the paper's IX); M_spin: J_r eps_r of an overrunning
    rotor, which the body takes in the whole-car balance (coupled: J_rc i12 eps_b).

    Rest (v_s <= 0): static friction holds the car where its brakes, rolling and motor can
    (a_s = 0 with the static ground forces, rear axle first); beyond that, uphill, it rolls
    back (a fault: the model is one of forward motion), downhill it starts rolling.
    M_stall: the motor's torque at the stall current of this voltage, less its friction. A car
    at rest whose stall drive will start it up the grade is held, as a driver's brake would
    hold it while the current builds: the brakes take the deficit (no work at rest) until the
    drive does.
    """
    R, i12, eta = p[P_R], p[P_I12], p[P_ETA]
    m0, m_f, m_b = p[P_M0], p[P_M_F], p[P_M_B]
    m_tot = m0 + m_f + m_b
    N_f = m0 * g_n - N_b                                 # VIII
    F_nf = N_f + m_f * g_n                               # II
    F_nb = N_b + m_b * g_n                               # V
    F_tf = -mu_f * F_nf                                  # Pacejka, backward positive
    F_tb = mu_b * F_nb
    F_cf = cd * F_nf                                     # cornering drag at the contacts
    F_cb = cd * F_nb
    M_rollf = rolling_torque(F_nf, R, tab, T_MUROLL, p[P_ROLL_SCALE])
    M_rollb, dM_rollb, d2M_rollb = rolling_torque_slope(F_nb, R, tab, T_MUROLL, p[P_ROLL_SCALE])
    a_s = (F_tb - F_tf - F_air - F_cf - F_cb - m_tot * g_t) / m_tot   # I + IV + VII
    rolled_back = False
    if v_s <= 0.0 and a_s != 0.0:
        at_rest = omega_f <= 0.0 and omega_b <= 0.0
        H_f = M_brakef + M_rollf
        H_b = M_brakeb + M_rollb + eta * i12 * M_res
        drive = eta * i12 * M_em
        need = -m_tot * a_s                              # extra forward ground force for a_s = 0
        if need > 0.0:
            hi_b = (drive + H_b) / R if omega_b <= 0.0 else e * p[P_C1] * F_nb
            lo_f = -H_f / R if omega_f <= 0.0 else -e * p[P_C1] * F_nf
            room_b = max(hi_b - F_tb, 0.0)
            room_f = max(F_tf - lo_f, 0.0)
            if need <= room_b + room_f:
                dG_b = min(need, room_b)
                F_tb += dG_b
                F_tf -= need - dG_b
            elif at_rest and eta * i12 * M_stall > need * R + M_rollf + M_rollb:
                hold = need - room_b - room_f             # the driver's brake, by its balance
                F_tb += room_b + (1.0 - p[P_BALANCE]) * hold
                F_tf -= room_f + p[P_BALANCE] * hold
                M_brakef += p[P_BALANCE] * hold * R
                M_brakeb += (1.0 - p[P_BALANCE]) * hold * R
            else:
                rolled_back = True
            a_s = 0.0
        elif at_rest:
            push = -need                                 # the car would start forwards
            room_b = max(F_tb - (drive - H_b) / R, 0.0)
            room_f = max(H_f / R - F_tf, 0.0)
            if push <= room_b + room_f:
                dG_b = min(push, room_b)
                F_tb -= dG_b
                F_tf += push - dG_b
                a_s = 0.0
    eps_f, M_rollf, M_brakef = front_wheels(F_tf, omega_f, M_rollf, M_brakef, p[P_J_F], R)
    eps_b, M_load, M_wheel, M_rollb, M_brakeb = rear_wheels(
        F_tb, omega_b, M_em, M_res, M_rollb, M_brakeb, p[P_J_B], J_rc, i12, eta, R)
    M_body = body_couple(p[P_BODY_PAPER] != 0.0, M_em_body, M_wheel, J_rc, i12, eps_b, M_brakef,
                         M_brakeb)
    if M_spin != 0.0:
        M_body += M_spin
    N_b_next = rear_shaft_load(a_s, g_n, g_t, F_air, M_body, F_cf + F_cb, R, m0, p[P_L_F],
                               p[P_L_B], p[P_W])
    # dN_b_next/dN_b and its curvature, moving and both wheels free (else NaN: the caller
    # falls back to the secant). N_b moves load between the axles: F_tf, F_tb by mu_f, mu_b,
    # a_s by their difference, M_body (whole car) through eps_b; F_cf + F_cb stays the same.
    slope, curve = math.nan, 0.0
    if v_s > 0.0 and not (omega_f <= 0.0 and eps_f == 0.0) and not (
            omega_b <= 0.0 and eps_b == 0.0):
        l = p[P_L_F] + p[P_L_B]
        dM_body = 0.0
        if p[P_BODY_PAPER] == 0.0 and J_rc != 0.0:
            B = M_rollb + M_brakeb + F_tb * R
            k = chain_factor((M_em - M_res) * p[P_J_B] + J_rc * i12 * B, eta)
            c = J_rc * i12 * (1.0 - k * i12) / (p[P_J_B] + k * J_rc * i12 * i12)   # per dB
            dM_body = -c * (dM_rollb + R * mu_b)
            curve = -c * d2M_rollb / l
        slope = (p[P_W] * m0 * (mu_b - mu_f) / m_tot + dM_body) / l
    return (N_b_next, a_s, N_f, F_nf, F_nb, F_tf, F_tb, F_cf, F_cb, M_rollf, M_rollb, M_brakef,
            M_brakeb, eps_f, eps_b, M_load, M_wheel, M_body, rolled_back, slope, curve)


@njit(cache=True, inline="always")
def _first_step(N0, r0, slope, curve):
    """The root of N_b_next(N) - N from N0 (residual r0) on its quadratic (exact within a
    segment of the mu_roll table); with no slope known (NaN), the fixed-point step."""
    a = 1.0 - slope
    if not a > 0.0:
        return N0 + r0
    d = a * a - 2.0 * curve * r0
    if d < 0.0:
        return N0 + r0 / a
    return N0 + 2.0 * r0 / (a + math.sqrt(d))


@njit(cache=True, inline="always")
def _rhs(y, V, M_brake, p, tab, dy, o, write_o, free):
    v_s, omega_f, omega_b, I = y[V_S], y[OMEGA_F], y[OMEGA_B], y[I_M]
    R, g, i12 = p[P_R], p[P_G], p[P_I12]
    V = min(max(V, 0.0), p[P_V_BATT])
    M_brake = min(max(M_brake, 0.0), p[P_M_BRAKE_MAX])
    M_brakef = p[P_BALANCE] * M_brake
    M_brakeb = M_brake - M_brakef
    fault = 0

    grade, kappa = road_at(y[X], p, tab)
    g_t = g * grade                                      # along the road, positive uphill
    g_n = g * math.sqrt(1.0 - grade * grade) if grade != 0.0 else g
    c1 = p[P_C1]
    mu_y = v_s * v_s * kappa / g_n                       # lateral grip used (load-proportional)
    e, cd = 1.0, 0.0
    if mu_y > 0.0:
        if mu_y >= c1:
            fault = F_OFF_TRACK
            e = 0.0
        else:
            e = math.sqrt(1.0 - (mu_y / c1) ** 2)        # friction ellipse
        cd = mu_y * mu_y / (c1 * p[P_C2] * p[P_C3])      # F_y alpha, C_alpha = c1 c2 c3 F_n

    slip_f = slip(omega_f, v_s, R, p[P_V_EPS])
    slip_b = slip(omega_b, v_s, R, p[P_V_EPS])
    exact = p[P_EXACT_TYRE] != 0.0
    mu_f = e * friction_coefficient(slip_f, c1, p[P_C2], p[P_C3], p[P_C4], exact, tab)
    mu_b = e * friction_coefficient(slip_b, c1, p[P_C2], p[P_C3], p[P_C4], exact, tab)

    # free: a freewheel car whose clutch overruns (y[FREE] = 1, clutch.py)
    omega_motor = y[OMEGA_R] if free else motor_speed(omega_b, i12)
    if omega_motor > p[P_OMEGA_MAX]:
        fault = F_TABLE
    L_sr, L_d = inductances(I, tab)
    M_em = electromagnetic_torque(I, L_sr)
    M_res = friction_torque(omega_motor, tab)
    F_air = air_force(v_s, p[P_CAIR], p[P_V_WIND])
    M_em_c, M_res_c, J_rc, M_spin, eps_r = M_em, M_res, p[P_J_R], 0.0, 0.0
    if free:                                             # X': the rotor on its own
        eps_r = free_rotor(M_em, M_res, omega_motor, p[P_J_R])
        M_em_c, M_res_c, J_rc = 0.0, 0.0, 0.0
        if p[P_BODY_PAPER] == 0.0:
            M_spin = p[P_J_R] * eps_r

    R_m = p[P_R_S] + p[P_R_R] + p[P_R_WIRE]              # motor loop (wires on the motor side)
    R_batt = battery_resistance(V, p[P_V_BATT], p[P_R_BATT], p[P_BUCK] != 0.0)
    M_stall = 0.0                                        # at rest only: the drive to come
    if v_s <= 0.0 and V > 0.0:
        I_stall = V / (R_m + R_batt)
        M_stall = electromagnetic_torque(I_stall, inductances(I_stall, tab)[0]) - M_res

    # the load-transfer loop: a step on N_b with the analytic slope and curvature, then secant
    # (N_b_next is quadratic between the kinks of mu_roll, k and the holds); one call site of
    # _at_load, since each inlined copy costs seconds of compile time
    m0 = p[P_M0]
    N0 = m0 * g_n * p[P_L_F] / (p[P_L_F] + p[P_L_B])
    tol = 1e-13 * (m0 + p[P_M_F] + p[P_M_B]) * g
    N1, r0 = N0, 0.0
    for it in range(_LOOP_ITER + 2):       # at N0, a step on the loop's quadratic, then secant
        r = _at_load(N1, p, tab, v_s, omega_f, omega_b, mu_f, mu_b, cd, e, g_n, g_t, F_air,
                     M_em_c, M_res_c, M_brakef, M_brakeb, J_rc, M_em, M_spin, M_stall)
        r1 = r[0] - N1
        if it == 0:
            if abs(r1) <= tol:
                break                      # N0 stands
            r0, N1 = r1, _first_step(N0, r1, r[19], r[20])
            continue
        if abs(r1) <= tol or it == _LOOP_ITER + 1:
            break
        d = r1 - r0
        N2 = N1 + r1 if d == 0.0 else N1 - r1 * (N1 - N0) / d
        N0, r0, N1 = N1, r1, N2
    (_, a_s, N_f, F_nf, F_nb, F_tf, F_tb, F_cf, F_cb, M_rollf, M_rollb, M_brakef, M_brakeb,
     eps_f, eps_b, M_load, M_wheel, M_body, rolled_back, _, _) = r
    N_b = N1
    if rolled_back:
        fault = F_ROLLBACK
    if F_nf < 0.0 or F_nb < 0.0:
        fault = F_LIFT

    I_dot = current_rate(V, I, omega_motor, R_m + R_batt, L_sr, L_d)

    # powers [W]; a wheel at rest (or a stage value just below zero) dissipates nothing
    wf = max(omega_f, 0.0)
    wb = max(omega_b, 0.0)
    P_batt = V * I
    P_cu = R_m * I * I
    P_rbatt = R_batt * I * I
    P_mag = L_d * I * I_dot
    if free:
        P_res = M_res * max(omega_motor, 0.0)           # the chain carries nothing: P_chain = 0
    else:
        P_res = M_res * i12 * wb
        eps_r = i12 * eps_b
    P_chain = M_load * i12 * wb - M_wheel * wb
    P_slipf = -F_tf * (omega_f * R - v_s)
    P_slipb = F_tb * (omega_b * R - v_s)
    P_rollf, P_rollb = M_rollf * wf, M_rollb * wb
    P_air = F_air * v_s
    P_brakef, P_brakeb = M_brakef * wf, M_brakeb * wb
    P_corner = (F_cf + F_cb) * v_s
    P_pot = (m0 + p[P_M_F] + p[P_M_B]) * g_t * v_s

    dy[X] = v_s
    dy[V_S] = a_s
    dy[OMEGA_F] = eps_f
    dy[OMEGA_B] = eps_b
    dy[I_M] = I_dot
    dy[E_BATT] = P_batt
    dy[E_CU] = P_cu
    dy[E_MAG] = P_mag
    dy[E_RES] = P_res
    dy[E_CHAIN] = P_chain
    dy[E_SLIPF] = P_slipf
    dy[E_SLIPB] = P_slipb
    dy[E_ROLLF] = P_rollf
    dy[E_ROLLB] = P_rollb
    dy[E_AIR] = P_air
    dy[E_BRAKEF] = P_brakef
    dy[E_BRAKEB] = P_brakeb
    dy[E_STICK] = 0.0
    dy[E_RBATT] = P_rbatt
    dy[E_CORNER] = P_corner
    dy[E_POT] = P_pot
    dy[FAULT] = 0.0
    dy[OMEGA_R] = eps_r
    dy[E_CLUTCH] = 0.0                                   # booked at engagements (clutch.engage)
    dy[FREE] = 0.0                                       # the mode is fixed over a step

    if write_o:
        T_f = front_axle_force(a_s, g_t, F_tf, F_cf, p[P_M_F])
        T_b = rear_axle_force(a_s, g_t, F_tb, F_cb, p[P_M_B])
        o[O_A], o[O_EPS_F], o[O_EPS_B], o[O_OMEGA_MOT] = a_s, eps_f, eps_b, omega_motor
        o[O_M_MOTOR], o[O_M_RES], o[O_M_LOAD], o[O_M_WHEEL] = M_em, M_res, M_load, M_wheel
        o[O_V], o[O_I_DOT] = V, I_dot
        o[O_F_TF], o[O_F_TB], o[O_F_NF], o[O_F_NB] = F_tf, F_tb, F_nf, F_nb
        o[O_T_F], o[O_T_B], o[O_N_F], o[O_N_B] = T_f, T_b, N_f, N_b
        o[O_M_ROLLF], o[O_M_ROLLB], o[O_F_AIR] = M_rollf, M_rollb, F_air
        o[O_SLIP_F], o[O_SLIP_B], o[O_MU_F], o[O_MU_B] = slip_f, slip_b, mu_f, mu_b
        o[O_M_BRAKEF], o[O_M_BRAKEB], o[O_P_BATT] = M_brakef, M_brakeb, P_batt
        o[O_P_CU], o[O_P_MAG], o[O_P_RES], o[O_P_CHAIN] = P_cu, P_mag, P_res, P_chain
        o[O_P_SLIPF], o[O_P_SLIPB], o[O_P_ROLLF], o[O_P_ROLLB] = P_slipf, P_slipb, P_rollf, P_rollb
        o[O_P_AIR], o[O_P_BRAKEF], o[O_P_BRAKEB] = P_air, P_brakef, P_brakeb
        o[O_GRADE], o[O_KAPPA], o[O_A_LAT], o[O_MU_Y] = grade, kappa, v_s * v_s * kappa, mu_y
        o[O_F_CF], o[O_F_CB], o[O_M_BODY], o[O_P_RBATT] = F_cf, F_cb, M_body, P_rbatt
        o[O_P_CORNER], o[O_P_POT] = P_corner, P_pot
    return fault
