"""MVMRaceVectorEnv and the SB3 adapter: equivalence with single envs, autoreset, soak."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env.env import MVMRaceEnv
from mvm_env.tasks import OBS_HIGH, OBS_LOW
from mvm_env.vector import MVMRaceVectorEnv


def _policy(rng, n, steps):
    """Random actions biased to full throttle so episodes end within a short test.

    The random brakes are (u + 1) / 2, u ~ U(-1.3, 1.3): the torques v2's mapping gave u.
    """
    a = rng.uniform(-1.3, 1.3, (steps, n, 2))
    a[..., 0] = np.where(rng.random((steps, n)) < 0.7, 1.0, a[..., 0])
    a[..., 1] = np.where(rng.random((steps, n)) < 0.8, -1.0, (a[..., 1] + 1.0) / 2.0)
    return a.astype(np.float32)


def _compare_single_vs_vector(config, max_steps, steps, seed):
    """Single gym.make env (TimeLimit) vs num_envs=1 vector env, through next-step autoreset."""
    single = gym.make("mvm_env/Sprint-v3", config=config, max_episode_steps=max_steps)
    vec = MVMRaceVectorEnv(1, config, race_format="Sprint", max_episode_steps=max_steps)
    actions = _policy(np.random.default_rng(seed), 1, steps)
    o1, i1 = single.reset(seed=seed)
    o2, i2 = vec.reset(seed=seed)
    assert np.array_equal(o1, o2[0])
    if "car" in i1:
        assert i1["car"] == {k: v[0] for k, v in i2["car"].items()}
    ends, pending_reset = 0, False
    for a in actions:
        if pending_reset:               # the vector env resets on this step, action ignored
            o1, i1 = single.reset()
            r1, t1, tr1 = 0.0, False, False
        else:
            o1, r1, t1, tr1, i1 = single.step(a[0])
        o2, r2, t2, tr2, i2 = vec.step(a)
        assert np.array_equal(o1, o2[0])
        assert r1 == r2[0] and t1 == t2[0] and tr1 == tr2[0]
        assert i1["x"] == i2["x"][0] and i1["E_batt"] == i2["E_batt"][0]
        if not pending_reset:
            assert i1["rewards"] == {k: v[0] for k, v in i2["rewards"].items()}
        if t1 or tr1:
            ends += 1
            if "race" in i1:
                assert i2["_race"][0]
                assert i1["race"] == {k: v[0] for k, v in i2["race"].items()}
        pending_reset = t1 or tr1
    return ends


def test_single_vs_vector_identical_across_autoreset():
    ends = _compare_single_vs_vector({"randomize": True, "time_limit": 20.0}, 610, 450, seed=11)
    assert ends >= 2


def test_single_vs_vector_identical_with_truncation():
    ends = _compare_single_vs_vector({"randomize": True}, 37, 160, seed=12)
    assert ends >= 3


def test_vector_matches_n_single_envs_and_parallel_kernel():
    n, steps = 5, 150
    cfg = {"format": "EnergyBudget", "randomize": True}
    actions = _policy(np.random.default_rng(3), n, steps)
    runs = []
    for parallel in (False, True):
        vec = MVMRaceVectorEnv(n, cfg, parallel=parallel)
        assert vec.kernel == ("parallel" if parallel else "batch")
        obs, _ = vec.reset(seed=100)
        traj = [obs]
        for a in actions:
            obs, r, t, tr, info = vec.step(a)
            traj += [obs, r]
        runs.append(traj)
    for u, v in zip(*runs):
        assert np.array_equal(u, v)                    # parallel == serial, bit for bit
    singles = [MVMRaceEnv(cfg) for _ in range(n)]
    obs = np.stack([e.reset(seed=100 + j)[0] for j, e in enumerate(singles)])
    assert np.array_equal(obs, runs[0][0])
    for k, a in enumerate(actions[:80]):
        out = [e.step(a[j]) for j, e in enumerate(singles)]
        assert np.array_equal(np.stack([o[0] for o in out]), runs[0][1 + 2 * k])
        assert np.array_equal(np.array([o[1] for o in out]), runs[0][2 + 2 * k])


def test_make_vec_uses_vector_entry_point_and_auto_parallel():
    envs = gym.make_vec("mvm_env/Eco-v3", num_envs=3, config={"control_dt": 0.2})
    assert isinstance(envs.unwrapped, MVMRaceVectorEnv)
    assert envs.unwrapped.max_episode_steps == 730     # fitted to the config (144 s / 0.2 s + 10)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (3, 13) and envs.unwrapped.kernel == "batch"
    assert MVMRaceVectorEnv(64).kernel == "parallel" and MVMRaceVectorEnv(63).kernel == "batch"
    with pytest.raises(ValueError, match="parallel"):
        MVMRaceVectorEnv(2, parallel="yes")


def test_vector_bad_actions_and_step_before_reset():
    vec = MVMRaceVectorEnv(3)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((3, 2)))
    vec.reset(seed=0)
    a = np.zeros((3, 2), np.float32)
    a[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[2, 1\] \(brake\)"):
        vec.step(a)
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        vec.step(np.zeros((2, 2)))


def test_vector_seeding_per_env_and_pickle():
    cfg = {"randomize": True}
    a = MVMRaceVectorEnv(3, cfg)
    b = MVMRaceVectorEnv(3, cfg)
    _, ia = a.reset(seed=[5, 6, 7])
    _, ib = b.reset(seed=5)
    for k in ia["car"]:
        assert np.array_equal(ia["car"][k], ib["car"][k])
    assert len(set(ia["car"]["m_driver"])) == 3
    act = np.full((3, 2), [0.5, -1.0], np.float32)
    a.step(act)
    c = pickle.loads(pickle.dumps(a))
    assert np.array_equal(a.step(act)[0], c.step(act)[0])


def test_soak_random_actions_finite_all_formats():
    """~2e4 car-steps of random actions (incl. out of range) stay finite and in the Box."""
    rng = np.random.default_rng(0)
    total = 0
    for fmt in ("Sprint", "TimeTrial", "EnergyBudget", "Eco"):
        # short control steps keep the test fast; half the cars mostly at full throttle
        vec = MVMRaceVectorEnv(32, {"format": fmt, "randomize": True, "control_dt": 0.02},
                               max_episode_steps=70)
        obs, _ = vec.reset(seed=1)
        for _ in range(160):
            a = rng.uniform(-1.5, 1.5, (32, 2))
            a[:16, 0] = np.where(rng.random(16) < 0.8, 1.0, a[:16, 0])
            obs, r, t, tr, info = vec.step(a.astype(np.float32))
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
            assert np.all(obs >= OBS_LOW) and np.all(obs <= OBS_HIGH)
            assert np.all(np.isfinite(vec._cars.Y))
            total += 32
    assert total >= 2e4


# --- Stable-Baselines3 adapter ----------------------------------------------------------------
def test_sb3_adapter_matches_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.rl.sb3_vec_env import MVMRaceSB3VecEnv

    n, steps = 3, 330
    cfg = {"randomize": True, "distance": 50.0}
    dummy = DummyVecEnv([lambda: gym.make("mvm_env/Sprint-v3", config=cfg,
                                          max_episode_steps=78) for _ in range(n)])
    ours = MVMRaceSB3VecEnv(n, cfg, race_format="Sprint", max_episode_steps=78)
    dummy.seed(21)
    ours.seed(21)
    assert np.array_equal(dummy.reset(), ours.reset())
    assert dummy.reset_infos == ours.reset_infos
    actions = _policy(np.random.default_rng(9), n, steps)
    n_done = n_trunc = 0
    for a in actions:
        od, rd, dd, infd = dummy.step(a)
        oo, ro, do, info = ours.step(a)
        assert np.array_equal(od, oo) and od.dtype == oo.dtype
        assert np.array_equal(rd, ro) and rd.dtype == ro.dtype
        assert np.array_equal(dd, do)
        for x, y in zip(infd, info):
            assert set(x) == set(y)
            for key in x:
                if key == "terminal_observation":
                    assert np.array_equal(x[key], y[key])
                else:
                    assert x[key] == y[key], key
        n_done += int(dd.sum())
        n_trunc += sum(i["TimeLimit.truncated"] for i in infd)
    assert dummy.reset_infos == ours.reset_infos
    assert n_done >= 4 and 0 < n_trunc < n_done     # both kinds of episode end exercised


def test_sb3_adapter_works_with_vec_wrappers():
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.sb3_vec_env import make_sb3_vec_env

    venv = VecNormalize(make_sb3_vec_env("mvm_env:mvm_env/Eco-v3", n_envs=2, seed=0,
                                         config={"control_dt": 0.5}))
    obs = venv.reset()
    assert obs.shape == (2, 13)
    for _ in range(300):
        obs, r, d, info = venv.step(np.tile([[0.2, -1.0]], (2, 1)))
        if d.any():
            break
    assert d.all() and "episode" in info[0] and info[0]["race"]["format"] == "Eco"
    assert "terminal_observation" in info[0]
