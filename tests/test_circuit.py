"""Circuit formats: laps of a Track, the stop rule, the wind field, the preview, the adapters."""

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mvm_env
from mvm_env.conditions import Wind, gust_normals, gust_series, wind_components
from mvm_env.env import MVMRaceEnv, decode_obs, obs_scales
from mvm_env.fleet import resolve_config
from mvm_env.physics.layout import P_V_WIND
from mvm_env.tasks import (
    CIRCUIT_OBS_HIGH,
    CIRCUIT_OBS_LOW,
    CIRCUIT_OBS_NAMES,
    FORMATS,
    MISSED_STOP,
    OBS_HIGH,
    PREVIEW_M,
)
from mvm_env.track import Track, builtin
from mvm_env.vector import MVMRaceVectorEnv

CIRCUIT_IDS = ["mvm_env/SilesiaRace-v3", "mvm_env/SilesiaLap-v3", "mvm_env/SilesiaStop-v3"]
SILESIA = builtin("silesia_ring_2025")


def stadium(name="stadium"):
    """A flat closed 400 m oval, counter-clockwise: east straight [0, 100), a 100 m half circle,
    west straight [200, 300), a half circle back. The straights' headings are 0 and pi."""
    s = np.arange(0.0, 401.0)
    kappa = np.where(((s >= 100) & (s < 200)) | ((s >= 300) & (s < 400)), math.pi / 100, 0.0)
    return Track.from_arrays(s, np.zeros_like(s), kappa, name=name, closed=True,
                             smoothing_m=0.0)


OVAL = stadium()


def drive(env, v_set=8.0, stop=True, stop_at=5.0, seed=0, options=None, max_steps=100_000,
          record=False):
    """A speed holder (full voltage below v_set, else 0 V) that, while a stop is due, brakes
    to a full stop once a lap, stop_at m past the start of the stop zone (negative: before
    it). Returns (return, last info, infos if record, rewards)."""
    obs, info = env.reset(seed=seed, options=options)
    zone = env.unwrapped.task.course.stop_zone
    G, infos, rewards = 0.0, [info], []
    v, due, s_lap, lap, braked_lap = 0.0, zone is not None, 0.0, 1, 0
    for _ in range(max_steps):
        braking = (stop and due and lap != braked_lap and s_lap >= zone[0] + stop_at)
        if braking:
            a = np.array([-1.0, 1.0], np.float32)
        else:
            a = np.array([1.0 if v < v_set else -1.0, -1.0], np.float32)
        obs, r, term, trunc, info = env.step(a)
        G += r
        rewards.append(r)
        if record:
            infos.append(info)
        v, due, s_lap, lap = info["v"], info["stop_due"], info["s_lap"], info["lap"]
        if braking and v <= 0.01:
            braked_lap = lap
        if term or trunc:
            break
    return G, info, infos, np.array(rewards)


# --- formats ----------------------------------------------------------------------------------
def test_formats_limits_and_registration():
    race, lap, stop = (resolve_config(None, f).task for f in
                       ("SilesiaRace", "SilesiaLap", "SilesiaStop"))
    L = SILESIA.length
    assert race.course.laps == 11 and race.distance == pytest.approx(11 * L)
    assert race.time_limit == 2100.0 and race.n_limit == 21000       # the rule, exactly
    assert lap.course.laps == 1 and lap.n_limit == 1909               # 2100 / 11 = 190.909 s
    assert lap.time_limit == pytest.approx(190.9)
    assert stop.course.stop_zone == (320.0, 370.0) and race.course.stop_zone is None
    # rounded down to a whole control step, never up
    assert resolve_config({"control_dt": 0.2}, "SilesiaLap").task.time_limit == \
        pytest.approx(190.8)
    # another track: the same pace (11 Silesia laps in 2100 s)
    t = resolve_config({"track": OVAL, "laps": 3}, "SilesiaLap").task
    assert t.distance == pytest.approx(1200.0)
    assert t.time_limit == pytest.approx(math.floor(1200.0 / (11 * L / 2100) / 0.1) * 0.1)
    for env_id in CIRCUIT_IDS:
        env = gym.make("mvm_env:" + env_id)
        assert env.spec.max_episode_steps is None
        assert env.observation_space.shape == (len(CIRCUIT_OBS_NAMES),) == (32,)
        assert np.array_equal(env.observation_space.low, CIRCUIT_OBS_LOW)
        assert mvm_env.make(env_id).spec.max_episode_steps == env.unwrapped.task.n_limit + 10
    envs = gym.make_vec("mvm_env:mvm_env/SilesiaStop-v3", num_envs=2)
    assert isinstance(envs.unwrapped, MVMRaceVectorEnv)
    assert envs.reset(seed=0)[0].shape == (2, 32)
    assert envs.unwrapped.max_episode_steps == 1919
    # the straight formats keep their 13 entries
    assert gym.make("mvm_env/Eco-v3").observation_space.shape == (13,)
    assert np.array_equal(CIRCUIT_OBS_HIGH[:13], OBS_HIGH)


