"""Inputs of the runtime env refused or accepted on purpose.

Every refusal names the config key (or "action", the car field, the file), the value and what
is allowed; what is accepted has a documented meaning (mvm_env.config, MVMRaceEnv,
CarParams.from_toml, mvm_env.track). The same cases are in benchmarks/fuzz.py INPUT_CASES.
"""

import math
import re
import warnings
from importlib.resources import files

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env import CarParams, ParameterError
from mvm_env.config import CONTROL_DT_MIN, EnvConfig
from mvm_env.env import MVMRaceEnv
from mvm_env.fleet import resolve_config
from mvm_env.params import UNITS, allowed_ranges
from mvm_env.physics.step_size import H_MIN
from mvm_env.tasks import MAX_WEIGHT
from mvm_env.track import TrackWarning, load_track
from mvm_env.vector import MVMRaceVectorEnv

SEM_HEADER = "Distance from Lap Line (m),Elevation (m),UTMX,UTMY,LongX,LatY"


# --- 1. numbers beyond a key's range: the key, not an OverflowError --------------------------

@pytest.mark.parametrize("key, value, shown", [
    ("time_limit", 1e308, "1e+308 s: must be <= 1e+06"),
    ("time_limit", 1e20, "1e+20 s: must be <= 1e+06"),
    ("time_limit", 10 ** 400, "10000000... (401 digits): must be a finite number in s"),
    ("distance", 1e300, "1e+300 m: must be <= 1e+08"),
    ("energy_budget_Wh", 1e308, "1e+308 Wh: must be <= 1e+06"),
    ("energy_budget_Wh", 1e-300, "1e-300 Wh: must be >= 1e-06"),
])
def test_numbers_beyond_a_keys_range_name_the_key(key, value, shown):
    pattern = rf"config\['{key}'\] = {re.escape(shown)}.*allowed range"
    with pytest.raises(ValueError, match=pattern):
        resolve_config({"format": "Eco", key: value})
    with pytest.raises(ValueError, match=pattern):
        gym.make("mvm_env/Eco-v3", config={key: value})


def test_reward_weights_are_bounded_so_the_reward_stays_finite():
    with pytest.raises(ValueError, match=r"reward_weights\.energy = 1e\+308: must be a finite "
                                         + re.escape(f"number in [0, {MAX_WEIGHT:g}]")):
        resolve_config({"format": "Eco", "reward_weights": {"energy": 1e308}})
    env = gym.make("mvm_env/Eco-v3", config={"reward_weights": {"energy": MAX_WEIGHT}})
    env.reset(seed=0)
    _, r, *_ = env.step(np.zeros(2, np.float32))
    assert math.isfinite(r)


def test_the_largest_time_limit_resolves():
    setup = resolve_config({"format": "TimeTrial", "time_limit": 1e6, "control_dt": 10.0})
    assert setup.task.n_limit == 100_000


# --- 2. control_dt below what the integrator can take ----------------------------------------

@pytest.mark.parametrize("value", [1e-300, 1e-7, 5e-5])
def test_a_control_dt_below_the_integrators_floor_is_refused(value):
    with pytest.raises(ValueError, match=rf"config\['control_dt'\] = {value!r} s: must be >= "
                                         r"0.0001; allowed range \[0.0001, 10\] s \(.*1e-06 s"):
        gym.make("mvm_env/Sprint-v3", config={"control_dt": value})


def test_the_control_dt_floor_steps_through_an_energy_budget():
    """A control step near the budget is cut into 100 parts of >= H_MIN: 1e-4 s is the floor."""
    assert CONTROL_DT_MIN == 1e-4 and CONTROL_DT_MIN / 100 >= H_MIN
    env = gym.make("mvm_env/EnergyBudget-v3",
                   config={"control_dt": CONTROL_DT_MIN, "energy_budget_Wh": 1e-6})
    env.reset(seed=0)
    for _ in range(3):
        obs, r, *_, info = env.step(np.array([1.0, -1.0], np.float32))
    assert np.all(np.isfinite(obs)) and info["battery_cut"]


# --- 3, 4. actions: real numbers of the right shape -------------------------------------------

