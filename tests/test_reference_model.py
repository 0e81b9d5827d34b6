"""Self-checks of the independent reference model (tests/reference_model.py) of physics v2.

They need nothing of the compiled kernel: balances of the whole car from the returned
quantities, the power balance, and one state computed by hand from the car's numbers.
"""

import math

import numpy as np
import pytest

from mvm_env.params import CarParams, Table
from reference_model import (
    FAULT_ROLLBACK,
    LOSS_KEYS,
    car_dict,
    kinetic_energy,
    reference_rhs,
    reference_simulate,
    whole_car_residuals,
)

CAR = car_dict(CarParams())
R = CAR["R"]
V_FULL = CAR["V_batt"]
FLAT, HILL = (0.0, 0.0), (0.03, 1.0 / 30.0)

# (name, state, V, M_brake); wheel speeds given as omega*R
FIXED = {
    "launch": (dict(x=0.0, v=0.5, omega_f=0.5 / R, omega_b=3.0 / R, I=400.0), V_FULL, 0.0),
    "cruise": (dict(x=0.0, v=7.0, omega_f=6.99 / R, omega_b=7.05 / R, I=60.0), 20.0, 0.0),
    "coast": (dict(x=0.0, v=7.0, omega_f=6.98 / R, omega_b=6.99 / R, I=0.0), 0.0, 0.0),
    "braking": (dict(x=0.0, v=10.0, omega_f=9.5 / R, omega_b=9.6 / R, I=0.0), 0.0, 550.0),
}
MODES = [("whole_car", "buck"), ("whole_car", "paper"), ("paper", "buck"), ("paper", "paper")]


def energy_residual(o, st, car):
    """P_batt - dKE/dt - P_pot - P_mag - losses, and its scale."""
    ke_rate = (car["m_tot"] * st["v"] * o["a_s"] + car["J_f"] * st["omega_f"] * o["eps_f"]
               + (car["J_b"] + car["J_r"] * car["i12"] ** 2) * st["omega_b"] * o["eps_b"])
    terms = [ke_rate, o["P_pot"], o["P_mag"]] + [o[k] for k in LOSS_KEYS]
    scale = max(abs(o["P_batt"]), *(abs(t) for t in terms), 1.0)
    return o["P_batt"] - sum(terms), scale


@pytest.mark.parametrize("road", [FLAT, HILL], ids=["flat", "hill_curve"])
@pytest.mark.parametrize("name", list(FIXED))
@pytest.mark.parametrize("balance,battery", MODES)
def test_forces_power_and_loop(name, road, balance, battery):
    st, V, M = FIXED[name]
    o = reference_rhs(st, V, M, CAR, road, balance, battery)
    assert o["fault"] == 0
    moment, force, normal, (m_scale, f_scale, n_scale) = whole_car_residuals(o, CAR)
    assert abs(force) <= 1e-12 * f_scale
    assert abs(normal) <= 1e-12 * n_scale
    res, scale = energy_residual(o, st, CAR)
    assert abs(res) <= 1e-12 * scale, (res, scale)
    # the loop is solved exactly: the body equation holds at the returned N_b
    l = CAR["l_f"] + CAR["l_b"]
    rhs = (CAR["m0"] * o["g_n"] * CAR["l_f"] + CAR["w"] * (o["T_b"] - o["T_f"]) + o["M_body"]
           - R * o["F_c"])
    assert abs(o["N_b"] * l - rhs) <= 1e-13 * abs(rhs)
    # body VII and the axles I, IV from the returned quantities
    a_g = o["a_s"] + o["g_t"]
    assert abs(o["T_b"] - o["T_f"] - CAR["m0"] * a_g - o["F_air"]) <= 1e-12 * f_scale
    assert o["F_c"] == pytest.approx(o["F_cf"] + o["F_cb"], rel=1e-13, abs=1e-15)
    if balance == "whole_car":
        # the whole-car moment about the ground point below the body CoG
        assert abs(moment) <= 1e-12 * m_scale, (moment, m_scale)
        # without the lateral forces' pitch couple it is off by R*F_c in the curve
        o0 = reference_rhs(st, V, M, CAR, road, balance, battery, corner_pitch=False)
        m0_ = whole_car_residuals(o0, CAR)
        assert abs(m0_[0] - R * o0["F_c"]) <= 1e-12 * m0_[3][0]
    else:
        # IX as printed (+ the pitch couple R*F_c in a curve):
        # -M_motor - N_f l_f + N_b l_b + (T_f - T_b) w + R F_c = 0
        ix = (-o["M_em"] - o["N_f"] * CAR["l_f"] + o["N_b"] * CAR["l_b"]
              + (o["T_f"] - o["T_b"]) * CAR["w"] + R * o["F_c"])
        assert abs(ix) <= 1e-12 * m_scale


