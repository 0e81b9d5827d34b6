"""Physics core: statics and load transfer, motor nominal point, standstill, non-negativity,
energy audit (paper scenarios and random schedules) and the compiled kernels."""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from mvm_env import CarParams, simulate
from mvm_env.physics import (
    DEFAULT_DT,
    N_PARAM,
    N_STATE,
    evaluate,
    layout,
    pack,
    rk4_advance,
    rk4_advance_batch,
    rk4_advance_batch_parallel,
)

V_FULL = 50.9
LOSS_POWERS = ("P_cu", "P_rbatt", "P_res", "P_chain", "P_slipf", "P_slipb", "P_rollf", "P_rollb",
               "P_air", "P_brakef", "P_brakeb", "P_corner")
AUDIT_TOL = 1e-6   # residual / battery energy: ~1e-11 smooth, ~1e-7 over runs with a stop
# wheels that lock and stop inside RK4 steps (hard braking) put kinks into those steps: an
# integration error of the audit up to ~2e-6 at DEFAULT_DT, shrinking as dt^2.3
AUDIT_TOL_LOCKS = 1e-5


def accel_then_brake(t_acc=5.0, M_brake=550.0):
    return (lambda t: V_FULL if t < t_acc else 0.0), (lambda t: 0.0 if t < t_acc else M_brake)


@pytest.fixture(scope="module")
def accel_brake():
    V, M = accel_then_brake()
    return simulate(10.0, V, M)


@pytest.fixture(scope="module")
def accel_coast():
    return simulate(15.0, lambda t: V_FULL if t < 5.0 else 0.0)


def assert_physical(tel, where=""):
    """States stay in the model's domain and every loss is a loss."""
    assert np.all(np.isfinite(tel.states)), where
    for name in ("v", "omega_f", "omega_b", "I"):
        assert getattr(tel, name).min() >= 0.0, f"{name} < 0 {where}"
    for name in LOSS_POWERS:
        P = getattr(tel, name)
        j = int(np.argmin(P))
        assert P[j] >= -1e-9, f"{name} = {P[j]} W at t = {tel.t[j]} s {where}"


def assert_audit_closes(tel, where=""):
    audit = tel.energy_audit()
    assert audit.E_batt > 0, where
    assert audit.residual_rel < AUDIT_TOL, f"{where}\n{audit.table()}"
    for name, value in audit.losses.items():
        assert value >= -1e-9, f"loss {name} = {value} J {where}"


# --- 2. statics and load transfer -------------------------------------------------------------

def test_static_loads_at_rest():
    p = CarParams()
    m0, g, l_f, l_b = p.m0, p.body.g, p.body.l_f, p.body.l_b
    N_f, N_b = p.static_normal_loads()
    assert N_f + N_b == pytest.approx(m0 * g, rel=1e-12)
    assert N_b == pytest.approx(m0 * g * l_f / (l_f + l_b), rel=1e-12)
    # the compiled right-hand side gives the same at exact rest
    pv, tab = pack(p)
    _, o = evaluate(np.zeros(N_STATE), 0.0, 0.0, pv, tab)
    assert o[layout.O_N_F] == pytest.approx(N_f, rel=1e-12)
    assert o[layout.O_N_B] == pytest.approx(N_b, rel=1e-12)
    assert o[layout.O_F_NB] == pytest.approx(N_b + 2 * p.rear_wheels.m_b * g, rel=1e-12)
    assert o[layout.O_A] == 0.0


def test_load_transfer_accelerating_and_braking(accel_brake):
    tel = accel_brake
    N_f0, N_b0 = CarParams().static_normal_loads()
    acc = (tel.t > 0.05) & (tel.t < 4.99)
    brk = (tel.t > 5.02) & (tel.v > 1.0)
    assert acc.sum() > 100 and brk.sum() > 50
    assert np.all(tel.a[acc] > 0) and np.all(tel.a[brk] < 0)
    assert np.all(tel.N_b[acc] > N_b0) and np.all(tel.N_f[acc] < N_f0)
    assert np.all(tel.N_b[brk] < N_b0) and np.all(tel.N_f[brk] > N_f0)
    # full braking moves a lot of load: > 10 % of the body weight onto the front
    assert tel.N_f[brk].max() - N_f0 > 0.1 * CarParams().m0 * 9.81