BAD_ACTIONS = [
    ("ab", "a str"),
    ({"v": 1}, "a dict"),
    (np.array([0.5 + 2j, -1.0]), "complex128"),
    (np.array(["1", "-1"]), "<U2"),
    ([True, False], "bool"),
    (np.array([True, False]), "bool"),
    ([1.0, None], "NoneType"),
    ([[0.1, 0.2], [0.3]], "list"),
    ([10 ** 400, 0.0], "too large"),
]


@pytest.mark.parametrize("action, why", BAD_ACTIONS)
def test_an_action_that_is_not_real_numbers_is_refused_naming_the_action(action, why):
    env = gym.make("mvm_env/Sprint-v3")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # no ComplexWarning: refused outright
        with pytest.raises(ValueError) as e:
            env.step(action)
    msg = str(e.value)
    assert msg.startswith("action = "), msg
    assert why in msg and "shape (2,)" in msg and "[-1, 1]" in msg, msg
    obs, *_ = env.step(np.zeros(2))                 # the episode goes on
    assert np.all(np.isfinite(obs))


def test_real_actions_of_any_numeric_type_are_the_same_action():
    ref = MVMRaceEnv()
    ref.reset(seed=0)
    want = ref.step(np.array([1.0, 0.0]))[:2]
    for a in ([1, 0], (1.0, 0.0), np.array([1, 0]), np.array([1, 0], np.uint8),
              np.array([1.0, 0.0], np.float16), np.array([1.0, 0.0], np.float32),
              [np.float32(1.0), np.int64(0)], np.array([[1.0], [0.0]]),
              np.array([1.0, 0.0], dtype=object)):
        env = MVMRaceEnv()
        env.reset(seed=0)
        obs, r = env.step(a)[:2]
        assert np.array_equal(obs, want[0]) and r == want[1], a
    with pytest.raises(ValueError, match="2 components"):
        env.step(np.zeros(3))


@pytest.mark.parametrize("actions, why", [
    (np.array([[0.5 + 2j, -1.0]] * 2), "complex128"),
    (np.array([["1", "-1"]] * 2), "<U2"),
    (np.array([[True, False]] * 2), "bool"),
    ("abcd", "a str"),
    (np.zeros((3, 2)), "got shape (3, 2)"),
])
def test_a_batch_that_is_not_real_numbers_is_refused_naming_the_actions(actions, why):
    env = MVMRaceVectorEnv(2)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError) as e:
            env.step(actions)
    msg = str(e.value)
    assert msg.startswith("actions = "), msg
    assert why in msg and "shape (2, 2)" in msg and "[-1, 1]" in msg, msg
    for a in (np.zeros((2, 2), np.float32), np.zeros((2, 2), np.int64), [[0, 0], [0.0, 0.0]]):
        env.step(a)


# --- 5. numpy numbers are numbers everywhere ---------------------------------------------------

def test_numpy_scalars_in_reward_weights():
    cfg = EnvConfig.from_dict({"reward_weights": {"time": np.float32(1.0),
                                                  "dnf": np.int64(2)}})
    assert dict(cfg.reward_weights) == {"time": 1.0, "dnf": 2.0}
    assert all(type(v) is float for v in dict(cfg.reward_weights).values())
    with pytest.raises(ValueError, match=r"reward_weights\.time = np\.True_"):
        EnvConfig.from_dict({"reward_weights": {"time": np.bool_(True)}})


@pytest.mark.parametrize("convert", [np.float32, np.float64, np.int64])
def test_numpy_scalars_in_every_numeric_config_key(convert):
    base = {"control_dt": 0.1, "physics_dt": 0.05, "time_limit": 60, "distance": 100,
            "energy_budget_Wh": 20}
    want = EnvConfig.from_dict({k: float(v) for k, v in base.items()}).to_dict()
    if convert is np.int64:
        base = {k: v for k, v in base.items() if float(v).is_integer()}
        want = EnvConfig.from_dict({k: float(v) for k, v in base.items()}).to_dict()
    got = EnvConfig.from_dict({k: convert(v) for k, v in base.items()}).to_dict()
    for key in base:
        assert got[key] == pytest.approx(want[key], rel=1e-7) and type(got[key]) is float, key
    laps = EnvConfig.from_dict({"format": "SilesiaRace", "laps": np.int32(3),
                                "stop_zone": (np.float32(320.0), np.int64(370)),
                                "wind": {"speed": np.float32(2.0), "from_deg": np.int16(90)}})
    assert laps.laps == 3 and laps.stop_zone == (320.0, 370.0)


