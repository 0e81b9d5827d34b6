"""Hand-computed values of every structural unit at fixed states.

Each expected value is arithmetic written out here from the equations and the default car's
numbers, not a call into the code under test: a wrong but self-consistent model (a dropped
eta, a tail-wind sign, the buck factor, a body couple) fails here even where the energy audit
still closes.
"""

import math

import numpy as np
import pytest

from mvm_env import CarParams
from mvm_env.physics import N_STATE, evaluate, layout as L, pack
from mvm_env.physics.air import air_force
from mvm_env.physics.body import body_couple, rear_shaft_load
from mvm_env.physics.chopper import battery_resistance
from mvm_env.physics.front_wheels import front_axle_force, front_wheels
from mvm_env.physics.motor import current_rate, electromagnetic_torque
from mvm_env.physics.powertrain import chain_factor, motor_speed
from mvm_env.physics.rear_wheels import rear_axle_force, rear_wheels
from mvm_env.physics.road import road_at
from mvm_env.physics.rolling import rolling_torque
from mvm_env.physics.tyre import pacejka, slip

REL = 1e-12


def test_air_head_and_tail_wind():
    half_CArho = 0.5 * 0.5 * 0.9 * 1.2                           # 0.27 kg/m
    assert air_force(5.0, half_CArho, 0.0) == pytest.approx(0.27 * 25.0, rel=REL)
    assert air_force(5.0, half_CArho, 3.0) == pytest.approx(0.27 * 64.0, rel=REL)   # head wind
    assert air_force(5.0, half_CArho, -3.0) == pytest.approx(0.27 * 4.0, rel=REL)   # tail wind
    assert air_force(2.0, half_CArho, -3.0) == pytest.approx(-0.27 * 1.0, rel=REL)  # pushed


def test_slip_and_pacejka():
    assert slip(30.0, 7.0, 0.25, 1.0) == pytest.approx((7.5 - 7.0) / 7.5, rel=REL)   # driving
    assert slip(26.0, 7.0, 0.25, 1.0) == pytest.approx((6.5 - 7.0) / 7.0, rel=REL)   # braking
    assert slip(0.0, 0.0, 0.25, 1.0) == 0.0
    assert slip(2.0, 0.0, 0.25, 1.0) == pytest.approx(0.5 / 1.0, rel=REL)            # v_eps floor
    b = 7.936 * 0.1
    mu = 0.9 * math.sin(1.4 * math.atan(b + 10.0 * (b - math.atan(b))))
    assert pacejka(0.1, 0.9, 1.4, 7.936, -10.0) == pytest.approx(mu, rel=REL)
    assert pacejka(-0.1, 0.9, 1.4, 7.936, -10.0) == pytest.approx(-mu, rel=REL)


def test_motor_torque_and_circuit():
    assert electromagnetic_torque(104.0, 1.359e-3) == pytest.approx(1.359e-3 * 104.0 ** 2, rel=REL)
    # XII: L_d dI/dt = V - R I - L_sr omega I
    dI = current_rate(30.0, 100.0, 200.0, 0.107, 1.2e-3, 0.3e-3)
    assert dI == pytest.approx((30.0 - 10.7 - 24.0) / 0.3e-3, rel=REL)
    assert current_rate(0.0, 0.0, 200.0, 0.107, 1.2e-3, 0.3e-3) == 0.0     # no regeneration


def test_buck_chopper_battery_resistance():
    assert battery_resistance(25.45, 50.9, 0.04, True) == pytest.approx(0.25 * 0.04, rel=REL)
    assert battery_resistance(50.9, 50.9, 0.04, True) == pytest.approx(0.04, rel=REL)
    assert battery_resistance(25.45, 50.9, 0.04, False) == 0.04


def test_chain_transfer_keeps_eta():
    """XI: M_wheel = eta i12 M_load driving, i12 M_load / eta coasting."""
    assert chain_factor(1.0, 0.96) == 0.96 and chain_factor(-1.0, 0.96) == 1.0 / 0.96
    assert motor_speed(20.0, 8.0) == 160.0
    # a driving state: the rear axle with the rotor, by hand
    M_em, M_res, M_roll, M_brake, F_tb, J_b, J_r, i12, eta, R = (
        50.0, 0.8, 4.0, 0.0, 300.0, 0.426, 0.02, 8.0, 0.96, 0.25)
    A, B = M_em - M_res, M_roll + M_brake + F_tb * R
    eps = (eta * i12 * A - B) / (J_b + eta * J_r * i12 ** 2)
    M_load = A - J_r * i12 * eps
    got = rear_wheels(F_tb, 20.0, M_em, M_res, M_roll, M_brake, J_b, J_r, i12, eta, R)
    assert got[0] == pytest.approx(eps, rel=REL)
    assert got[1] == pytest.approx(M_load, rel=REL)
    assert got[2] == pytest.approx(eta * i12 * M_load, rel=REL)
    # VI holds with the returned torques
    assert J_b * got[0] == pytest.approx(-got[3] - got[4] - F_tb * R + got[2], rel=1e-12)


