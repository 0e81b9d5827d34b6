"""Physics on a road: the flat identity, grade, corners, the whole-car balance, the energy audit
on the Silesia Ring, roll-back and off-track faults."""

import numpy as np
import pytest

from mvm_env import CarParams, PhysicsError, simulate
from mvm_env.track import Track, TrackWarning, builtin

V_FULL = 50.9
G = 9.81


def hill(grade, length=1000.0):
    s = np.arange(0.0, length + 1.0)
    return Track.from_arrays(s, grade * s, name=f"hill {grade}", smoothing_m=0.0)


def circle(radius, grade_amp=0.0):
    L = 2 * np.pi * radius
    s = np.linspace(0.0, L, int(L) + 1)
    z = grade_amp * L / (2 * np.pi) * np.sin(2 * np.pi * s / L)
    return Track.from_arrays(s, z, np.full(s.size, 1.0 / radius), name=f"circle {radius}",
                             closed=True, smoothing_m=0.0)


def whole_car_residuals(tel):
    """Forces along and normal to the road, and moments about a ground point, from telemetry."""
    p = tel.params
    m0, m_f, m_b = p.m0, 2 * p.front_wheels.m_f, 2 * p.rear_wheels.m_b
    m = m0 + m_f + m_b
    R, w, l_f, l_b, g = p.tyre.R, p.body.w, p.body.l_f, p.body.l_b, p.body.g
    J_f, J_b = 2 * p.front_wheels.J_f, 2 * p.rear_wheels.J_b
    J_r, i12 = p.motor.J_r, p.powertrain.i12
    g_t, g_n = g * tel.grade, g * np.sqrt(1 - tel.grade ** 2)
    a = tel.a + g_t
    force = m * tel.a - (tel.F_tb - tel.F_tf - tel.F_air - tel.F_cf - tel.F_cb - m * g_t)
    normal = tel.F_nf + tel.F_nb - m * g_n
    moment = (l_b * tel.F_nb - l_f * tel.F_nf
              - (R + w) * (m0 * a + tel.F_air) - R * (m_f + m_b) * a
              - J_f * tel.eps_f - (J_b + J_r * i12) * tel.eps_b - tel.M_rollf - tel.M_rollb
              - l_b * m_b * g_n + l_f * m_f * g_n)
    return (np.abs(force).max() / (m * g), np.abs(normal).max() / (m * g),
            np.abs(moment).max() / (m * g * (l_f + l_b)))


def pulses(t):
    """Launch, pulse-and-glide, one hard stop, relaunch: every regime in one schedule."""
    if t < 8.0:
        return V_FULL
    if 60.0 < t < 66.0:
        return 0.0
    return 40.0 if (t // 10) % 2 == 0 else 0.0


def stop_brake(t):
    return 550.0 if 60.0 < t < 66.0 else 0.0


@pytest.fixture(scope="module")
def silesia_run():
    return simulate(200.0, pulses, stop_brake, track="silesia_ring_2025", control_dt=0.1,
                    record_dt=0.02)


def test_flat_straight_is_the_flat_model_exactly():
    """kappa = 0 and constant z must give the model without a road, to the last bit."""
    V = np.r_[np.full(60, V_FULL), np.zeros(40), np.full(50, 25.0)]
    M = np.r_[np.zeros(100), np.full(20, 300.0), np.zeros(30)]
    a = simulate(15.0, V, M, control_dt=0.1)
    b = simulate(15.0, V, M, control_dt=0.1, track=Track.straight())
    flat = Track.from_arrays(np.arange(3001.0), np.full(3001, 123.4), name="level", smoothing_m=0.0)
    c = simulate(15.0, V, M, control_dt=0.1, track=flat)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.outputs, b.outputs)
    assert np.abs(c.states - a.states).max() <= 1e-12 * np.abs(a.states).max()


