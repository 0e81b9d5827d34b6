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
    RANDOMIZE_RANGES,
    MVMRaceEnv,
    ResetNeeded,
    default_config,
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


HEADLESS = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_headless_no_warnings(env_id, monkeypatch, capsys):
    """check_env tries every render mode; "human" without a display is a text read-out."""
    from gymnasium.utils.env_checker import check_env
    for var in HEADLESS:
        monkeypatch.delenv(var, raising=False)
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []
    out = capsys.readouterr().out
    assert "\r" in out and "t 0.0" in out and "E 0.000 Wh" in out   # the "human" frames


def test_passive_checker_of_gym_make_does_not_warn():
    for env_id in IDS:
        env = gym.make(env_id)                   # wrapped in PassiveEnvChecker
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env.reset(seed=0)
            for _ in range(3):
                env.step(env.action_space.sample())
            env.step(np.zeros(2, np.float32))
        env.close()
        assert [str(w.message) for w in caught] == [], env_id


def test_vector_env_checker_if_gymnasium_has_one():
    import gymnasium.utils.env_checker as checker
    check = getattr(checker, "check_vector_env", None)
    if check is None:
        pytest.skip(f"gymnasium {gym.__version__} has no vector env checker")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check(gym.make_vec("mvm_env/Sprint-v3", num_envs=2))
    assert [str(w.message) for w in caught] == []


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
    for env_id, fmt in mvm_env.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec is specs[env_id]
        assert spec.max_episode_steps is None      # the race ends itself at its time limit
        assert spec.vector_entry_point == "mvm_env.vector:MVMRaceVectorEnv"
        n = round(FORMATS[fmt].time_limit / 0.1)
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
    env = gym.make("mvm_env:mvm_env/Sprint-v3")
    obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert obs.shape == (13,) and not term
    for mod in ("torch", "stable_baselines3"):
        assert mod not in sys.modules, mod
    print("OK", sorted(k for k in gym.registry if k.startswith("mvm_env/")))
""")

def blocker(*names) -> str:
    """Code for a subprocess that makes importing the packages `names` fail."""
    return textwrap.dedent(f"""
        class _Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {names!r}:
                    raise ImportError(f"blocked for the test: {{name}}")
                return None
        sys.meta_path.insert(0, _Block())
    """)


BLOCK_HEAVY = blocker("torch", "stable_baselines3")
BARE = ("torch", "stable_baselines3", "matplotlib", "pygame", "moviepy", "imageio")

SUBPROCESS_BARE_RENDER = textwrap.dedent("""
    import sys
    {block}
    import warnings
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    import mvm_env  # noqa: F401
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("mvm_env/Sprint-v3").unwrapped)
        env = gym.make("mvm_env/Sprint-v3", render_mode="rgb_array")   # no error at make
        env.reset(seed=0)
        try:
            env.render()
        except ImportError as e:
            print("\\nERR", e)
    assert [str(w.message) for w in caught] == [], [str(w.message) for w in caught]
    for mod in ("matplotlib", "pygame"):
        assert mod not in sys.modules, mod
    print("OK")