@pytest.mark.parametrize("paper", [False, True], ids=["whole_car", "paper_IX"])
def test_body_equations_hold_at_every_sample(paper):
    """VII, VIII, IX and the wheel equations I, IV evaluated on the telemetry; IX with the
    body couple of the chosen form."""
    p = CarParams.paper() if paper else CarParams()
    tel = simulate(10.0, *accel_then_brake(), params=p)
    m0, g, l_f, l_b, w = p.m0, p.body.g, p.body.l_f, p.body.l_b, p.body.w
    m_f, m_b = 2 * p.front_wheels.m_f, 2 * p.rear_wheels.m_b
    scale = m0 * g
    assert np.allclose(tel.N_f + tel.N_b, m0 * g, rtol=0, atol=1e-9 * scale)            # VIII
    assert np.allclose(tel.T_b - tel.T_f - tel.F_air, m0 * tel.a, rtol=0, atol=1e-9 * scale)  # VII
    J_r, i12 = p.motor.J_r, p.powertrain.i12
    M_body = tel.M_motor if paper else (tel.M_wheel + J_r * i12 * tel.eps_b - tel.M_brakef
                                        - tel.M_brakeb)
    assert np.allclose(tel.M_body, M_body, rtol=0, atol=1e-9 * scale)
    N_b = ((tel.T_b - tel.T_f) * w + m0 * g * l_f + M_body) / (l_f + l_b)                 # IX
    assert np.allclose(tel.N_b, N_b, rtol=0, atol=1e-9 * scale)
    assert np.allclose(tel.T_f, m_f * tel.a + tel.F_tf, rtol=0, atol=1e-9 * scale)      # I
    assert np.allclose(tel.T_b, tel.F_tb - m_b * tel.a, rtol=0, atol=1e-9 * scale)      # IV
    assert np.allclose(tel.F_nf, tel.N_f + m_f * g, rtol=0, atol=1e-9 * scale)          # II
    assert np.allclose(tel.F_nb, tel.N_b + m_b * g, rtol=0, atol=1e-9 * scale)          # V


# --- 3. motor nominal point -------------------------------------------------------------------

def _motor_at(I, omega_motor, V, params):
    """(dI/dt, M_motor, M_res) from the compiled right-hand side at current I and rotor speed."""
    pv, tab = pack(params)
    y = np.zeros(N_STATE)
    y[layout.I_M] = I
    y[layout.OMEGA_B] = omega_motor / params.powertrain.i12
    y[layout.V_S] = y[layout.OMEGA_B] * params.tyre.R          # rolling, no slip
    y[layout.OMEGA_F] = y[layout.OMEGA_B]
    dy, o = evaluate(y, V, 0.0, pv, tab)
    return dy[layout.I_M], o[layout.O_M_MOTOR], o[layout.O_M_RES]


def test_motor_nominal_torque():
    _, M_motor, _ = _motor_at(104.0, 0.0, 0.0, CarParams())
    assert M_motor == pytest.approx(14.7, abs=0.1)
    assert M_motor == pytest.approx(CarParams().motor.L_sr(104.0) * 104.0 ** 2, rel=1e-12)


def test_motor_nominal_speed_at_48V():
    """Nameplate test: 48 V across the motor alone (R_s + R_r; battery and wire resistance set to
    zero), 104 A in steady state (dI/dt = 0 in XII) -> 2800 rpm."""
    bench = CarParams().replace(R_batt=0.0, R_wire=0.0)
    omega = brentq(lambda w: _motor_at(104.0, w, 48.0, bench)[0], 1.0, 2000.0, xtol=1e-12)
    rpm = omega * 60 / (2 * math.pi)
    assert rpm == pytest.approx(2800, rel=0.02)
    R_m = bench.motor.R_s + bench.motor.R_r                       # XII solved by hand
    assert omega == pytest.approx((48 - R_m * 104) / (bench.motor.L_sr(104.0) * 104), rel=1e-9)
    # shaft power at that point ~ 4 kW nameplate: (L_sr I^2 - M_res) omega
    _, M_motor, M_res = _motor_at(104.0, omega, 48.0, bench)
    assert M_res == pytest.approx(1.06, abs=0.01)
    assert (M_motor - M_res) * omega == pytest.approx(4000, rel=0.02)


# --- 5. standstill, never backwards -----------------------------------------------------------

@pytest.mark.parametrize("brake,params", [
    (0.0, CarParams()), (550.0, CarParams()), (100.0, CarParams()),
    (0.0, CarParams().replace(v_wind=5.0)), (300.0, CarParams().replace(v_wind=5.0)),
    (0.0, CarParams().replace(v_wind=-5.0)),     # a tail wind the held wheels resist
])
def test_standstill_stays_exactly_at_rest(brake, params):
    tel = simulate(2.0, 0.0, brake, params=params)
    assert np.all(tel.states == 0.0)
    assert np.all(tel.a == 0.0) and np.all(tel.eps_f == 0.0) and np.all(tel.eps_b == 0.0)


def test_head_wind_pushes_load_but_not_the_car():
    tel = simulate(1.0, 0.0, params=CarParams().replace(v_wind=5.0))
    assert tel.F_air[-1] == pytest.approx(0.5 * 0.5 * 0.9 * 1.2 * 25)   # the force is there
    assert tel.N_b[-1] > CarParams().static_normal_loads()[1]         # and moves load back
    assert np.all(tel.v == 0.0) and np.all(tel.x == 0.0)


