"""MVMRaceEnv: API checkers, registration, config, seeding, pickling, bad input."""

import os
import pickle
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mvm_env
from mvm_env import CarParams
from mvm_env.env import (
    OBS_NAMES,
    RANDOMIZE_RANGES,
    MVMRaceEnv,
    ResetNeeded,
    decode_obs,
    default_config,
    obs_scales,
)
from mvm_env.tasks import FORMATS, WH

IDS = list(mvm_env.ENV_IDS)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(env, actions, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out += [obs, r, term, trunc]
        if term or trunc:
            break
    return out, info


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_no_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # rendering is checked by the render module's tests ("human" needs a display)
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_no_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env
    env = gym.make(env_id, config={"randomize": True})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_registration_is_idempotent_and_complete():
    specs = {i: gym.spec(i) for i in IDS}
    mvm_env.register_envs()
    for env_id, (fmt, steps) in mvm_env.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec is specs[env_id]
        assert spec.max_episode_steps == steps
        assert spec.vector_entry_point == "mvm_env.vector:MVMRaceVectorEnv"
        t = FORMATS[fmt].time_limit
        n = round(t / 0.1)
        assert n < steps <= n + 20          # a little above the race limit
        env = gym.make(env_id)
        assert env.unwrapped.task.format.name == fmt
        assert env.unwrapped.task.n_limit == n


def test_formats_numbers():
    s, tt, eb, eco = (FORMATS[k] for k in ("Sprint", "TimeTrial", "EnergyBudget", "Eco"))
    assert (s.distance, s.time_limit, s.energy_budget_Wh) == (200.0, 60.0, None)
    assert (tt.distance, tt.time_limit) == (None, 60.0)
    assert (eb.distance, eb.time_limit, eb.energy_budget_Wh) == (None, 120.0, 20.0)
    assert eco.distance == 1000.0 and eco.time_limit == pytest.approx(144.0)
    assert eco.min_avg_speed * 3.6 == pytest.approx(25.0)
    # the budget binds for full voltage: 120 s at full voltage would need far more than 20 Wh
    env = MVMRaceEnv({"format": "TimeTrial"})
    env.reset(seed=0)
    for _ in range(300):
        *_, info = env.step(np.array([1.0, -1.0], np.float32))
    assert info["E_batt"] / WH > 1.5 * eb.energy_budget_Wh


SUBPROCESS_MAKE = textwrap.dedent("""
    import sys
    {block}
    import gymnasium as gym
    env = gym.make("mvm_env:mvm_env/Sprint-v1")
    obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert obs.shape == (13,) and not term
    for mod in ("torch", "stable_baselines3"):
        assert mod not in sys.modules, mod
    print("OK", sorted(k for k in gym.registry if k.startswith("mvm_env/")))
""")

BLOCK_HEAVY = textwrap.dedent("""
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("torch", "stable_baselines3"):
                raise ImportError(f"blocked for the test: {name}")
            return None
    sys.meta_path.insert(0, _Block())
""")


@pytest.mark.parametrize("block", [False, True], ids=["fresh", "no-torch-no-sb3"])
def test_make_in_fresh_interpreter(block):
    code = SUBPROCESS_MAKE.format(block=BLOCK_HEAVY if block else "")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "OK" in res.stdout and "mvm_env/Eco-v1" in res.stdout


def test_blocker_really_blocks():
    code = BLOCK_HEAVY + "\nimport agents.sb3_vec_env\n"
    res = subprocess.run([sys.executable, "-c", "import sys\n" + code], capture_output=True,
                         text=True, cwd=ROOT, timeout=120)
    assert res.returncode != 0 and "blocked for the test" in res.stderr
    res = subprocess.run([sys.executable, "-c", "import sys\n" + BLOCK_HEAVY + "\nimport agents"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr   # agents/__init__ stays light


def test_async_vector_env_subprocess_workers():
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("mvm_env:mvm_env/Eco-v1")] * 2)
    try:
        obs, _ = envs.reset(seed=[3, 4])
        assert obs.shape == (2, 13)
        obs, r, term, trunc, info = envs.step(np.array([[1.0, -1.0], [0.0, -1.0]], np.float32))
        assert np.all(np.isfinite(obs)) and obs[0, 5] > obs[1, 5] > 0  # more voltage, more current
        assert info["V"][0] == pytest.approx(CarParams().battery.V_batt)
    finally:
        envs.close()


def test_same_seed_same_trajectory_and_different_seed_differs():
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1.2, 1.2, (150, 2)).astype(np.float32)
    a, info_a = _run(gym.make("mvm_env/Sprint-v1", config={"randomize": True}), actions, seed=7)
    b, info_b = _run(gym.make("mvm_env/Sprint-v1", config={"randomize": True}), actions, seed=7)
    c, _ = _run(gym.make("mvm_env/Sprint-v1", config={"randomize": True}), actions, seed=8)
    assert len(a) == len(b)
    for u, v in zip(a, b):
        assert np.array_equal(u, v)
    assert not np.array_equal(a[-4], c[-4])
    assert info_a == info_b


