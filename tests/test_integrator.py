"""The integrator: a step chosen per control period, never unstable, never silent."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env import CarParams, PhysicsError, simulate
from mvm_env.physics import DEFAULT_DT, N_STATE, pack, rk4_period
from mvm_env.physics import layout as L
from mvm_env.physics.audit import audit_fails
from mvm_env.physics.step_size import H_MAX

V_FULL = 50.9


def _run_isolated(code):
    """Run code in a fresh interpreter: a segfault there is a return code, not a dead pytest."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode >= 0, f"killed by signal {-r.returncode}\n{r.stderr[-2000:]}"
    return r


def test_once_a_segfault_now_a_clear_error():
    """physics_dt = 0.01 in four envs, 600 steps of [1, -1]: once SIGSEGV (a +inf state
    walked the table search past its end); now the step is refused before it is taken."""
    r = _run_isolated("""
        import gymnasium as gym, numpy as np, mvm_env
        env = gym.make_vec("mvm_env/Sprint-v3", num_envs=4, config={"physics_dt": 0.01})
        env.reset(seed=0)
        try:
            for _ in range(600):
                env.step(np.tile([1.0, -1.0], (4, 1)))
        except mvm_env.PhysicsError as e:
            print("PhysicsError:", e)
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "PhysicsError: car 0 of the vector env: the RK4 step is beyond its stability" in r.stdout


def test_a_non_finite_state_is_a_fault_not_a_read_past_the_tables():
    r = _run_isolated("""
        import numpy as np
        from mvm_env import CarParams
        from mvm_env.physics import N_STATE, pack, rk4_period, layout as L
        p, tab = pack(CarParams())
        for j, bad in ((L.V_S, np.inf), (L.I_M, np.inf), (L.OMEGA_B, np.nan), (L.X, -np.inf)):
            for n_fixed in (0, 500):
                y = np.zeros(N_STATE)
                y[j] = bad
                rk4_period(y, 50.9, 0.0, p, tab, 0.1, n_fixed)
                print(int(y[L.FAULT]))
    """)
    codes = [int(c) for c in r.stdout.split()]
    assert len(codes) == 8 and all(c != 0 for c in codes), r.stdout


@pytest.mark.parametrize("dt", [0.002, 0.005, 0.02, 0.05])
def test_large_explicit_steps_raise_instead_of_nan(dt):
    """physics_dt 0.002..0.05 once gave NaN observations and rewards for hundreds of steps."""
    env = gym.make("mvm_env/Sprint-v3", config={"physics_dt": dt})
    env.reset(seed=0)
    with pytest.raises(PhysicsError, match=r"the car: (the RK4 step is beyond its stability "
                                           r"limit .*physics_dt=None|the energy audit does "
                                           r"not close \(a step too large)"):
        for _ in range(600):
            obs, reward, term, _, _ = env.step(np.array([1.0, -1.0], np.float32))
            assert np.isfinite(obs).all() and np.isfinite(reward)
            if term:
                break


def test_a_one_second_step_cannot_win_the_sprint():
    """control_dt = physics_dt = 1 s once 'finished' in 1.2e-6 s on 3.7e6 Wh (return 2.0)."""
    env = gym.make("mvm_env/Sprint-v3", config={"physics_dt": 1.0, "control_dt": 1.0})
    env.reset(seed=0)
    with pytest.raises(PhysicsError, match="beyond its stability limit"):
        env.step(np.array([1.0, -1.0], np.float32))


def test_a_stiff_valid_car_is_integrated_correctly_or_refused_at_a_fixed_step():
    """R_s = 17.69 ohm once integrated unstably at the default step (x = 8.3 m after 5 s,
    an audit residual of 195 x E_batt). Its circuit is stiff: the chosen step follows it,
    an explicit step of 2e-4 s is refused."""
    car = CarParams().replace(R_s=17.69)
    tel = simulate(5.0, V_FULL, params=car)
    assert tel.energy_audit().residual_rel < 1e-9
    assert np.isfinite(tel.states).all() and tel.x[-1] < 0.1   # ~2.9 A: too weak to move
    with pytest.raises(PhysicsError, match="beyond its stability limit"):
        simulate(5.0, V_FULL, params=car, dt=2e-4)


def test_the_step_divides_the_period_and_grows_on_the_cruise():
    tel = simulate(30.0, lambda t: V_FULL if t < 4 else 17.3, control_dt=0.1)
    n = tel.n_steps
    assert n.dtype.kind == "i" and (n >= 1).all()
    assert n[0] >= 4 * round(0.1 / DEFAULT_DT)          # the standing start: finer than 2e-4
    assert n[-50:].max() <= round(0.1 / DEFAULT_DT) / 5  # the cruise: >= 5x coarser
    assert n.min() >= round(0.1 / H_MAX)


# a launch, then random controls every 0.1 s: a voltage, or (p = 0.15) none and a brake
_rng = np.random.default_rng(9)
_coast = _rng.random(250) < 0.15
_driven = np.arange(250) >= 30
RANDOM_V = np.where(~_driven, V_FULL, np.where(_coast, 0.0, _rng.uniform(0, V_FULL, 250)))
RANDOM_M = np.where(_driven & _coast, _rng.uniform(0.0, 200.0, 250), 0.0)


@pytest.mark.parametrize("name,kw", [
    ("launch", dict(duration=20.0, voltage=V_FULL)),
    ("cruise", dict(duration=60.0, voltage=lambda t: V_FULL if t < 4 else 17.3)),
    ("brake", dict(duration=12.5, voltage=lambda t: V_FULL if t < 10 else 0.0,
                   brake_torque=lambda t: 0.0 if t < 10 else 300.0)),
    ("track", dict(duration=60.0, voltage=lambda t: V_FULL if t < 3 else 15.0,
                   track="silesia_ring_2025")),
    ("random", dict(duration=25.0, voltage=RANDOM_V, brake_torque=RANDOM_M)),
])
def test_chosen_step_agrees_with_a_fine_fixed_step(name, kw):
    """Against RK4 at DEFAULT_DT / 4 (2e-7 m/s from Radau over these runs, the accuracy
    benchmark): the chosen step is within 1e-6 m/s and 1e-6 of the battery energy."""
    ref = simulate(dt=DEFAULT_DT / 4, control_dt=0.1, **kw)
    tel = simulate(control_dt=0.1, **kw)
    assert np.abs(tel.v - ref.v).max() < 1e-6, name
    assert abs(tel.E_batt[-1] - ref.E_batt[-1]) / ref.E_batt[-1] < 1e-6, name
    assert tel.energy_audit().residual_rel < 1e-6
    assert tel.n_steps.sum() < 0.5 * ref.n_steps.sum() / 4      # and at least 2x cheaper


def test_audit_check_sees_energy_from_nothing_and_a_falling_loss():
    p, tab = pack(CarParams())
    y0 = np.zeros(N_STATE)
    y = y0.copy()
    rk4_period(y, V_FULL, 0.0, p, tab, 0.1, 0)
    assert not audit_fails(y0, y, p, tab)
    bad = y.copy()
    bad[L.V_S] *= 1.01                    # kinetic energy the powers did not pay for
    assert audit_fails(y0, bad, p, tab)
    bad = y.copy()
    bad[L.E_CU] = -1.0                    # a loss that gives energy back (balance closed)
    bad[L.E_BATT] -= y[L.E_CU] + 1.0
    assert audit_fails(y0, bad, p, tab)


def test_a_car_too_stiff_for_any_step_is_a_fault_that_says_so():
    """CarParams refuses such a car (J_f >= 1e-3); the kernel still says what is wrong."""
    from mvm_env.simulate import fault_message
    p, tab = pack(CarParams())
    p[L.P_J_F] = 1e-9                     # front tyre mode ~ 1e10 1/s
    y = np.zeros(N_STATE)
    y[L.V_S], y[L.OMEGA_F], y[L.OMEGA_B] = 5.0, 5.0 / 0.28, 5.0 / 0.28
    rk4_period(y, 20.0, 0.0, p, tab, 0.1, 0)
    assert y[L.FAULT] == L.F_STIFF
    assert "too stiff to integrate" in fault_message(y[L.FAULT], 0.0, y)


def test_vector_env_names_the_car_of_a_physics_error():
    envs = gym.make_vec("mvm_env/Sprint-v3", num_envs=3, config={"physics_dt": 0.05})
    envs.reset(seed=0)
    with pytest.raises(PhysicsError, match=r"car 0 of the vector env: the RK4 step .* at "
                                           r"t = 0\.0000\.\.0\.1000 s"):
        envs.step(np.zeros((3, 2), np.float32))


def test_batch_and_single_kernels_agree_bitwise_with_the_chosen_step():
    from mvm_env.physics import rk4_period_batch, rk4_period_batch_parallel
    rng = np.random.default_rng(1)
    cars = [CarParams().replace(m_driver=float(m), c1=float(c))
            for m, c in zip(rng.uniform(60, 90, 5), rng.uniform(0.75, 1.0, 5))]
    P = np.array([pack(c)[0] for c in cars])
    tab = pack(cars[0])[1]
    Y1, Y2, Y3 = (np.zeros((5, N_STATE)) for _ in range(3))
    n2, n3 = np.zeros(5, np.int64), np.zeros(5, np.int64)
    for _ in range(30):
        V = rng.uniform(0, V_FULL, 5)
        M = np.where(rng.uniform(size=5) < 0.2, rng.uniform(0, 300, 5), 0.0)
        n1 = [rk4_period(Y1[j], V[j], M[j], P[j], tab, 0.1, 0) for j in range(5)]
        rk4_period_batch(Y2, V, M, P, tab, 0.1, 0, n2)
        rk4_period_batch_parallel(Y3, V, M, P, tab, 0.1, 0, n3)
        assert list(n2) == n1 and list(n3) == n1
    assert np.array_equal(Y1, Y2) and np.array_equal(Y1, Y3)


def test_eleven_laps_are_integrated_to_the_end():
    """A period whose accuracy check kept asking for more once returned un-integrated: the
    11-lap race stopped moving at t = 1664 s with no error. x(end) at the fixed 2e-4 s step:
    14644.8089185 m (benchmarks/bench_step.py's race)."""
    from mvm_env.track import get_track
    track = get_track("silesia_ring_2025")
    n = int(round((11 * track.length / 6.3 + 3.0) / 0.1))
    V = np.where(np.arange(n) * 0.1 < 3.0, V_FULL, 15.0)
    tel = simulate(n * 0.1, V, control_dt=0.1, track=track)
    assert np.all(np.diff(tel.x) > 0)
    assert tel.x[-1] == pytest.approx(14644.8089185, abs=1e-4)
    assert tel.energy_audit().residual_rel < 1e-6


def test_a_crash_on_a_coarse_explicit_step_must_close_its_audit():
    """benchmarks/fuzz.py --seed 0 --replay env-59: an explicit physics_dt of 1.3 ms on this
    car 'lifted a wheel' in the first period of a full-throttle launch, and the DNF stood on
    a state whose energy balance missed by 0.4 %. The period a race fault cuts short is now
    audited: the coarse step is an error, and the chosen step shows no lift at all."""
    car = CarParams().replace(**{"body.w": 0.48482785673577655, "tyre.R": 0.4739694798504878,
                                 "front_wheels.J_f": 0.1824017929037447})
    full = np.array([1.0, -1.0], np.float32)
    for dt in (0.001297909641301023, None):
        env = gym.make("mvm_env/Eco-v3", config={"control_dt": 0.1, "car": car,
                                                 "physics_dt": dt})
        env.reset(seed=1)
        if dt is not None:
            with pytest.raises(PhysicsError, match="the energy audit does not close"):
                env.step(full)
            continue
        for _ in range(5):
            _, _, term, _, info = env.step(full)
            assert not term, info["race"]
        cars = env.unwrapped._cars
        y = np.asarray(cars.Y[0], float)
        assert not audit_fails(np.zeros(N_STATE), y, np.asarray(cars.P[0], float), cars.tab)