def test_body_equation_without_pitch_couple_fails_whole_car_check_in_a_curve():
    """The spec's first body equation (no -R*F_c) violates its own whole-car check by R*F_c."""
    st, V, M = FIXED["cruise"]
    o = reference_rhs(st, V, M, CAR, HILL, corner_pitch=False)
    moment = whole_car_residuals(o, CAR)[0]
    assert R * o["F_c"] > 1.0                       # 1.7 N m at 7 m/s on a 30 m radius
    assert moment == pytest.approx(R * o["F_c"], rel=1e-9)


def test_flat_is_exactly_the_flat_model():
    for st, V, M in FIXED.values():
        a = reference_rhs(st, V, M, CAR, (0.0, 0.0))
        b = reference_rhs(st, V, M, CAR)
        assert a["g_n"] == CAR["g"] and a["g_t"] == 0.0 and a["F_c"] == 0.0
        for k in ("a_s", "N_b", "eps_f", "eps_b", "dI"):
            assert a[k] == b[k]


def test_load_transfer_paper_vs_whole_car():
    st, V, M = FIXED["launch"]
    whole = reference_rhs(st, V, M, CAR, balance="whole_car")
    paper = reference_rhs(st, V, M, CAR, balance="paper")
    assert paper["N_b"] < whole["N_b"] - 100.0       # the chain couple loads the rear
    st, V, M = FIXED["braking"]
    whole = reference_rhs(st, V, M, CAR, balance="whole_car")
    paper = reference_rhs(st, V, M, CAR, balance="paper")
    assert whole["N_f"] > paper["N_f"] + 100.0       # the calipers' reactions load the front


# --- one state by hand ---------------------------------------------------------------------
def hand_car():
    """The default car with every value the hand computation uses set explicitly."""
    grid = (10, 25, 50, 75, 104, 150, 200, 250, 300, 400, 500)
    return CarParams().replace(**{
        "motor.R_s": 0.023, "motor.R_r": 0.040, "motor.J_r": 0.02,
        "motor.L_sr": Table(grid, (1.568e-3, 1.556e-3, 1.514e-3, 1.451e-3, 1.359e-3, 1.196e-3,
                                   1.024e-3, 0.877e-3, 0.757e-3, 0.583e-3, 0.470e-3)),
        "motor.L_s": Table(grid, (0.324e-3, 0.319e-3, 0.302e-3, 0.276e-3, 0.243e-3, 0.193e-3,
                                  0.153e-3, 0.128e-3, 0.114e-3, 0.102e-3, 0.099e-3)),
        "motor.L_r": Table(grid, (0.174e-3, 0.172e-3, 0.162e-3, 0.149e-3, 0.131e-3, 0.104e-3,
                                  0.082e-3, 0.069e-3, 0.061e-3, 0.055e-3, 0.053e-3)),
        "motor.M_res": Table((0, 50, 100, 150, 200, 293.2, 400, 500, 600),
                             (0.30, 0.38, 0.49, 0.61, 0.75, 1.06, 1.49, 1.98, 2.53)),
        "battery.V_batt": 50.9, "battery.R_batt": 0.040, "battery.R_wire": 0.004,
        "powertrain.i12": 8.0, "powertrain.eta": 0.96,
        "front_wheels.m_f": 3.5, "front_wheels.J_f": 0.142,
        "rear_wheels.m_b": 5.0, "rear_wheels.J_b": 0.213,
        "body.m_car": 176.2, "body.m_driver": 75.0, "body.l_f": 0.95, "body.l_b": 0.75,
        "body.w": 0.30, "body.g": 9.81,
        "tyre.R": 0.25, "tyre.v_eps": 1.0, "tyre.roll_scale": 1.0,
        "tyre.mu_roll": Table((200, 400, 600, 800, 1000), (0.013, 0.014, 0.015, 0.016, 0.017)),
        "air.C": 0.5, "air.A": 0.9, "air.rho": 1.20, "air.v_wind": 0.0,
    })