def test_numpy_scalars_in_every_car_field():
    for path in allowed_ranges():
        if path.endswith(".y"):
            continue
        unit, name = path.split(".")
        default = getattr(getattr(CarParams(), unit), name)
        for convert in (np.float64, np.float32):
            car = CarParams().replace(**{path: convert(default)})
            value = getattr(getattr(car, unit), name)
            assert type(value) is float and value == pytest.approx(default, rel=1e-6), path
    t = CarParams().motor.M_res
    car = CarParams().replace(M_res={"x": np.array(t.x, np.float32), "y": np.array(t.y)})
    assert car.motor.M_res.x == pytest.approx(t.x)
    assert CarParams().replace(freewheel=np.bool_(True)).powertrain.freewheel is True


# --- 6. a car file cut off -----------------------------------------------------------------------

def _cuts(text):
    """Cut points: every line end, and every 11th character (inside numbers, keys, tables)."""
    first = text.index("\n") + 1
    ends = [i + 1 for i, c in enumerate(text) if c == "\n" and first <= i < len(text) - 1]
    return sorted(set(ends) | set(range(first, len(text) - 1, 11)) | {len(text) - 1})


@pytest.mark.parametrize("car", [CarParams(), CarParams().replace(freewheel=True, i12=6.0)])
def test_a_written_car_file_cut_anywhere_is_refused_naming_the_file(tmp_path, car):
    text = car.to_toml_string()
    path = tmp_path / "car.toml"
    for cut in _cuts(text):
        path.write_text(text[:cut])
        with pytest.raises(ParameterError) as e:
            CarParams.from_toml(path)
        msg = str(e.value)
        assert msg.startswith(str(path)), msg
        assert "cut off" in msg or "not valid TOML" in msg, (cut, msg)
    path.write_text(text)
    assert CarParams.from_toml(path) == car


def test_the_writers_cut_messages(tmp_path):
    text = CarParams().to_toml_string()
    path = tmp_path / "car.toml"
    cut = text.index("M_brake_max = 5") + len("M_brake_max = 5")
    path.write_text(text[:cut])
    with pytest.raises(ParameterError, match=r"car.toml: does not end with a newline.*"
                                             r"last line 'M_brake_max = 5'.*cut off"):
        CarParams.from_toml(path)
    path.write_text(text[:text.index("[model]")])
    with pytest.raises(ParameterError, match=r"car.toml: ends after brakes.balance.*lacks "
                                             r"model.body and the 11 keys after it.*cut off"):
        CarParams.from_toml(path)
    path.write_text(text[:12])
    with pytest.raises(ParameterError, match=r"only the beginning of the first line"):
        CarParams.from_toml(path)


def test_hand_written_and_edited_car_files_load(tmp_path):
    path = tmp_path / "car.toml"
    path.write_text("[brakes]\nM_brake_max = 5")          # no newline: cannot be told apart
    assert CarParams.from_toml(path).brakes.M_brake_max == 5.0
    path.write_text("# my car\n[powertrain]\ni12 = 6.0\n")
    assert CarParams.from_toml(path).powertrain.i12 == 6.0
    assert CarParams.from_toml(files("mvm_env").joinpath("data", "cars", "freewheel.toml")) \
        == CarParams().replace(freewheel=True)
    text = CarParams().to_toml_string()
    lines = text.splitlines(keepends=True)
    edited = "".join(line for line in lines if not line.startswith("c3 = "))   # a key removed
    path.write_text(edited)
    assert CarParams.from_toml(path) == CarParams()
    path.write_text(text.replace("i12 = 8.0", "i12 = 6.0"))
    assert CarParams.from_toml(path).powertrain.i12 == 6.0
    body = "".join(lines[1:])                      # without the writer's line: a partial file
    path.write_text(body[:body.index("[model]")])
    assert CarParams.from_toml(path) == CarParams()