def test_audit_closes_on_a_hilly_cornering_circuit(silesia_run):
    tel = silesia_run
    audit = tel.energy_audit()
    assert tel.lap.max() >= 1 and np.abs(tel.grade).max() > 0.005 and tel.kappa.max() > 0.04
    # the step chosen per control period (up to 5 ms) leaves 5e-8 (1e-13 at DEFAULT_DT): the
    # kinetic energy is the state's, the losses RK4 quadratures of the powers
    assert audit.residual_rel < 2e-7, audit.table()
    for name, value in audit.losses.items():
        assert value >= -1e-9, f"{name} = {value} J"
    for name in ("P_cu", "P_rbatt", "P_res", "P_chain", "P_slipf", "P_slipb", "P_rollf",
                 "P_rollb", "P_air", "P_brakef", "P_brakeb", "P_corner"):
        assert getattr(tel, name).min() >= -1e-9, name
    assert audit.losses["cornering"] > 100.0 and audit.losses["brakes front"] > 100.0
    # the potential energy integrated from m g sin(theta) v is m g (z(x) - z(0)) of the road
    m = tel.total_mass()
    dz = builtin("silesia_ring_2025").at(tel.x[-1])[0] - builtin("silesia_ring_2025").at(0.0)[0]
    assert audit.potential == pytest.approx(m * G * dz, rel=1e-6, abs=1e-3)


def test_whole_car_balance_holds_on_the_circuit(silesia_run):
    """Launch with wheel spin, cruise, coast, full braking to rest, on grades and in corners."""
    tel = silesia_run
    assert tel.slip_b.max() > 0.5                      # the launch spins
    assert np.any((tel.t > 60.5) & (tel.v == 0.0))     # the stop reaches rest
    assert all(r <= 1e-9 for r in whole_car_residuals(tel))


def test_paper_ix_is_not_the_whole_car_balance():
    """The same check on the paper's IX fails by several per cent: the test can fail."""
    tel = simulate(8.0, V_FULL, params=CarParams.paper(), record_dt=0.01)
    assert whole_car_residuals(tel)[2] > 0.01
    assert all(r <= 1e-9 for r in whole_car_residuals(simulate(8.0, V_FULL, record_dt=0.01)))


def test_cornering_drag_and_grip_at_steady_speed():
    """On a flat circle at constant speed: mu_y = v^2 kappa / g, F_c = m g mu_y^2 / (c1 c2 c3)."""
    r = 40.0
    tel = simulate(60.0, lambda t: V_FULL if t < 3.0 else 14.0, track=circle(r), control_dt=0.1)
    p = CarParams()
    m = tel.total_mass()
    v, j = tel.v[-1], -1
    mu_y = v * v / r / G
    assert tel.mu_y[j] == pytest.approx(mu_y, rel=1e-9)
    assert tel.a_lat[j] == pytest.approx(v * v / r, rel=1e-9)
    C = p.tyre.c1 * p.tyre.c2 * p.tyre.c3
    assert tel.F_cf[j] + tel.F_cb[j] == pytest.approx(m * G * mu_y ** 2 / C, rel=1e-9)
    assert tel.F_cf[j] / tel.F_cb[j] == pytest.approx(tel.F_nf[j] / tel.F_nb[j], rel=1e-9)
    # the friction ellipse: the longitudinal curve shrinks by sqrt(1 - (mu_y / c1)^2)
    from mvm_env.physics.tyre import pacejka
    e = np.sqrt(1 - (mu_y / p.tyre.c1) ** 2)
    assert tel.mu_b[j] == pytest.approx(e * pacejka(tel.slip_b[j], 0.9, 1.4, 7.936, -10.0),
                                        rel=1e-8)


def test_leaving_the_road_in_a_corner_is_a_physics_error():
    """A 10 m corner after 100 m of straight: entered at ~10 m/s, v^2 / (g r) > c1 = 0.9."""
    s = np.arange(0.0, 301.0)
    with pytest.warns(TrackWarning, match="crosses itself"):   # 200 m round a 10 m circle
        corner = Track.from_arrays(s, np.zeros(s.size), np.where(s < 100, 0.0, 0.1),
                                   name="hairpin", smoothing_m=0.0)
    with pytest.raises(PhysicsError, match=r"off track.*mu_y = v\^2 kappa / g = \d"):
        simulate(20.0, V_FULL, track=corner)
    tel = simulate(20.0, V_FULL, track=circle(10.0))  # on the circle itself the car cannot
    assert tel.mu_y.max() < 0.9                       # out-accelerate its grip: the ellipse