@pytest.mark.parametrize("env_id", CIRCUIT_IDS)
def test_checkers_are_silent(env_id, monkeypatch, capsys):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check(gym.make(env_id).unwrapped)
        sb3_check(gym.make(env_id, config={"randomize": True}), warn=True)
    assert [str(w.message) for w in caught] == []


def test_the_stop_zone_is_on_a_level_straight():
    """Why 320-370 m: the straightest, flattest 50 m of the lap (the back straight), so a car
    stopped in it neither rolls back nor needs the brake held."""
    a, b = FORMATS["SilesiaStop"].circuit.stop_zone
    i = (SILESIA.s >= a) & (SILESIA.s <= b)
    assert np.max(np.abs(SILESIA.grade[i])) < 0.003
    assert np.max(np.abs(SILESIA.kappa[i])) < 0.005              # radius > 200 m


# --- finishing, DNFs, the stop rule -----------------------------------------------------------
def test_one_lap_finishes_and_full_voltage_leaves_the_road():
    env = gym.make("mvm_env/SilesiaLap-v3")
    G, info, _, rewards = drive(env, v_set=8.0)
    race = info["race"]
    assert race["finished"] and race["dnf_reason"] is None and race["laps"] == 1
    assert race["distance"] == pytest.approx(SILESIA.length)
    assert race["time"] <= env.unwrapped.task.time_limit
    task = env.unwrapped.task
    assert G == pytest.approx(1.0 + task.finish_bonus - race["energy_Wh"] * 3600 / task.E_scale)
    # full voltage reaches 13.8 m/s in the 22 m corner at 1171 m: a_lat = 8.7 m/s^2, just
    # within dry grip (c1 = 0.9), beyond wet grip (c1 = 0.75, the bottom of its range)
    wet = gym.make("mvm_env/SilesiaLap-v3", config={"car": mvm_env.CarParams().replace(c1=0.75)})
    G, info, _, _ = drive(wet, v_set=99.0)
    assert not info["race"]["finished"] and "off track" in info["race"]["dnf_reason"]
    assert info["rewards"]["dnf"] == -1.0 and info["race"]["distance"] < SILESIA.length


def test_late_finish_is_a_dnf():
    env = MVMRaceEnv({"format": "SilesiaLap", "track": OVAL})
    G, info, _, _ = drive(env, v_set=5.0)              # 400 m at 5 m/s > 57.8 s
    assert env.task.time_limit == pytest.approx(57.8)
    race = info["race"]
    assert not race["finished"] and race["dnf_reason"] == "time limit"
    assert race["time"] == pytest.approx(57.8) and race["distance"] < 400.0
    assert info["rewards"]["dnf"] == -1.0


def test_silesia_stop_lap_with_and_without_the_stop():
    env = gym.make("mvm_env/SilesiaStop-v3")
    G, info, infos, _ = drive(env, v_set=8.0, record=True)
    race = info["race"]
    assert race["finished"] and race["stops"] == 1, race
    stopped = [i for i in infos[1:] if not i["stop_due"]][0]    # the first step without a stop due
    assert 320.0 <= stopped["s_lap"] <= 370.0 and stopped["v"] <= 0.01
    G2, info, infos, _ = drive(env, v_set=8.0, stop=False, record=True)
    race = info["race"]
    assert not race["finished"] and race["dnf_reason"] == MISSED_STOP and race["stops"] == 0
    assert 370.0 < infos[-1]["s_lap"] < 372.0 and infos[-2]["s_lap"] <= 370.0   # ends there
    assert info["rewards"]["dnf"] == -1.0
    assert G2 < G