""")


def test_bare_install_headless_check_env_and_rgb_array_names_the_extra():
    """Without matplotlib and pygame: check_env passes silently ("human" is a text line),
    and rgb_array raises an ImportError naming the extra, at render() only."""
    env = {k: v for k, v in os.environ.items() if k not in HEADLESS}
    code = SUBPROCESS_BARE_RENDER.format(block=blocker(*BARE))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert "OK" in res.stdout and "t 0.0" in res.stdout
    assert "ERR render_mode='rgb_array' needs matplotlib" in res.stdout
    assert "pip install 'mvm-env[render]'" in res.stdout


@pytest.mark.parametrize("block", [False, True], ids=["fresh", "no-torch-no-sb3"])
def test_make_in_fresh_interpreter(block):
    code = SUBPROCESS_MAKE.format(block=BLOCK_HEAVY if block else "")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "OK" in res.stdout and "mvm_env/Eco-v3" in res.stdout


def test_blocker_really_blocks():
    code = BLOCK_HEAVY + "\nimport agents.rl.sb3_vec_env\n"
    res = subprocess.run([sys.executable, "-c", "import sys\n" + code], capture_output=True,
                         text=True, cwd=ROOT, timeout=120)
    assert res.returncode != 0 and "blocked for the test" in res.stderr
    res = subprocess.run([sys.executable, "-c", "import sys\n" + BLOCK_HEAVY + "\nimport agents"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr   # agents/__init__ stays light


def test_async_vector_env_subprocess_workers():
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("mvm_env:mvm_env/Eco-v3")] * 2)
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
    a, info_a = _run(gym.make("mvm_env/Sprint-v3", config={"randomize": True}), actions, seed=7)
    b, info_b = _run(gym.make("mvm_env/Sprint-v3", config={"randomize": True}), actions, seed=7)
    c, _ = _run(gym.make("mvm_env/Sprint-v3", config={"randomize": True}), actions, seed=8)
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
    env = gym.make("mvm_env/EnergyBudget-v3", config={"randomize": True})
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
    env = gym.make("mvm_env/TimeTrial-v3")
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
        gym.make("mvm_env/Sprint-v3").step(np.zeros(2, np.float32))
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
        gym.make("mvm_env/Sprint-v3", config={"contol_dt": 0.05})
    with pytest.raises(ValueError, match=r"config\['format'\] = 'Drag'.*Sprint, TimeTrial, "
                                         r"EnergyBudget, Eco"):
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
    env = gym.make("mvm_env/Sprint-v3", config={"car": str(path), "control_dt": 0.2})
    env.reset(seed=0)
    assert env.unwrapped.car.powertrain.i12 == 6.0
    assert env.unwrapped.task.n_limit == 300
    env.step(np.zeros(2, np.float32))
    _, info = env.reset(options={"config": {"format": "TimeTrial"}})
    assert env.unwrapped.task.format.name == "TimeTrial"
    assert env.unwrapped.config["car"] == str(path)          # other keys persist
    env = MVMRaceEnv({"car": CarParams().replace(m_driver=60.0), "distance": 100.0})
    assert env.task.distance == 100.0 and env.car.body.m_driver == 60.0


def test_physics_dt_is_chosen_per_step_or_explicit_and_divides_control_dt():
    s = MVMRaceEnv()._setup
    assert s.dt is None and s.n_fixed == 0                    # chosen per control step
    s = MVMRaceEnv({"physics_dt": 3e-4})._setup
    assert s.n_fixed == 334 and s.dt <= 3e-4 and s.n_fixed * s.dt == pytest.approx(0.1)
    assert sum(n for _, n in s.budget_parts) == 334            # the cut-out checks' parts
    assert sum(T for T, _ in s.budget_parts) == pytest.approx(0.1)
    for bad in (1e-300, 1e-9, 0.2, float("nan")):
        with pytest.raises(ValueError, match=r"config\['physics_dt'\]"):
            MVMRaceEnv({"physics_dt": bad})


def test_no_registered_time_limit_and_make_vec_fits_its_steps_to_the_config():
    """make_vec once kept the registered 1450 steps against Eco's 2880 at control_dt 0.05."""
    env = gym.make("mvm_env/Eco-v3", config={"control_dt": 0.05})
    assert env.spec.max_episode_steps is None
    vec = gym.make_vec("mvm_env/Eco-v3", num_envs=2, config={"control_dt": 0.05})
    assert vec.max_episode_steps == 2880 + 10
    env = mvm_env.make("mvm_env/Sprint-v3", config={"control_dt": 0.05})
    assert env.spec.max_episode_steps == 1210
    env = mvm_env.make("mvm_env/Eco-v3", config={"control_dt": 0.2})
    assert env.spec.max_episode_steps == 730
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)


def test_render_rgb_array_readout():
    env = gym.make("mvm_env/Sprint-v3", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0], np.float32))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.dtype == np.uint8
    env.close()
    readout = MVMRaceEnv()._cars.readout(0)
    assert {"t", "x", "v", "I", "V", "M_brake", "E_batt_Wh", "distance_goal",
            "format"} <= set(readout)


@pytest.mark.parametrize("old", ["mvm_env/Sprint-v0", "mvm_env/Sprint-v1", "mvm_env/Sprint-v2",
                                 "mvm_env/Eco-v2"])
def test_old_ids_point_to_v3(old):
    """The env changed (v1: physics v2; v2: the integrator; v3: the brake mapping):
    gymnasium names the id to use."""
    from gymnasium.error import DeprecatedEnv

    new = old.rsplit("-", 1)[0] + "-v3"
    with pytest.raises(DeprecatedEnv, match=new), pytest.warns(DeprecationWarning):
        gym.make(old)
    doc = MVMRaceEnv.__doc__
    assert "Version History" in doc and "* v1: physics v2" in doc and "* v2: the RK4" in doc
    assert "* v3: brake = max(a1, 0) · M_brake_max, so action 0 does not brake" in doc


def test_a_lifting_wheel_is_a_dnf_with_its_reason_in_the_env_and_the_vector_env():
    """The env kernels check every RK4 stage (v0 let a car with l_b = 1 mm win the Sprint)."""
    car = CarParams().replace(l_b=0.001)
    env = gym.make("mvm_env/Sprint-v3", config={"car": car})
    env.reset(seed=0)
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0], np.float32))
        if terminated:
            break
    assert terminated and not truncated
    race = info["race"]
    assert not race["finished"] and "wheel lifts off" in race["dnf_reason"]
    assert info["rewards"]["dnf"] == -1.0
    assert info["rewards"]["time"] == pytest.approx(-1.0)      # charged the whole clock
    envs = gym.make_vec("mvm_env/Sprint-v3", num_envs=3, config={"car": car})
    envs.reset(seed=0)
    _, _, term, _, info = envs.step(np.tile(np.array([1.0, -1.0], np.float32), (3, 1)))
    assert term.all() and all("wheel lifts off" in r for r in info["race"]["dnf_reason"])
    assert not info["race"]["finished"].any()