def test_randomization_draws_within_ranges_and_applies():
    env = MVMRaceEnv({"format": "Eco", "randomize": True})
    seen = []
    for s in range(6):
        _, info = env.reset(seed=s)
        car = info["car"]
        for name, (lo, hi) in RANDOMIZE_RANGES.items():
            assert lo <= car[name] <= hi
        assert env.car.body.m_driver == car["m_driver"]
        assert env.car.battery.V_batt == pytest.approx(car["V_batt_factor"] * 50.9)
        seen.append(car["m_driver"])
        *_, info = env.step(np.array([1.0, -1.0], np.float32))
        assert info["V"] == pytest.approx(env.car.battery.V_batt)   # full scale = this EMF
    assert len(set(seen)) == 6
    _, info = MVMRaceEnv({"format": "Eco"}).reset(seed=0)
    assert "car" not in info                                           # off by default
    env = MVMRaceEnv({"randomize": True, "randomize_ranges": {"c1": None, "v_wind": (2, 2)}})
    _, info = env.reset(seed=1)
    assert "c1" not in info["car"] and env.car.tyre.c1 == 0.9 and env.car.air.v_wind == 2.0


def test_pickle_round_trip_then_step_identically():
    env = gym.make("mvm_env/EnergyBudget-v1", config={"randomize": True})
    env.reset(seed=3)
    a = np.array([0.3, -0.9], np.float32)
    for _ in range(20):
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = clone.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and i1 == i2
    raw = MVMRaceEnv()
    raw2 = pickle.loads(pickle.dumps(raw))       # before reset, too
    raw2.reset(seed=0)
    raw2.step(a)


@pytest.mark.parametrize("bad, idx, name", [((np.nan, 0.0), 0, "voltage"),
                                            ((0.0, np.inf), 1, "brake"),
                                            ((-np.inf, np.nan), 0, "voltage")])