def test_a_stop_outside_the_zone_does_not_count():
    env = MVMRaceEnv({"format": "SilesiaStop", "track": OVAL, "stop_zone": (230.0, 280.0)})
    G, info, _, _ = drive(env, v_set=8.0, stop_at=-40.0)      # stops at 190 m, before the zone
    assert info["race"]["dnf_reason"] == MISSED_STOP and info["race"]["stops"] == 0


def test_laps_count_and_a_stop_every_lap():
    env = MVMRaceEnv({"format": "SilesiaStop", "track": OVAL, "laps": 3,
                      "stop_zone": (230.0, 280.0)})
    G, info, infos, _ = drive(env, v_set=8.0, record=True)
    race = info["race"]
    assert race["finished"] and race["laps"] == 3 and race["stops"] == 3, race
    assert race["distance"] == pytest.approx(1200.0)
    laps = np.array([i["lap"] for i in infos])
    x = np.array([i["x"] for i in infos])
    assert np.array_equal(laps[:-1], np.minimum(np.floor(x[:-1] / 400.0) + 1, 3))
    assert set(laps) == {1, 2, 3} and np.all(np.diff(laps) >= 0)
    s_lap = np.array([i["s_lap"] for i in infos])
    assert np.allclose(s_lap[:-1], x[:-1] % 400.0)
    # a stop is due again on every new lap, until it is made in the zone
    due = np.array([i["stop_due"] for i in infos[1:]])
    assert np.sum(np.diff(due.astype(int)) == -1) == 3


def test_lap_time_and_energy_restart_at_the_line():
    env = MVMRaceEnv({"format": "SilesiaLap", "track": OVAL, "laps": 2})
    obs, info = env.reset(seed=0)
    prev = None
    while True:
        obs, r, term, trunc, info = env.step(np.array([1.0 if info.get("v", 0) < 8 else -1.0,
                                                       -1.0], np.float32))
        d = decode_obs(obs, env)
        if prev is not None and d["lap"] > prev["lap"]:          # the step over the line
            assert d["lap"] == 1.0
            assert 0.0 < d["t_lap"] <= 0.1 + 1e-6                # time since the line
            assert 0.0 <= d["E_lap"] < prev["E_lap"]
            assert d["s_lap"] == pytest.approx(info["x"] - 400.0, abs=1e-3)
            break
        prev = d
        assert not term


# --- observation ------------------------------------------------------------------------------
def test_preview_is_the_tracks_own_road_ahead():
    env = MVMRaceEnv({"format": "SilesiaLap"})
    obs, info = env.reset(seed=0)
    seen = 0
    for k in range(1900):
        obs, r, term, trunc, info = env.step(np.array([1.0 if info.get("v", 0) < 8 else -1.0,
                                                       -1.0], np.float32))
        if k % 97 == 0 or term:
            d = decode_obs(obs, env)
            x = info["x"]
            for dist in PREVIEW_M:
                z, grade, kappa = SILESIA.at(x + dist)
                assert d[f"grade_{dist:g}m"] == pytest.approx(grade, rel=1e-6, abs=1e-9)
                assert d[f"kappa_{dist:g}m"] == pytest.approx(kappa, rel=1e-6, abs=1e-9)
            assert d["s_lap"] == pytest.approx(x % SILESIA.length, rel=1e-6)
            assert d["x"] == pytest.approx(x, rel=1e-6)
            seen += 1
        if term:
            break
    assert seen >= 15
    assert np.any(np.abs(SILESIA.at(np.arange(0, 1300, 10.0))[2]) > 0.03)   # corners checked


def test_stop_observation():
    env = MVMRaceEnv({"format": "SilesiaStop"})
    obs, _ = env.reset(seed=0)
    d = decode_obs(obs, env)
    assert d["stop_due"] == 1.0 and d["d_stop"] == pytest.approx(320.0)
    assert obs[CIRCUIT_OBS_NAMES.index("lap")] == 0.0
    obs, _ = MVMRaceEnv({"format": "SilesiaLap"}).reset(seed=0)
    d = decode_obs(obs, {"format": "SilesiaLap"})
    assert d["stop_due"] == 0.0 and d["d_stop"] == 0.0