def test_held_wheels_report_the_torques_that_act():
    # a locked front wheel, sliding: the tyre's torque 150 N*m is taken by the 330 N*m brake
    eps, roll, brake = front_wheels(600.0, 0.0, 4.0, 330.0, 0.284, 0.25)
    assert (eps, roll, brake) == (0.0, 0.0, 150.0)
    # a turning wheel feels the full rolling and brake torques
    eps, roll, brake = front_wheels(600.0, 10.0, 4.0, 100.0, 0.284, 0.25)
    assert eps == pytest.approx((-4.0 + 150.0 - 100.0) / 0.284, rel=REL) and brake == 100.0
    assert front_axle_force(2.0, 0.3, 100.0, 5.0, 7.0) == pytest.approx(7.0 * 2.3 + 105.0, rel=REL)
    assert rear_axle_force(2.0, 0.3, 300.0, 5.0, 10.0) == pytest.approx(295.0 - 10.0 * 2.3, rel=REL)


def test_rolling_torque_uses_the_per_wheel_table():
    p, tab = pack(CarParams())
    # axle load 1200 N -> 600 N per wheel -> mu_roll 0.015
    assert rolling_torque(1200.0, 0.25, tab, L.T_MUROLL, 1.0) == pytest.approx(
        0.25 * 0.015 * 1200.0, rel=REL)
    assert rolling_torque(1000.0, 0.25, tab, L.T_MUROLL, 1.2) == pytest.approx(
        0.25 * 1.2 * 0.0145 * 1000.0, rel=REL)


def test_body_couple_and_rear_shaft_load():
    # whole car: M_wheel + J_r i12 eps_b - M_brake; paper: L_sr I^2
    assert body_couple(False, 20.0, 150.0, 0.02, 8.0, 10.0, 30.0, 20.0) == pytest.approx(
        150.0 + 1.6 - 50.0, rel=REL)
    assert body_couple(True, 20.0, 150.0, 0.02, 8.0, 10.0, 30.0, 20.0) == 20.0
    m0, g, l_f, l_b, w, R = 234.2, 9.81, 0.95, 0.75, 0.30, 0.25
    N_b = (m0 * g * l_f + w * (m0 * 1.5 + 10.0) + 100.0 - R * 6.0) / (l_f + l_b)
    assert rear_shaft_load(1.5, g, 0.0, 10.0, 100.0, 6.0, R, m0, l_f, l_b, w) == pytest.approx(
        N_b, rel=REL)


class _Road:
    def __init__(self, grade, kappa, closed=False):
        self.grade, self.kappa = np.array(grade, float), np.array(kappa, float)
        self.ds, self.length = 10.0, 10.0 * (len(self.grade) - 1)
        self.closed, self.flat = closed, False


def test_road_lookup_interpolates_and_wraps():
    p, tab = pack(CarParams(), track=_Road([0.0, 0.02, -0.01], [0.0, 0.1, 0.05], closed=True))
    assert road_at(5.0, p, tab) == pytest.approx((0.01, 0.05), rel=REL)
    assert road_at(15.0, p, tab) == pytest.approx((0.005, 0.075), rel=REL)
    assert road_at(25.0, p, tab) == pytest.approx((0.01, 0.05), rel=REL)   # wraps at 20 m
    p0, tab0 = pack(CarParams())
    assert road_at(123.0, p0, tab0) == (0.0, 0.0)


def _state(v, omega_f, omega_b, I, x=0.0):
    y = np.zeros(N_STATE)
    y[L.X], y[L.V_S], y[L.OMEGA_F], y[L.OMEGA_B], y[L.I_M] = x, v, omega_f, omega_b, I
    return y


