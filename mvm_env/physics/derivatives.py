"""The right-hand side: the structural units composed into dy/dt for the state of layout.py.

Order of evaluation: slips (from states) -> Pacejka mu -> motor torque, air force ->
body loop (a_s, N_f, N_b) -> normal loads, rolling torques -> wheel accelerations -> current.
Every power term of the energy audit is integrated with the state.
"""

from numba import njit

from .air import air_force
from .body import body
from .front_wheels import front_wheels
from .layout import (
    E_AIR, E_BATT, E_BRAKEB, E_BRAKEF, E_CHAIN, E_CU, E_MAG, E_RES, E_ROLLB, E_ROLLF, E_SLIPB,
    E_SLIPF, E_STICK, I_M, O_A, O_EPS_B, O_EPS_F, O_F_AIR, O_F_NB, O_F_NF, O_F_TB, O_F_TF,
    O_I_DOT, O_M_BRAKEB, O_M_BRAKEF, O_M_LOAD, O_M_MOTOR, O_M_RES, O_M_ROLLB, O_M_ROLLF,
    O_M_WHEEL, O_MU_B, O_MU_F, O_N_B, O_N_F, O_OMEGA_MOT, O_P_AIR, O_P_BATT, O_P_BRAKEB,
    O_P_BRAKEF, O_P_CHAIN, O_P_CU, O_P_MAG, O_P_RES, O_P_ROLLB, O_P_ROLLF, O_P_SLIPB,
    O_P_SLIPF, O_SLIP_B, O_SLIP_F, O_T_B, O_T_F, O_V, OMEGA_B, OMEGA_F, P_BALANCE, P_C1, P_C2,
    P_C3, P_C4, P_CAIR, P_EXACT_TYRE, P_ETA, P_G, P_I12, P_J_B, P_J_F, P_J_R, P_L_B, P_L_F, P_M0, P_M_B,
    P_M_BRAKE_MAX, P_M_F, P_R, P_R_BATT, P_R_R, P_R_S, P_R_WIRE, P_ROLL_SCALE, P_V_BATT,
    P_V_EPS, P_V_WIND, P_W, T_MUROLL, V_S, X,
)
from .motor import current_rate, electromagnetic_torque, friction_torque, inductances
from .powertrain import motor_speed
from .rear_wheels import rear_wheels
from .rolling import rolling_torque
from .tyre import friction_coefficient, slip


@njit(cache=True)
def rhs(y, V, M_brake, p, tab, dy, o):
    """dy/dt at state y under supply voltage V [V] and braking torque M_brake [N*m].

    Writes the derivative into dy and every intermediate quantity into o (layout.OUTPUT_NAMES).
    """
    _rhs(y, V, M_brake, p, tab, dy, o, True)


@njit(cache=True)
def rhs_state(y, V, M_brake, p, tab, dy):
    """As rhs, without the outputs (the integrator's hot path; same arithmetic)."""
    _rhs(y, V, M_brake, p, tab, dy, dy, False)


@njit(cache=True, inline="always")
def _rhs(y, V, M_brake, p, tab, dy, o, write_o):
    v_s, omega_f, omega_b, I = y[V_S], y[OMEGA_F], y[OMEGA_B], y[I_M]
    R, g, i12 = p[P_R], p[P_G], p[P_I12]
    V = min(max(V, 0.0), p[P_V_BATT])
    M_brake = min(max(M_brake, 0.0), p[P_M_BRAKE_MAX])
    M_brakef = p[P_BALANCE] * M_brake
    M_brakeb = M_brake - M_brakef

    slip_f = slip(omega_f, v_s, R, p[P_V_EPS])
    slip_b = slip(omega_b, v_s, R, p[P_V_EPS])
    exact = p[P_EXACT_TYRE] != 0.0
    mu_f = friction_coefficient(slip_f, p[P_C1], p[P_C2], p[P_C3], p[P_C4], exact, tab)
    mu_b = friction_coefficient(slip_b, p[P_C1], p[P_C2], p[P_C3], p[P_C4], exact, tab)

    omega_motor = motor_speed(omega_b, i12)
    L_sr, L_d = inductances(I, tab)
    M_em = electromagnetic_torque(I, L_sr)
    M_res = friction_torque(omega_motor, tab)
    F_air = air_force(v_s, p[P_CAIR], p[P_V_WIND])

    at_rest = omega_f <= 0.0 and omega_b <= 0.0
    a_s, N_f, N_b = body(mu_f, mu_b, F_air, M_em, v_s, at_rest, p[P_M0], p[P_M_F], p[P_M_B],
                         p[P_L_F], p[P_L_B], p[P_W], g)
    F_nf = N_f + p[P_M_F] * g
    F_nb = N_b + p[P_M_B] * g
    M_rollf = rolling_torque(F_nf, R, tab, T_MUROLL, p[P_ROLL_SCALE])
    M_rollb = rolling_torque(F_nb, R, tab, T_MUROLL, p[P_ROLL_SCALE])

    T_f, F_nf, F_tf, eps_f = front_wheels(a_s, N_f, mu_f, omega_f, M_rollf, M_brakef,
                                          p[P_M_F], p[P_J_F], R, g)
    T_b, F_nb, F_tb, eps_b, M_load, M_wheel = rear_wheels(
        a_s, N_b, mu_b, omega_b, M_em, M_res, M_rollb, M_brakeb, p[P_M_B], p[P_J_B], p[P_J_R],
        i12, p[P_ETA], R, g)

    R_total = p[P_R_S] + p[P_R_R] + p[P_R_BATT] + p[P_R_WIRE]
    I_dot = current_rate(V, I, omega_motor, R_total, L_sr, L_d)

    # powers [W]; a wheel at rest (or a stage value just below zero) dissipates nothing
    wf = max(omega_f, 0.0)
    wb = max(omega_b, 0.0)
    P_batt = V * I
    P_cu = R_total * I * I
    P_mag = L_d * I * I_dot
    P_res = M_res * i12 * wb
    P_chain = M_load * i12 * wb - M_wheel * wb
    P_slipf = mu_f * F_nf * (omega_f * R - v_s)
    P_slipb = F_tb * (omega_b * R - v_s)
    P_rollf, P_rollb = M_rollf * wf, M_rollb * wb
    P_air = F_air * v_s
    P_brakef, P_brakeb = M_brakef * wf, M_brakeb * wb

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

    if not write_o:
        return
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