# --- wind -----------------------------------------------------------------------------------
def _wind_run(wind, steps=900, track=OVAL, v_set=8.0):
    env = MVMRaceEnv({"format": "SilesiaLap", "track": track, "wind": wind, "laps": 2})
    obs, info = env.reset(seed=3)
    rows = []
    x0 = 0.0
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(np.array([1.0 if info.get("v", 0) < v_set
                                                       else -1.0, -1.0], np.float32))
        assert env._cars.P[0, P_V_WIND] == info["wind_head"]     # the physics' head wind
        rows.append((x0, info["wind_head"], info["wind_cross"]))
        x0 = info["x"]
        if term:
            break
    return env, np.array(rows)


def test_pure_head_wind_on_one_straight_tail_on_the_opposite():
    U = 3.0
    env, rows = _wind_run({"speed": U, "from_deg": 90.0, "intensity": 0.0})   # from the east
    s = rows[:, 0] % 400.0
    east = (s > 5) & (s < 95)                  # heading 0: driving east, into the wind
    west = (s > 205) & (s < 295)               # heading pi
    assert east.sum() > 50 and west.sum() > 50
    assert np.allclose(rows[east, 1], U, atol=1e-12) and np.allclose(rows[east, 2], 0, atol=1e-12)
    assert np.allclose(rows[west, 1], -U, atol=1e-9) and np.allclose(rows[west, 2], 0, atol=1e-9)
    corner = (s > 120) & (s < 180)
    assert np.all(np.abs(rows[corner, 1]) < U - 0.1)           # it turns with the road
    # from the north: across the east straight, the air moving to the car's right
    env, rows = _wind_run({"speed": U, "from_deg": 0.0, "intensity": 0.0}, steps=200)
    s = rows[:, 0] % 400.0
    east = (s > 5) & (s < 95)
    assert np.allclose(rows[east, 1], 0.0, atol=1e-12)
    assert np.allclose(rows[east, 2], -U, atol=1e-12)


def test_wind_components_follow_the_silesia_heading_and_the_gusts_replay():
    wind = {"speed": 2.5, "from_deg": 250.0, "intensity": 0.3, "length_m": 27.0}
    env, rows = _wind_run(wind, steps=1000, track=SILESIA)
    w = Wind(**wind)
    seed = env._cars.gust_seeds[0]
    gusts = gust_series(w, seed, len(rows), 0.1)
    h = np.interp(rows[:, 0] % SILESIA.length, SILESIA.s, SILESIA.heading)
    head, cross = wind_components(w, h, gusts[:, 0], gusts[:, 1])
    assert np.allclose(rows[:, 1], head, atol=1e-9) and np.allclose(rows[:, 2], cross, atol=1e-9)
    steady = wind_components(w, h)[0]
    assert np.std(rows[:, 1] - steady) > 0.1                    # the gusts are there
    assert np.ptp(steady) > 3.0                                 # and change around the lap


def test_gust_noise_is_normal_and_the_ou_process_has_its_sigma_and_time_scale():
    z = np.array([gust_normals(12345.0, k) for k in range(20000)])
    assert np.all(np.abs(z.mean(axis=0)) < 0.03) and np.all(np.abs(z.std(axis=0) - 1) < 0.03)
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 0.03
    assert abs(np.corrcoef(z[:-1, 0], z[1:, 0])[0, 1]) < 0.03
    w = Wind(speed=3.0, from_deg=0.0, intensity=0.3, length_m=27.0)   # tau_u = 9 s
    g = gust_series(w, 7, 60000, 0.1)
    assert g[:, 0].std() == pytest.approx(w.sigma_u, rel=0.1)
    assert g[:, 1].std() == pytest.approx(w.sigma_v, rel=0.1)
    lag = round(w.tau_u / 0.1)
    assert np.corrcoef(g[:-lag, 0], g[lag:, 0])[0, 1] == pytest.approx(math.exp(-1), abs=0.12)