def test_whole_right_hand_side_at_a_rolling_state_by_hand():
    """v = omega R (no slip, so no tyre force); then a_s, N_b and dI/dt follow by hand."""
    car = CarParams()
    p, tab = pack(car, exact_tyre=True)
    v, I, V = 6.0, 100.0, 30.0
    dy, o = evaluate(_state(v, v / 0.25, v / 0.25, I), V, 0.0, p, tab)
    m0, mf, mb = 234.2, 7.0, 10.0
    m, g = m0 + mf + mb, 9.81
    F_air = 0.27 * v * v
    assert o[L.O_A] == pytest.approx(-F_air / m, rel=1e-12)           # zero slip: no traction
    omega_m = 8.0 * v / 0.25
    L_sr = float(np.interp(I, car.motor.L_sr.x, car.motor.L_sr.y))
    L_d = float(np.interp(I, car.motor.L_s.x, car.motor.L_s.y) + np.interp(I, car.motor.L_r.x,
                                                                            car.motor.L_r.y))
    R_circuit = 0.023 + 0.040 + 0.004 + (V / 50.9) ** 2 * 0.040      # buck: d^2 R_batt
    assert dy[L.I_M] == pytest.approx((V - R_circuit * I - L_sr * omega_m * I) / L_d, rel=1e-12)
    assert dy[L.E_RBATT] == pytest.approx((V / 50.9) ** 2 * 0.040 * I * I, rel=1e-12)
    assert dy[L.E_BATT] == pytest.approx(V * I, rel=1e-12)
    # rear axle: eps_b from VI/X/XI with F_tb = 0; then the body couple and N_b by hand
    M_em, M_res = L_sr * I * I, float(np.interp(omega_m, car.motor.M_res.x, car.motor.M_res.y))
    J_b, J_r = 0.426, 0.02
    F_nb = o[L.O_F_NB]
    M_rollb = 0.25 * float(np.interp(F_nb / 2, (200, 400, 600, 800, 1000),
                                     (0.013, 0.014, 0.015, 0.016, 0.017))) * F_nb
    eps_b = (0.96 * 8 * (M_em - M_res) - M_rollb) / (J_b + 0.96 * J_r * 64)
    assert o[L.O_EPS_B] == pytest.approx(eps_b, rel=1e-12)
    M_wheel = 0.96 * 8 * (M_em - M_res - J_r * 8 * eps_b)
    M_body = M_wheel + J_r * 8 * eps_b
    N_b = (m0 * g * 0.95 + 0.30 * (m0 * o[L.O_A] + F_air) + M_body) / 1.70
    assert o[L.O_N_B] == pytest.approx(N_b, rel=1e-12)
    assert o[L.O_F_NB] == pytest.approx(N_b + mb * g, rel=1e-12)
    # the paper's IX puts only L_sr I^2 on the body
    pp, tabp = pack(CarParams.paper(), exact_tyre=True)
    _, op = evaluate(_state(v, v / 0.25, v / 0.25, I), V, 0.0, pp, tabp)
    assert op[L.O_N_B] == pytest.approx((m0 * g * 0.95 + 0.30 * (m0 * op[L.O_A] + F_air) + M_em)
                                        / 1.70, rel=1e-12)


def test_grade_and_corner_at_a_fixed_state_by_hand():
    car = CarParams()
    p, tab = pack(car, exact_tyre=True, track=_Road([0.03, 0.03], [1 / 30, 1 / 30]))
    v = 6.0
    _, o = evaluate(_state(v, v / 0.25, v / 0.25, 0.0, x=5.0), 0.0, 0.0, p, tab)
    g_n = 9.81 * math.sqrt(1 - 0.03 ** 2)
    mu_y = v * v / 30 / g_n
    assert o[L.O_MU_Y] == pytest.approx(mu_y, rel=1e-12)
    assert o[L.O_F_CF] + o[L.O_F_CB] == pytest.approx(251.2 * g_n * mu_y ** 2 / (0.9 * 1.4 * 7.936),
                                                      rel=1e-12)
    assert o[L.O_F_NF] + o[L.O_F_NB] == pytest.approx(251.2 * g_n, rel=1e-12)
    F = (o[L.O_F_TB] - o[L.O_F_TF] - 0.27 * v * v - o[L.O_F_CF] - o[L.O_F_CB]
         - 251.2 * 9.81 * 0.03)
    assert o[L.O_A] == pytest.approx(F / 251.2, rel=1e-12)
    assert o[L.O_P_POT] == pytest.approx(251.2 * 9.81 * 0.03 * v, rel=1e-12)