HAND_STATE = dict(x=0.0, v=5.0, omega_f=20.0, omega_b=20.0, I=100.0)   # omega R = v: no slip


@pytest.mark.parametrize("balance,battery", MODES)
def test_hand_computed_state(balance, battery):
    car = car_dict(hand_car())
    o = reference_rhs(HAND_STATE, 30.0, 0.0, car, FLAT, balance, battery)
    # masses: axles 2 x 3.5 and 2 x 5 kg, body 176.2 + 75 - 17 = 234.2 kg
    m_f, m_b, m0, g = 7.0, 10.0, 234.2, 9.81
    l_f, l_b, w, Rw, J_b, J_r, i12, eta = 0.95, 0.75, 0.30, 0.25, 0.426, 0.02, 8.0, 0.96
    l = l_f + l_b
    # no slip -> no tangential road force; air 0.5 * 0.5 * 0.9 * 1.2 * 5^2 = 6.75 N
    F_air = 0.27 * 25.0
    a_s = -F_air / 251.2                                      # m_tot = 251.2 kg
    # motor at I = 100 A (between the 75 and 104 A knots), omega_motor = 8 * 20 = 160 rad/s
    L_sr = 1.451e-3 + (1.359e-3 - 1.451e-3) * 25.0 / 29.0
    L_d = (0.276e-3 + (0.243e-3 - 0.276e-3) * 25.0 / 29.0
           + 0.149e-3 + (0.131e-3 - 0.149e-3) * 25.0 / 29.0)
    M_em = L_sr * 100.0 ** 2
    M_res = 0.61 + (0.75 - 0.61) * 10.0 / 50.0                 # 160 rad/s
    A = M_em - M_res
    if battery == "buck":
        dI = (30.0 - (30.0 / 50.9) ** 2 * 0.040 * 100.0 - 0.067 * 100.0
              - L_sr * 160.0 * 100.0) / L_d
    else:
        dI = (30.0 - (0.040 + 0.067) * 100.0 - L_sr * 160.0 * 100.0) / L_d
    if balance == "paper":
        # IX as printed: N_b l = m0 g l_f + w (m0 a + F_air) + L_sr I^2 (linear)
        N_b = (m0 * g * l_f + w * (m0 * a_s + F_air) + M_em) / l
    else:
        # whole car: M_body = (J_b + J_r i12) eps_b + M_rollb (VI with F_tb = 0, no brake);
        # eps_b = (eta i12 A - M_rollb) / (J_b + eta J_r i12^2); rear load per wheel in the
        # 600..800 N segment of mu_roll: M_rollb = R (0.012 F_nb + 2.5e-6 F_nb^2).
        D = J_b + eta * J_r * i12 ** 2
        Jb8 = J_b + J_r * i12
        beta = 1.0 - Jb8 / D
        C0 = m0 * g * l_f + w * (m0 * a_s + F_air) + Jb8 * eta * i12 * A / D
        # (F_nb - m_b g) l = C0 + beta R (0.012 F_nb + 2.5e-6 F_nb^2): quadratic in F_nb
        a2, a1, a0 = beta * Rw * 2.5e-6, beta * Rw * 0.012 - l, C0 + m_b * g * l
        F_nb = 2.0 * a0 / (-a1 + math.sqrt(a1 * a1 - 4.0 * a2 * a0))
        N_b = F_nb - m_b * g
        assert 600.0 <= F_nb / 2 <= 800.0
    F_nf = m0 * g - N_b + m_f * g
    assert 400.0 <= F_nf / 2 <= 600.0
    M_rollf = Rw * (0.014 + (F_nf / 2 - 400.0) * 0.001 / 200.0) * F_nf
    eps_f = -M_rollf / 0.284
    assert o["fault"] == 0 and o["F_tf"] == 0.0 and o["F_tb"] == 0.0 and o["k"] == eta
    assert o["a_s"] == pytest.approx(a_s, rel=1e-9)
    assert o["N_b"] == pytest.approx(N_b, rel=1e-9)
    assert o["dI"] == pytest.approx(dI, rel=1e-9)
    assert o["eps_f"] == pytest.approx(eps_f, rel=1e-9)
    assert o["M_em"] == pytest.approx(M_em, rel=1e-12)