# --- conditions, seeding ----------------------------------------------------------------------
def test_conditions_reproducible_by_seed_and_within_their_ranges():
    cfg = {"format": "SilesiaLap", "randomize": True}
    a, b = MVMRaceEnv(cfg), MVMRaceEnv(cfg)
    seen = []
    for seed in range(6):
        oa, ia = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        assert np.array_equal(oa, ob) and ia["conditions"] == ib["conditions"]
        c = ia["conditions"]
        assert "v_wind" not in ia["car"]                   # the wind field replaces it
        assert 60 <= c["m_driver"] <= 90 and 0.75 <= c["c1"] <= 1.0
        assert 0.8 <= c["roll_scale"] <= 1.25
        assert 0.94 * 50.9 <= c["V_batt"] <= 1.02 * 50.9
        assert 0 <= c["wind_speed"] <= 4 and 0 <= c["wind_from_deg"] < 360
        assert 0.22 <= c["wind_intensity"] <= 0.36
        assert c["m_driver"] == a.car.body.m_driver
        for _ in range(30):
            act = np.array([1.0, -1.0], np.float32)
            ra, rb = a.step(act), b.step(act)
            assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1]
            assert ra[4]["wind_head"] == rb[4]["wind_head"]
        seen.append(c["wind_from_deg"])
    assert len(set(seen)) == 6
    _, info = MVMRaceEnv({"format": "SilesiaLap"}).reset(seed=0)
    assert info["conditions"]["wind_speed"] == 0.0 and "car" not in info     # nominal: calm
    assert info["conditions"]["c1"] == 0.9


# --- vector env and SB3 adapter ---------------------------------------------------------------
def _policy(rng, steps, n):
    a = rng.uniform(-1, 1, (steps, n, 2))
    a[..., 0] = np.where(rng.random((steps, n)) < 0.6, 1.0, a[..., 0])
    a[..., 1] = np.where(rng.random((steps, n)) < 0.9, -1.0, a[..., 1])
    return a.astype(np.float32)


VEC_CFG = {"format": "SilesiaStop", "track": OVAL, "stop_zone": (40.0, 90.0), "laps": 2,
           "randomize": True, "time_limit": 15.0}


def test_vector_env_is_n_single_envs_across_autoreset():
    n, steps = 3, 400
    actions = _policy(np.random.default_rng(5), steps, n)
    vec = MVMRaceVectorEnv(n, VEC_CFG)
    singles = [MVMRaceEnv(VEC_CFG) for _ in range(n)]
    ov, iv = vec.reset(seed=40)
    outs = [e.reset(seed=40 + j) for j, e in enumerate(singles)]
    assert np.array_equal(ov, np.stack([o for o, _ in outs]))
    for j, (_, i) in enumerate(outs):
        assert i["conditions"] == {k: v[j] for k, v in iv["conditions"].items()}
    pending = [False] * n
    ends = 0
    for a in actions:
        ov, rv, tv, trv, iv = vec.step(a)
        for j, e in enumerate(singles):
            if pending[j]:
                o, i = e.reset()
                r, t = 0.0, False
                assert i["conditions"] == {k: v[j] for k, v in iv["conditions"].items()}
            else:
                o, r, t, _, i = e.step(a[j])
                assert i["wind_head"] == iv["wind_head"][j] and i["lap"] == iv["lap"][j]
                assert i["stop_due"] == iv["stop_due"][j]
            assert np.array_equal(o, ov[j]) and r == rv[j] and t == tv[j]
            if t:
                ends += 1
                assert i["race"] == {k: v[j] for k, v in iv["race"].items()}
            pending[j] = t
    assert ends >= 6


def test_sb3_adapter_is_n_single_envs():
    from agents.rl.sb3_vec_env import MVMRaceSB3VecEnv

    n, steps = 2, 300
    actions = _policy(np.random.default_rng(6), steps, n)
    venv = MVMRaceSB3VecEnv(n, VEC_CFG)
    venv.seed(70)
    ov = venv.reset()
    singles = [MVMRaceEnv(VEC_CFG) for _ in range(n)]
    outs = [e.reset(seed=70 + j)[0] for j, e in enumerate(singles)]
    assert np.array_equal(ov, np.stack(outs))
    ends = 0
    for a in actions:
        venv.step_async(a)
        ov, rv, dv, iv = venv.step_wait()
        for j, e in enumerate(singles):
            o, r, t, _, i = e.step(a[j])
            assert np.float32(r) == rv[j] and t == dv[j]
            if t:
                ends += 1
                assert np.array_equal(o, iv[j]["terminal_observation"])
                assert i["race"] == iv[j]["race"]
                o, _ = e.reset()
            assert np.array_equal(o, ov[j])
    assert ends >= 4


