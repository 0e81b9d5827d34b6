"""Index layout shared by the compiled kernels: state vector, parameter vector, tables, outputs.

Module-level integers are compile-time constants for numba. ``pack(CarParams)`` turns a car
into the flat float64 parameter vector ``p`` and the table array ``tab`` the kernels take.
"""

import numpy as np

# --- state vector y -----------------------------------------------------------------------
X, V_S, OMEGA_F, OMEGA_B, I_M = 0, 1, 2, 3, 4            # x [m], v_s [m/s], omega [rad/s], I [A]
E_BATT, E_CU, E_MAG, E_RES, E_CHAIN = 5, 6, 7, 8, 9      # energies [J], integrated with the state
E_SLIPF, E_SLIPB, E_ROLLF, E_ROLLB, E_AIR = 10, 11, 12, 13, 14
E_BRAKEF, E_BRAKEB, E_STICK = 15, 16, 17
E_RBATT, E_CORNER, E_POT = 18, 19, 20                   # battery ohmic, cornering drag, m g dz
FAULT = 21                                               # 0, or the first fault code (below)
N_STATE = 22
STATE_NAMES = ("x", "v", "omega_f", "omega_b", "I", "E_batt", "E_cu", "E_mag", "E_res", "E_chain",
               "E_slipf", "E_slipb", "E_rollf", "E_rollb", "E_air", "E_brakef", "E_brakeb", "E_stick",
               "E_rbatt", "E_corner", "E_pot", "fault")

# --- fault codes: the kernels stop a car at its first fault; Python raises PhysicsError -----
F_LIFT, F_OFF_TRACK, F_ROLLBACK, F_TABLE, F_NONFINITE = 1, 2, 3, 4, 5
F_STEP, F_AUDIT, F_STIFF = 6, 7, 8                       # the integrator's own checks
FAULT_NAMES = {F_LIFT: "a wheel lifts off (F_nf or F_nb < 0)",
               F_OFF_TRACK: "off track: the corner asks more lateral grip than the tyres have",
               F_ROLLBACK: "the car rolls back: brakes, rolling resistance and motor cannot hold it",
               F_TABLE: "omega_motor beyond the last knot of motor.M_res",
               F_NONFINITE: "non-finite state (a step too large, or a parameter out of range)",
               F_STEP: "the RK4 step is beyond its stability limit at this state (physics_dt too "
                       "large: use the step chosen per period, physics_dt=None)",
               F_AUDIT: "the energy audit does not close (a step too large for this state, or a "
                        "parameter out of range)",
               F_STIFF: "the car is too stiff to integrate (it needs an RK4 step below 1e-6 s: a "
                        "parameter out of range?)"}
#: faults a driver can cause with a valid car (the race formats end them as a DNF)
RACE_FAULTS = (F_LIFT, F_OFF_TRACK, F_ROLLBACK)

# --- parameter vector p (axle values: the paper's units are the wheel pairs) ---------------
(P_R_S, P_R_R, P_R_BATT, P_R_WIRE, P_V_BATT, P_J_R, P_I12, P_ETA, P_M_F, P_J_F, P_M_B, P_J_B,
 P_M0, P_L_F, P_L_B, P_W, P_G, P_R, P_C1, P_C2, P_C3, P_C4, P_V_EPS, P_ROLL_SCALE, P_CAIR,
 P_V_WIND, P_BALANCE, P_M_BRAKE_MAX, P_EXACT_TYRE,
 P_BODY_PAPER, P_BUCK, P_OMEGA_MAX,                      # model forms; M_res table end [rad/s]
 P_ROAD_N, P_ROAD_DS, P_ROAD_LAP, P_ROAD_CLOSED) = range(36)   # road grid: knots, [m], [m], 0/1
N_PARAM = 36

# --- tables: tab[k, 0] = x, tab[k, 1] = y (tab[k, 2] = second y) -------------------------
T_IND, T_MRES, T_MUROLL = 0, 1, 2   # (I; L_sr, L_s + L_r), (omega_motor; M_res), (F_n; mu_roll)
T_TYRE = 3                          # Pacejka shape: values (row 0) and slopes (row 1), uniform
T_ROAD = 4                          # road on a uniform s grid: grade (row 0), |kappa| (row 1)
N_TABLE = 5
TYRE_KNOTS = 2049                   # on |slip| in [0, 1]