# --- 7. lookup tables need two knots -----------------------------------------------------------

TABLES = [f"{u}.{f}" for u, cls in UNITS.items() for f, d in cls.__dataclass_fields__.items()
          if d.metadata["rule"] == "table"]


@pytest.mark.parametrize("path", TABLES)
def test_a_one_knot_table_is_refused_naming_the_field(path):
    unit, name = path.split(".")
    t = getattr(getattr(CarParams(), unit), name)
    with pytest.raises(ParameterError, match=rf"{re.escape(path)}: 1 knot \(x = \[.*\], y = "
                                             r"\[.*\]\); a table needs 2 to 10000 knots"):
        CarParams().replace(**{path: {"x": [t.x[-1]], "y": [t.y[-1]]}})
    with pytest.raises(ParameterError, match=rf"{re.escape(path)}: 0 knots"):
        CarParams().replace(**{path: {"x": [], "y": []}})
    two = CarParams().replace(**{path: {"x": [t.x[0], t.x[-1]], "y": [t.y[-1], t.y[-1]]}})
    assert len(getattr(getattr(two, unit), name).x) == 2


# --- 8. a race that cannot be finished, a track that crosses itself ----------------------------

def test_a_distance_beyond_the_cars_top_speed_is_refused():
    v_top = 2000.0 * 0.25 / 8.0                      # M_res's last knot at the wheel [m/s]
    with pytest.raises(ValueError, match=r"config\['distance'\] = 5000.0 m: unreachable within "
                                         r"the time limit of 60 s.*top speed 62\.5 m/s.*"
                                         r"must be <= 3750 m"):
        resolve_config({"distance": 5000.0})
    with pytest.raises(ValueError, match=r"config\['distance'\] = 5000.0 m: unreachable"):
        gym.make_vec("mvm_env/Sprint-v3", num_envs=2, config={"distance": 5000.0})
    assert resolve_config({"distance": v_top * 60.0}).task.distance == 3750.0
    # Eco's time limit follows the distance (25 km/h): always reachable for this car
    assert resolve_config({"format": "Eco", "distance": 5e4}).task.time_limit == 7200.0
    slow = CarParams().replace(i12=50.0)            # 10 m/s
    with pytest.raises(ValueError, match=r"top speed 10 m/s"):
        resolve_config({"car": slow, "distance": 1000.0})
    # a freewheel car coasts with a tail wind up to the wind's speed
    sail = slow.replace(freewheel=True, v_wind=-20.0)
    assert resolve_config({"car": sail, "distance": 1000.0}).task.distance == 1000.0
    with pytest.raises(ValueError, match=r"top speed 20 m/s \(the tail wind"):
        resolve_config({"car": sail, "distance": 1300.0})


def _figure_eight(step=1.0):
    """A figure-eight lap (a lemniscate 200 m x 100 m), a point every `step` m of road."""
    u = np.linspace(0.3, 0.3 + 2 * np.pi, 20001)
    x, y = 100.0 * np.sin(u), 50.0 * np.sin(2 * u)
    d = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    s = np.arange(0.0, d[-1] - 0.5 * step, step)
    return s, np.interp(s, d, x), np.interp(s, d, y)


def test_a_track_that_crosses_itself_warns_where(tmp_path):
    s, east, north = _figure_eight()
    rows = [SEM_HEADER] + [f"{a:.3f},200.0,{500000 + e:.3f},{5600000 + n:.3f},18.1,50.5"
                           for a, e, n in zip(s, east, north)]
    path = tmp_path / "eight.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.warns(TrackWarning, match=r"eight.csv: the plan view crosses itself at s = "
                                          r"\d+\.\d m and s = \d+\.\d m"):
        track = load_track(path)
    assert track.closed                              # a figure-eight is a circuit (a bridge)
    with pytest.warns(TrackWarning):
        gym.make("mvm_env/SilesiaLap-v3", config={"track": str(path)})


@pytest.mark.parametrize("name", ["silesia_ring_2025", "lusail_international"])
def test_the_shipped_tracks_do_not_cross_themselves(name):
    text = files("mvm_env").joinpath("data", "tracks", f"{name}.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error", TrackWarning)
        track = load_track(text)
    assert track.closed