def test_nan_or_inf_action_raises_naming_component(bad, idx, name):
    env = gym.make("mvm_env/TimeTrial-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"action\[{idx}\] \({name}\)"):
        env.step(np.array(bad, np.float32))


def test_out_of_range_actions_are_clipped():
    e1, e2 = MVMRaceEnv(), MVMRaceEnv()
    e1.reset(seed=0)
    e2.reset(seed=0)
    o1, r1, *_, i1 = e1.step(np.array([7.0, -3.0], np.float32))
    o2, r2, *_, i2 = e2.step([1.0, -1.0])
    assert np.array_equal(o1, o2) and r1 == r2
    assert i1["V"] == 50.9 and i1["M_brake"] == 0.0
    *_, i = e1.step((-5.0, 5.0))
    assert i["V"] == 0.0 and i["M_brake"] == CarParams().brakes.M_brake_max
    with pytest.raises(ValueError, match="2 components"):
        e1.step(np.zeros(3))


def test_step_before_reset_and_after_end_errors():
    raw = MVMRaceEnv()
    with pytest.raises(RuntimeError, match="reset"):
        raw.step(np.zeros(2, np.float32))
    with pytest.raises(ResetNeeded):
        raw.step(np.zeros(2, np.float32))
    with pytest.raises(gym.error.ResetNeeded):
        gym.make("mvm_env/Sprint-v1").step(np.zeros(2, np.float32))
    raw = MVMRaceEnv({"format": "Sprint", "time_limit": 0.5})
    raw.reset(seed=0)
    term = False
    while not term:
        _, _, term, _, info = raw.step(np.zeros(2, np.float32))
    assert info["race"]["finished"] is False
    with pytest.raises(RuntimeError, match="reset"):
        raw.step(np.zeros(2, np.float32))


def test_config_validation():
    cfg = default_config()
    cfg["control_dt"] = 99.0
    assert default_config()["control_dt"] == 0.1             # a fresh dict every call
    with pytest.raises(ValueError, match=r"unknown key 'contol_dt'.*did you mean 'control_dt'"
                                         r".*valid: format, control_dt"):
        gym.make("mvm_env/Sprint-v1", config={"contol_dt": 0.05})
    with pytest.raises(ValueError, match=r"format = 'Drag'.*Sprint, TimeTrial, EnergyBudget, Eco"):
        MVMRaceEnv({"format": "Drag"})
    with pytest.raises(ValueError, match=r"control_dt.*-0.1"):
        MVMRaceEnv({"control_dt": -0.1})
    with pytest.raises(ValueError, match=r"reward_weights: unknown key 'speed'"):
        MVMRaceEnv({"reward_weights": {"speed": 1.0}})
    with pytest.raises(ValueError, match=r"reward_weights.time = -1"):
        MVMRaceEnv({"reward_weights": {"time": -1}})
    with pytest.raises(ValueError, match=r"randomize_ranges.*unknown key 'mass'"):
        MVMRaceEnv({"randomize": True, "randomize_ranges": {"mass": (1, 2)}})
    with pytest.raises(ValueError, match=r"randomize_ranges.*'c1'.*low <= high"):
        MVMRaceEnv({"randomize": True, "randomize_ranges": {"c1": (1.0, 0.5)}})
    with pytest.raises(ValueError, match=r"whole number .* of control steps"):
        MVMRaceEnv({"time_limit": 10.05})
    with pytest.raises(ValueError, match=r"config\['car'\]"):
        MVMRaceEnv({"car": 3})
    with pytest.raises(mvm_env.ParameterError, match="not found"):
        MVMRaceEnv({"car": "/nonexistent/car.toml"})
    with pytest.raises(ValueError, match=r"unknown key 'cfg'"):
        MVMRaceEnv().reset(options={"cfg": {}})


def test_config_overrides_car_file_and_reset_options(tmp_path):
    path = tmp_path / "car.toml"
    CarParams().replace(i12=6.0).to_toml(path)
    env = gym.make("mvm_env/Sprint-v1", config={"car": str(path), "control_dt": 0.2})
    env.reset(seed=0)
    assert env.unwrapped.car.powertrain.i12 == 6.0
    assert env.unwrapped.task.n_limit == 300
    env.step(np.zeros(2, np.float32))
    _, info = env.reset(options={"config": {"format": "TimeTrial"}})
    assert env.unwrapped.task.format.name == "TimeTrial"
    assert env.unwrapped.config["car"] == str(path)          # other keys persist
    env = MVMRaceEnv({"car": CarParams().replace(m_driver=60.0), "distance": 100.0})
    assert env.task.distance == 100.0 and env.car.body.m_driver == 60.0


def test_physics_dt_from_default_and_divides_control_dt(monkeypatch):
    from mvm_env.physics import integrate
    env = MVMRaceEnv()
    assert env._setup.dt == pytest.approx(integrate.DEFAULT_DT)
    assert env._setup.n_sub * env._setup.dt == pytest.approx(0.1)
    monkeypatch.setattr(integrate, "DEFAULT_DT", 3e-4)        # read at construction time
    s = MVMRaceEnv()._setup
    assert s.n_sub == 334 and s.dt <= 3e-4 and s.n_sub * s.dt == pytest.approx(0.1)


def test_max_episode_steps_never_preempts_race_and_guards_config():
    env = gym.make("mvm_env/Sprint-v1", config={"control_dt": 0.05})
    with pytest.warns(UserWarning, match=r"1200 control steps.*max_episode_steps = 610.*"
                                         r"max_episode_steps=1210"):
        env.reset(seed=0)
    env = mvm_env.make("mvm_env/Sprint-v1", config={"control_dt": 0.05})
    assert env.spec.max_episode_steps == 1210
    env = mvm_env.make("mvm_env/Eco-v1", config={"control_dt": 0.2})
    assert env.spec.max_episode_steps == 730
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)
    env = gym.make("mvm_env/Eco-v1")
    env.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, info = env.step(np.array([-1.0, -1.0], np.float32))   # idle
        n += 1
        if term or trunc:
            break
    assert term and not trunc and n == 1440 and info["race"]["finished"] is False
    assert info["t"] == pytest.approx(144.0) and info["rewards"]["dnf"] == -1.0