def test_launch_from_exact_rest():
    tel = simulate(0.5, V_FULL, record_dt=DEFAULT_DT)
    assert tel.states[0].tolist() == [0.0] * N_STATE
    assert np.all(np.isfinite(tel.states)) and np.all(np.isfinite(tel.outputs))
    assert tel.I[1] > 0 and tel.v[-1] > 1.0
    assert_physical(tel)


def test_brake_to_a_stop_never_reverses(accel_brake):
    tel = accel_brake
    assert tel.v[tel.t <= 5.0].max() > 10.0
    # exactly back at rest: a decay towards 0 is flushed instead of lingering as a subnormal
    # float (which slows every later step ~2x)
    assert tel.v[-1] == 0.0 and tel.omega_f[-1] == 0.0 and tel.omega_b[-1] == 0.0
    assert tel.I[-1] == 0.0
    assert np.all(np.diff(tel.x) >= 0.0)
    assert np.all(np.diff(tel.v[tel.t > 5.01]) <= 0.0)     # braking only slows it
    assert_physical(tel)


def test_long_brake_from_speed_stays_stopped():
    V, M = accel_then_brake(3.0, 200.0)
    tel = simulate(12.0, V, M, control_dt=0.05)
    stop = tel.t > 10.0
    assert np.all(tel.v[stop] < 1e-6) and np.all(np.diff(tel.x[stop]) < 1e-6)
    assert_physical(tel)


# --- 6. energy audit ----------------------------------------------------------------------------

@pytest.mark.parametrize("i12", [4.0, 6.0, 8.0])
def test_energy_audit_launch(i12):
    tel = simulate(20.0, V_FULL, params=CarParams().replace(i12=i12), control_dt=0.1)
    assert_audit_closes(tel, f"i12={i12}")
    assert_physical(tel, f"i12={i12}")
    audit = tel.energy_audit()
    assert audit.kinetic == pytest.approx(tel.kinetic_energy()[-1])
    assert audit.kinetic > 0.1 * audit.E_batt         # the car really gained speed


@pytest.mark.parametrize("paper", [False, True], ids=["whole_car", "paper_IX"])
def test_energy_audit_accel_brake(paper):
    tel = simulate(10.0, *accel_then_brake(), params=CarParams.paper() if paper else None)
    assert_audit_closes(tel)
    j5 = int(np.nonzero(tel.t <= 5.0)[0][-1])
    a5, a10 = tel.energy_audit(j5), tel.energy_audit()
    during = {k: a10.losses[k] - a5.losses[k] for k in a10.losses}
    ke5 = tel.kinetic_energy()[j5]
    # the kinetic energy at 5 s went into the brakes and (locked front wheels) into tyre slip
    absorbed = sum(during[k] for k in ("brakes front", "brakes back", "tyre slip front",
                                       "tyre slip back"))
    assert 0.8 * ke5 < absorbed < ke5
    released = ke5 + (a5.magnetic - a10.magnetic) + (a10.E_batt - a5.E_batt)  # stored + battery
    assert sum(during.values()) == pytest.approx(released, rel=1e-6)
    # 330 N*m on the front axle: with the paper's IX it exceeds the front's grip and the fronts
    # lock; the calipers' reaction puts the load there that holds them (an artefact of IX)
    locked = np.any((tel.omega_f == 0.0) & (tel.v > 5.0))
    assert locked == paper


def test_energy_audit_coasting_power_flows_back_into_rotor(accel_coast):
    tel = accel_coast
    coast = tel.t > 5.05
    # with V = 0 the wheels drive the rotor against M_res: M_load < 0 through the chain
    assert np.all(tel.I[coast] < 1e-3) and tel.I[-1] == 0.0      # L/R decay ends at exactly 0
    assert np.all(tel.M_load[coast] < 0.0)
    assert np.all(tel.P_chain[coast] > 0.0)
    # chain loss with reversed flow: M_wheel = i12 M_load / eta
    eta, i12 = 0.96, 8.0
    assert np.allclose(tel.M_wheel[coast], i12 * tel.M_load[coast] / eta, rtol=1e-12)
    assert_physical(tel)
    assert_audit_closes(tel)