# --- config errors ----------------------------------------------------------------------------
@pytest.mark.parametrize("config, message", [
    ({"format": "Sprint", "laps": 3}, r"config\['laps'\] = 3: only the circuit formats "
                                      r"\(SilesiaRace, SilesiaLap, SilesiaStop\)"),
    ({"format": "Eco", "track": "silesia_ring_2025"}, r"config\['track'\].*only the circuit"),
    ({"format": "SilesiaLap", "laps": 0}, r"config\['laps'\] = 0: must be a whole number of "
                                          r"laps in \[1, 1000\]"),
    ({"format": "SilesiaLap", "laps": 2.5}, r"config\['laps'\] = 2.5: must be a whole number"),
    ({"format": "SilesiaLap", "track": 3},
     r"config\['track'\] = 3: must be a Track, a builtin track name \(straight, "
     r"silesia_ring_2025, lusail_international\)"),
    ({"format": "SilesiaLap", "track": "nowhere/track.csv"}, r"config\['track'\] = "
                                                             r"'nowhere/track.csv'"),
    ({"format": "SilesiaLap", "track": "straight", "laps": 2}, r"config\['laps'\] = 2: track "
                                                              r"'straight' is an open road"),
    ({"format": "SilesiaStop", "stop_zone": (400, 300)}, r"config\['stop_zone'\] = \(400, 300\):"
                                                         r" must be \(start, end\)"),
    ({"format": "SilesiaStop", "stop_zone": (0, 50)}, r"0 < start < end"),
    ({"format": "SilesiaStop", "stop_zone": (1300, 1400)},
     r"config\['stop_zone'\] = \(1300.0, 1400.0\): must end before the lap line, inside "
     r"\(0, 1319\.\d+\)"),
    ({"format": "SilesiaLap", "wind": {"speed": -1, "from_deg": 0}},
     r"config\['wind'\]\['speed'\] = -1.0 m/s: must be finite and in \[0, 30\]"),
    ({"format": "SilesiaLap", "wind": {"speed": 2}}, r"config\['wind'\] = .*needs 'from_deg'"),
    ({"format": "SilesiaLap", "wind": {"sped": 2, "from_deg": 0}},
     r"unknown key 'sped'; did you mean 'speed'\?"),
    ({"format": "SilesiaLap", "wind": 3.0}, r"config\['wind'\] = 3.0: must be None"),
    ({"format": "SilesiaLap", "wind_ranges": {"speed": (5, 1)}},
     r"config\['wind_ranges'\]\['speed'\] = \(5, 1\): must be finite with low <= high"),
    ({"format": "SilesiaLap", "distance": 500.0}, r"config\['distance'\] = 500.0 m: a circuit "
                                                  r"race's distance is laps x"),
])
def test_bad_config_values_name_the_key_the_value_and_what_is_allowed(config, message):
    with pytest.raises(ValueError, match=message):
        resolve_config(config)


def test_reset_cannot_switch_between_straight_and_circuit_observations():
    env = MVMRaceEnv({"format": "SilesiaLap"})
    with pytest.raises(ValueError, match=r"13 entries, this env.s 32"):
        env.reset(options={"config": {"format": "Sprint"}})
    assert env.task.format.name == "SilesiaLap"                 # unchanged
    env.reset(options={"config": {"format": "SilesiaStop"}})    # same observation: fine
    assert env.task.course.stop_zone == (320.0, 370.0)


def test_pickle_round_trip_then_step_identically():
    env = MVMRaceEnv({"format": "SilesiaStop", "randomize": True})
    env.reset(seed=9)
    for _ in range(20):
        env.step(np.array([1.0, -1.0], np.float32))
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        a = np.array([0.3, -1.0], np.float32)
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = twin.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and i1["wind_head"] == i2["wind_head"]


def test_readout_has_lap_and_s_lap():
    env = MVMRaceEnv({"format": "SilesiaLap", "track": OVAL, "laps": 2})
    env.reset(seed=0)
    ro = env._cars.readout(0)
    assert ro["lap"] == 1 and ro["s_lap"] == 0.0
    env._cars.Y[0, 0] = 410.0
    env._cars.R[0, mvm_env.tasks.R_LAP] = 1.0
    ro = env._cars.readout(0)
    assert ro["lap"] == 2 and ro["s_lap"] == pytest.approx(10.0)
    ro = MVMRaceEnv()._cars.readout(0)
    assert ro["lap"] == 1 and ro["s_lap"] == 0.0                # straight formats: one lap