def test_observation_decoding_and_info():
    env = gym.make("mvm_env/Eco-v1")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and np.all(obs[[0, 1, 3, 5, 6, 9]] == 0)
    assert obs[2] == 1.0 and obs[4] == 1.0                          # all distance, all time left
    for _ in range(80):
        obs, r, term, trunc, info = env.step(np.array([0.5, -1.0], np.float32))
    d = decode_obs(obs, env)
    assert list(d) == list(OBS_NAMES)
    assert d["v"] == pytest.approx(info["v"], rel=1e-6)
    assert d["x"] == pytest.approx(info["x"], rel=1e-6)
    assert d["x_remaining"] == pytest.approx(1000.0 - info["x"], rel=1e-5)
    assert d["t"] == pytest.approx(8.0) and d["t_remaining"] == pytest.approx(136.0)
    assert d["E_used"] == pytest.approx(info["E_batt"], rel=1e-6) and d["E_remaining"] == 0.0
    assert d["a_voltage"] == 0.5 and d["a_brake"] == -1.0
    assert 0 < d["I"] < 400 and 0 < d["omega_motor"] < 600 and -1 <= d["slip_b"] <= 1
    scales = obs_scales({"format": "Eco"})
    assert np.allclose(decode_obs(obs, {"format": "Eco"})["I"], obs[5] * scales[5])
    assert set(info) >= {"V", "M_brake", "rewards", "t", "x", "v", "E_batt"}
    assert set(info["rewards"]) == {"progress", "time", "energy", "finish", "dnf"}
    assert sum(info["rewards"].values()) == pytest.approx(r)
    batch = decode_obs(np.stack([obs, obs]), env)
    assert batch["v"].shape == (2,)


def test_energy_budget_cuts_the_supply():
    env = gym.make("mvm_env/EnergyBudget-v1")
    obs, _ = env.reset(seed=0)
    assert obs[10] == 1.0
    cut_at = None
    while True:
        obs, r, term, trunc, info = env.step(np.array([1.0, -1.0], np.float32))
        if info["battery_cut"] and cut_at is None:
            cut_at = info["t"]
        if cut_at is not None:
            assert info["V"] == 0.0
        if term or trunc:
            break
    assert 15.0 < cut_at < 40.0 and info["t"] == pytest.approx(120.0)
    race = info["race"]
    assert race["finished"] and 20.0 <= race["energy_Wh"] < 20.01   # cut within a few ms
    assert obs[10] == 0.0 and race["distance"] == pytest.approx(info["x"])


def test_render_rgb_array_readout():
    env = gym.make("mvm_env/Sprint-v1", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0], np.float32))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.dtype == np.uint8
    env.close()
    readout = MVMRaceEnv()._cars.readout(0)
    assert {"t", "x", "v", "I", "V", "M_brake", "E_batt_Wh", "distance_goal",
            "format"} <= set(readout)


def test_mvm_env_make_fits_the_time_limit_to_the_config_without_a_warning():
    import warnings

    import gymnasium as gym

    import mvm_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = mvm_env.make("mvm_env/Sprint-v1", config={"control_dt": 0.01})
        env.reset(seed=0)
    assert env.spec.max_episode_steps == 6010
    plain = gym.make("mvm_env/Sprint-v1", config={"control_dt": 0.01})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plain.reset(seed=0)
    assert any("TimeLimit truncates the race" in str(w.message) for w in caught)


def test_v0_ids_point_to_v1():
    """The physics changed (v2): the old ids are gone, and gymnasium says which id to use."""
    from gymnasium.error import DeprecatedEnv

    with pytest.raises(DeprecatedEnv, match="Sprint-v1"), pytest.warns(DeprecationWarning):
        gym.make("mvm_env/Sprint-v0")
    assert "Version History" in MVMRaceEnv.__doc__ and "* v1: physics v2" in MVMRaceEnv.__doc__


def test_a_lifting_wheel_is_a_physics_error_in_the_env_and_names_the_car():
    """The env kernels check every RK4 stage (v0 let a car with l_b = 1 mm win the Sprint)."""
    from mvm_env import PhysicsError

    car = CarParams().replace(l_b=0.001)
    env = gym.make("mvm_env/Sprint-v1", config={"car": car})
    env.reset(seed=0)
    with pytest.raises(PhysicsError, match=r"the car: a wheel lifts off .*F_n"):
        for _ in range(50):
            env.step(np.array([1.0, -1.0], dtype=np.float32))
    envs = gym.make_vec("mvm_env/Sprint-v1", num_envs=3, config={"car": car})
    envs.reset(seed=0)
    with pytest.raises(PhysicsError, match=r"car 0 of the vector env: a wheel lifts off"):
        for _ in range(50):
            envs.step(np.tile(np.array([1.0, -1.0], dtype=np.float32), (3, 1)))