@st.composite
def schedules(draw):
    n = draw(st.integers(5, 30))                   # control intervals of 0.1 s
    level = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 1.0))
    V = draw(st.lists(level, min_size=n, max_size=n))
    M = draw(st.lists(st.one_of(st.just(0.0), level), min_size=n, max_size=n))
    i12 = draw(st.sampled_from([4.0, 6.0, 8.0, 11.0]))
    return np.array(V) * V_FULL, np.array(M) * 550.0, i12


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(schedules())
@example((np.array([0.0, 0.0, 0.0, 12.725, 0.0]), np.array([0.0, 0.0, 0.0, 0.0, 550.0]), 4.0))
@example((np.array([0, 0, 0, 0, 0, 0, 0, 50.9, 50.9, 0, 0, 0, 0.0]),
          np.array([0, 0, 0, 0, 0, 0, 0, 0, 550, 0, 550, 0, 550.0]), 6.0))
def test_random_schedules_physical_and_audited(sched):
    V, M, i12 = sched
    tel = simulate(0.1 * len(V), V, M, params=CarParams().replace(i12=i12), control_dt=0.1,
                   record_dt=0.01)
    where = f"i12={i12} V={V.round(1).tolist()} M={M.round(0).tolist()}"
    assert_physical(tel, where)
    audit = tel.energy_audit()
    if audit.E_batt > 1.0:
        assert audit.residual_rel < AUDIT_TOL_LOCKS, f"{where}\n{audit.table()}"
    else:                                          # nothing from the battery: nothing moves
        assert abs(audit.residual) < 1e-6 and tel.x[-1] < 1e-3, where


# --- 7. kernels -------------------------------------------------------------------------------

def _fleet():
    cars = [CarParams().replace(i12=i12, m_driver=md, v_wind=vw)
            for i12, md, vw in [(8.0, 75.0, 0.0), (4.0, 60.0, 2.0), (6.0, 90.0, -1.0),
                                (11.0, 75.0, 0.0), (8.0, 50.0, 0.0)]]
    packed = [pack(c) for c in cars]
    P = np.array([pk[0] for pk in packed])
    tab = packed[0][1]
    assert all(np.array_equal(pk[1], tab) for pk in packed)
    V = np.array([V_FULL, 30.0, 45.0, 0.0, V_FULL])
    M = np.array([0.0, 0.0, 50.0, 0.0, 200.0])
    return P, tab, V, M


@pytest.mark.parametrize("batch", [rk4_advance_batch, rk4_advance_batch_parallel])
def test_batch_kernel_bit_identical_to_single(batch):
    P, tab, V, M = _fleet()
    assert P.shape == (5, N_PARAM)
    Y = np.zeros((5, N_STATE))
    Y_single = Y.copy()
    for V_now, M_now in [(V, M), (V[::-1].copy(), M), (np.zeros(5), M[::-1].copy())]:
        batch(Y, V_now, M_now, P, tab, DEFAULT_DT, 1500)
        for j in range(5):
            rk4_advance(Y_single[j], V_now[j], M_now[j], P[j], tab, DEFAULT_DT, 1500)
        assert np.array_equal(Y, Y_single)
    assert len({Y[j, layout.X] for j in range(5)}) == 5      # the cars really differ
    assert Y[3, layout.X] > 0 and Y[0, layout.X] > 0


def test_simulate_equals_rk4_advance():
    """run_schedule (inside simulate) integrates exactly like rk4_advance."""
    p = CarParams().replace(i12=6.0)
    tel = simulate(0.3, V_FULL, 10.0, params=p, control_dt=0.1, dt=DEFAULT_DT)
    y = np.zeros(N_STATE)
    rk4_advance(y, V_FULL, 10.0, *pack(p), DEFAULT_DT, round(0.3 / DEFAULT_DT))
    assert np.array_equal(tel.states[-1], y)


_NOJIT_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    import numba
    from mvm_env import simulate
    from mvm_env.physics import rk4_advance
    assert numba.config.DISABLE_JIT and not hasattr(rk4_advance, "py_func"), type(rk4_advance)
    V = lambda t: 50.9 if t < 0.03 else 20.0
    M = lambda t: 0.0 if t < 0.04 else 300.0
    tel = simulate(0.05, V, M, control_dt=0.01, record_dt=0.001)
    np.save(sys.argv[1], np.hstack([tel.states, tel.outputs]))
""")


def test_compiled_equals_plain_python(tmp_path):
    out = tmp_path / "nojit.npy"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", _NOJIT_SCRIPT, str(out)], env=env,
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    plain = np.load(out)
    assert hasattr(rk4_advance, "py_func")               # this process runs compiled code
    tel = simulate(0.05, lambda t: V_FULL if t < 0.03 else 20.0,
                   lambda t: 0.0 if t < 0.04 else 300.0, control_dt=0.01, record_dt=0.001)
    compiled = np.hstack([tel.states, tel.outputs])
    assert plain.shape == compiled.shape == (51, N_STATE + len(layout.OUTPUT_NAMES))
    assert np.allclose(compiled, plain, rtol=1e-12, atol=1e-12)
    assert compiled[-1, layout.V_S] > 0.1                # the run did something