# --- the reward on laps and stops -------------------------------------------------------------
@pytest.fixture(scope="module")
def returns():
    """Controllers on 2 laps of the oval with a stop every lap: name -> (G, race, rewards)."""
    cfg = {"format": "SilesiaStop", "track": OVAL, "laps": 2, "stop_zone": (230.0, 280.0)}
    env = MVMRaceEnv(cfg)
    out = {}
    for name, kw in {"stop 8": dict(v_set=8.0), "stop 9": dict(v_set=9.0),
                     "stop 7.5": dict(v_set=7.5), "slow": dict(v_set=5.0),
                     "no stop": dict(v_set=8.0, stop=False),
                     "early stop": dict(v_set=8.0, stop_at=-60.0),
                     "still": dict(v_set=-1.0)}.items():
        G, info, _, rewards = drive(env, **kw)
        out[name] = (G, info["race"], rewards)
    return out, env.task


def test_every_finisher_beats_every_non_finisher_on_laps_and_stops(returns):
    out, task = returns
    fin = {k: v for k, v in out.items() if v[1]["finished"]}
    dnf = {k: v for k, v in out.items() if not v[1]["finished"]}
    assert set(fin) == {"stop 8", "stop 9", "stop 7.5"}
    assert {v[1]["dnf_reason"] for v in dnf.values()} == {"time limit", MISSED_STOP}
    assert min(v[0] for v in fin.values()) > max(v[0] for v in dnf.values()) + 1.0
    for G, race, _ in fin.values():              # the race's own result, exactly
        assert G == pytest.approx(1.0 + task.finish_bonus - race["energy_Wh"] * 3600
                                  / task.E_scale)
    # ranked by energy, as the race is
    order = sorted(fin, key=lambda k: fin[k][1]["energy_Wh"])
    assert order == sorted(fin, key=lambda k: -fin[k][0])


def test_ending_early_never_pays_on_laps_and_stops(returns):
    out, _ = returns
    for name, (_, race, rewards) in out.items():
        if race["finished"]:
            to_go = np.cumsum(rewards[::-1])[::-1]
            assert np.all(to_go > 0.0), name     # from every step, finishing is worth more
    G_missed = out["no stop"][0]
    assert G_missed < out["stop 8"][0] - 1.0      # skipping the stop does not pay
    assert out["no stop"][1]["distance"] < 300.0


def test_standing_still_never_pays_on_laps_and_stops(returns):
    out, _ = returns
    G, race, rewards = out["still"]
    assert race["dnf_reason"] == "time limit" and race["distance"] == 0.0
    assert G == pytest.approx(-1.0) and np.all(rewards[:-1] == 0.0)
    assert G < min(v[0] for v in out.values() if v[1]["finished"])


def test_the_observation_shows_the_clutch_and_the_free_rotor_speed():
    """Entry 31 is 1 while the rotor drives the wheels and 0 once a freewheel decoupled it;
    entry 6 is then the rotor's own speed, not i12 omega_b. The paper's car stays coupled."""
    from mvm_env import CarParams
    from mvm_env.physics.layout import FREE, OMEGA_B, OMEGA_R

    free_car = CarParams().replace(freewheel=True)
    for car, can_free in ((CarParams(), False), (free_car, True)):
        env = MVMRaceEnv({"format": "SilesiaLap", "car": car})
        obs, _ = env.reset(seed=0)
        assert obs[31] == 1.0
        for _ in range(60):                                   # 6 s at full voltage
            obs, *_ = env.step(np.array([1.0, -1.0], np.float32))
        assert obs[31] == 1.0
        seen_free = False
        for _ in range(30):                                   # coast: V = 0
            obs, *_ = env.step(np.array([-1.0, -1.0], np.float32))
            y = env._cars.Y[0]
            free = y[FREE] > 0.5
            assert obs[31] == (0.0 if free else 1.0)
            omega_m = y[OMEGA_R] if free else car.powertrain.i12 * y[OMEGA_B]
            scale = obs_scales({"format": "SilesiaLap", "car": car})[6]
            assert obs[6] == pytest.approx(omega_m / scale, rel=1e-6)
            seen_free |= free
        assert seen_free == can_free