@pytest.mark.parametrize("grade, brake, holds", [
    (0.01, 0.0, True),        # rolling resistance and M_res hold 1 % (about 46 N against 25 N)
    (0.025, 0.0, False),      # but not 2.5 %: the car rolls back
    (0.05, 550.0, True),      # the brakes hold 5 %
    (0.10, 40.0, False),      # 40 N*m of brake cannot hold 10 % (about 207 N against 246 N)
])
def test_a_car_at_rest_on_a_hill_is_held_or_rolls_back(grade, brake, holds):
    """Rolling back is a PhysicsError: the slip law, the chopper and the chain efficiency of
    the model are those of forward motion."""
    if holds:
        tel = simulate(3.0, 0.0, brake, track=hill(grade), record_dt=0.01)
        assert tel.x.max() == 0.0 and tel.v.max() == 0.0
        assert all(r <= 1e-9 for r in whole_car_residuals(tel))
    else:
        with pytest.raises(PhysicsError, match=r"rolls back.* at t = 0\.0.*grade = "):
            simulate(3.0, 0.0, brake, track=hill(grade))


def test_downhill_at_rest_rolls_away_unless_braked():
    free = simulate(5.0, 0.0, 0.0, track=hill(-0.03))
    assert free.v[-1] > 0.2 and free.x[-1] > 0.5           # 74 N of grade against ~48 N held
    held = simulate(5.0, 0.0, 550.0, track=hill(-0.03))
    assert held.x[-1] == 0.0
    # a launch up a 3 % hill, the brake released once the current has built up
    tel = simulate(10.0, V_FULL, lambda t: 550.0 if t < 0.2 else 0.0, track=hill(0.03))
    assert tel.x[-1] > 30.0 and tel.v.min() >= 0.0


def test_a_stop_and_relaunch_on_a_grade():
    """Up 3 %: drive, brake to a stop and stand with the brake on, then full voltage with the
    brake released in the same instant. The hill hold keeps the car still while the current
    builds, and it leaves; with the voltage off instead it rolls back."""
    def V(t):
        return 0.0 if 4.0 <= t < 8.0 else V_FULL

    def M(t):
        return 550.0 if 4.0 <= t < 8.0 else 0.0

    tel = simulate(12.0, V, M, track=hill(0.03), record_dt=0.01)
    stopped = (tel.t > 7.0) & (tel.t < 8.0)
    assert tel.v[stopped].max() == 0.0
    x_stop = tel.x[stopped][0]
    assert np.all(tel.x[stopped] == x_stop) and tel.v.min() >= 0.0
    assert tel.x[-1] > x_stop + 5.0
    with pytest.raises(PhysicsError, match="rolls back"):
        simulate(12.0, lambda t: 0.0 if t >= 4.0 else V_FULL, M, track=hill(0.03))


def test_uphill_costs_what_it_lifts():
    flat = simulate(30.0, 30.0, lambda t: 550.0 if t < 0.2 else 0.0, record_dt=0.1)
    up = simulate(30.0, 30.0, lambda t: 550.0 if t < 0.2 else 0.0, record_dt=0.1, track=hill(0.02))
    assert up.x[-1] < flat.x[-1]
    a = up.energy_audit()
    assert a.potential == pytest.approx(up.total_mass() * G * 0.02 * up.x[-1], rel=1e-9)


def test_motor_beyond_its_friction_table_is_a_physics_error():
    car = CarParams().replace(M_res={"x": [0.0, 100.0], "y": [0.3, 0.5]})
    with pytest.raises(PhysicsError,
                       match=r"beyond the last knot of motor\.M_res.*omega_motor = 10\d\.\d"):
        simulate(5.0, V_FULL, params=car)