# --- outputs o (one evaluation of the right-hand side) ------------------------------------
OUTPUT_NAMES = (
    "a", "eps_f", "eps_b", "omega_motor", "M_motor", "M_res", "M_load", "M_wheel", "V", "I_dot",
    "F_tf", "F_tb", "F_nf", "F_nb", "T_f", "T_b", "N_f", "N_b", "M_rollf", "M_rollb", "F_air",
    "slip_f", "slip_b", "mu_f", "mu_b", "M_brakef", "M_brakeb", "P_batt",
    "P_cu", "P_mag", "P_res", "P_chain", "P_slipf", "P_slipb", "P_rollf", "P_rollb", "P_air",
    "P_brakef", "P_brakeb",
    "grade", "kappa", "a_lat", "mu_y", "F_cf", "F_cb", "M_body", "P_rbatt", "P_corner", "P_pot",
)
(O_A, O_EPS_F, O_EPS_B, O_OMEGA_MOT, O_M_MOTOR, O_M_RES, O_M_LOAD, O_M_WHEEL, O_V, O_I_DOT,
 O_F_TF, O_F_TB, O_F_NF, O_F_NB, O_T_F, O_T_B, O_N_F, O_N_B, O_M_ROLLF, O_M_ROLLB, O_F_AIR,
 O_SLIP_F, O_SLIP_B, O_MU_F, O_MU_B, O_M_BRAKEF, O_M_BRAKEB, O_P_BATT,
 O_P_CU, O_P_MAG, O_P_RES, O_P_CHAIN, O_P_SLIPF, O_P_SLIPB, O_P_ROLLF, O_P_ROLLB, O_P_AIR,
 O_P_BRAKEF, O_P_BRAKEB,
 O_GRADE, O_KAPPA, O_A_LAT, O_MU_Y, O_F_CF, O_F_CB, O_M_BODY, O_P_RBATT, O_P_CORNER,
 O_P_POT) = range(len(OUTPUT_NAMES))
N_OUT = len(OUTPUT_NAMES)


def _union_tables(*tables):
    """The tables resampled on the union of their x grids (exact for piecewise-linear ones)."""
    x = np.unique(np.concatenate([np.asarray(t.x, float) for t in tables]))
    return x, [np.interp(x, t.x, t.y) for t in tables]


def pack(params, exact_tyre=False, track=None):
    """(p, tab) float64 arrays for the kernels from a ``CarParams`` (and a ``Track``).

    One ``tab`` serves a whole batch of cars: rows of ``P`` may differ in every scalar except
    the Pacejka shape c2, c3, c4, which the tyre table is built from (c1 scales it per car),
    and the road. ``exact_tyre=True`` makes the kernels evaluate the Pacejka formula instead
    of the table. Without a track, or on a flat one, the kernels skip the road entirely.
    """
    from .tyre import shape_table

    m, bt, pt, fw, rw, b, t, a, br = (params.motor, params.battery, params.powertrain,
                                      params.front_wheels, params.rear_wheels, params.body,
                                      params.tyre, params.air, params.brakes)
    p = np.zeros(N_PARAM)
    p[P_R_S], p[P_R_R], p[P_R_BATT], p[P_R_WIRE] = m.R_s, m.R_r, bt.R_batt, bt.R_wire
    p[P_V_BATT], p[P_J_R], p[P_I12], p[P_ETA] = bt.V_batt, m.J_r, pt.i12, pt.eta
    p[P_M_F], p[P_J_F] = 2 * fw.m_f, 2 * fw.J_f
    p[P_M_B], p[P_J_B] = 2 * rw.m_b, 2 * rw.J_b
    p[P_M0], p[P_L_F], p[P_L_B], p[P_W], p[P_G] = params.m0, b.l_f, b.l_b, b.w, b.g
    p[P_R], p[P_C1], p[P_C2], p[P_C3], p[P_C4] = t.R, t.c1, t.c2, t.c3, t.c4
    p[P_V_EPS], p[P_ROLL_SCALE] = t.v_eps, t.roll_scale
    p[P_CAIR], p[P_V_WIND] = 0.5 * a.C * a.A * a.rho, a.v_wind
    p[P_BALANCE], p[P_M_BRAKE_MAX] = br.balance, br.M_brake_max
    p[P_EXACT_TYRE] = 1.0 if exact_tyre else 0.0
    p[P_BODY_PAPER] = 1.0 if params.model.body == "paper" else 0.0
    p[P_BUCK] = 1.0 if params.model.battery == "buck" else 0.0
    p[P_OMEGA_MAX] = m.M_res.x[-1]
    road = None if track is None or track.flat else (np.asarray(track.grade, float),
                                                     np.abs(np.asarray(track.kappa, float)))
    if road is not None:
        p[P_ROAD_N], p[P_ROAD_DS], p[P_ROAD_LAP] = len(road[0]), track.ds, track.length
        p[P_ROAD_CLOSED] = 1.0 if track.closed else 0.0
    x_I, (L_sr, L_s, L_r) = _union_tables(m.L_sr, m.L_s, m.L_r)
    lin = ((x_I, L_sr, L_s + L_r), (m.M_res.x, m.M_res.y, None), (t.mu_roll.x, t.mu_roll.y, None))
    n = max(TYRE_KNOTS, 0 if road is None else len(road[0]), *(len(x) for x, _, _ in lin)) + 1
    tab = np.zeros((N_TABLE, 3, n))
    for k, (x, y, y2) in enumerate(lin):
        k_n = len(x)
        tab[k, 0, :k_n], tab[k, 0, k_n:] = x, np.inf     # +inf padding ends every scan
        tab[k, 1, :k_n], tab[k, 1, k_n:] = y, y[-1]
        if y2 is not None:
            tab[k, 2, :k_n], tab[k, 2, k_n:] = y2, y2[-1]
    tab[T_TYRE, 0, :TYRE_KNOTS], tab[T_TYRE, 1, :TYRE_KNOTS] = shape_table(t.c2, t.c3, t.c4)
    if road is not None:
        tab[T_ROAD, 0, :len(road[0])], tab[T_ROAD, 1, :len(road[0])] = road
    return p, tab