# --- rest, held wheels ---------------------------------------------------------------------
REST = dict(x=0.0, v=0.0, omega_f=0.0, omega_b=0.0, I=0.0)


def test_start_from_rest_holds_the_wheels():
    o = reference_rhs(REST, V_FULL, 0.0, CAR)
    assert o["fault"] == 0 and o["a_s"] == 0.0 and o["eps_f"] == 0.0 and o["eps_b"] == 0.0
    assert o["dI"] > 0.0 and o["held_f"] and o["held_b"]
    assert o["M_rollf"] == 0.0 and o["M_rollb"] == 0.0 and o["M_body"] == 0.0


def test_braked_car_holds_on_a_hill_and_rolls_back_without_brakes():
    hill = (0.05, 0.0)
    o = reference_rhs(REST, 0.0, 550.0, CAR, hill)
    assert o["fault"] == 0 and o["a_s"] == 0.0 and o["eps_f"] == 0.0 and o["eps_b"] == 0.0
    moment, force, normal, scales = whole_car_residuals(o, CAR)
    assert abs(moment) <= 1e-12 * scales[0] and abs(force) <= 1e-12 * scales[1]
    assert o["F_tb"] - o["F_tf"] == pytest.approx(CAR["m_tot"] * o["g_t"], rel=1e-12)
    assert abs(o["M_brakeb"]) <= o["M_brakeb_cap"] and abs(o["M_brakef"]) <= o["M_brakef_cap"]
    assert reference_rhs(REST, 0.0, 0.0, CAR, hill)["fault"] == FAULT_ROLLBACK


def test_downhill_at_rest_held_by_brakes_released_without():
    o = reference_rhs(REST, 0.0, 550.0, CAR, (-0.05, 0.0))
    assert o["fault"] == 0 and o["a_s"] == 0.0 and o["rest"] == -2
    o = reference_rhs(REST, 0.0, 0.0, CAR, (-0.05, 0.0))
    assert o["fault"] == 0 and o["a_s"] > 0.0


def test_random_states_balances():
    rng = np.random.default_rng(1)
    for _ in range(100):
        v = rng.uniform(0.0, 15.0)
        st = dict(x=0.0, v=v, omega_f=v * rng.uniform(0.7, 1.3) / R,
                  omega_b=v * rng.uniform(0.7, 1.3) / R, I=rng.uniform(0, 450))
        road = (rng.uniform(-0.05, 0.05), rng.uniform(0, 1 / 20))
        o = reference_rhs(st, rng.uniform(0, V_FULL), rng.uniform(0, 550), CAR, road)
        if o["fault"]:
            continue
        moment, force, normal, scales = whole_car_residuals(o, CAR)
        assert abs(moment) <= 1e-12 * scales[0] and abs(force) <= 1e-12 * scales[1]
        res, scale = energy_residual(o, st, CAR)
        assert abs(res) <= 1e-12 * scale


def test_reference_simulate_energy_audit():
    """A 2 s launch: the integrated energies close the audit."""
    r = reference_simulate(2.0, lambda t: V_FULL, car=CAR, rtol=1e-9)
    st = {k: r[k][-1] for k in ("x", "v", "omega_f", "omega_b", "I")}
    KE = kinetic_energy(st, CAR)
    losses = sum(r["E_" + k[2:]][-1] for k in LOSS_KEYS)
    res = r["E_batt"][-1] - KE - r["E_pot"][-1] - r["E_mag"][-1] - losses
    assert abs(res) <= 1e-6 * r["E_batt"][-1]
    assert r["v"][-1] > 5.0 and np.all(np.diff(r["x"]) >= 0)
