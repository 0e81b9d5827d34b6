"""The action mapping (mvm_env.actions): a zero action drives, a1 <= 0 never brakes."""

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env import CarParams
from mvm_env.actions import action_to_inputs, brake_to_action, volts_to_action
from mvm_env.vector import MVMRaceVectorEnv

CAR = CarParams()
V_BATT, M_MAX = CAR.battery.V_batt, CAR.brakes.M_brake_max


def test_mapping_values_and_clipping():
    V, M = action_to_inputs(0.0, 0.0, V_BATT, M_MAX)
    assert V == pytest.approx(V_BATT / 2) and M == 0.0          # zero action: drive, no brake
    a0 = np.array([-1.0, 0.0, 1.0, 3.0, -7.0])
    a1 = np.array([-1.0, -0.3, 0.5, 1.0, 2.0])
    V, M = action_to_inputs(a0, a1, V_BATT, M_MAX)
    np.testing.assert_allclose(V, [0.0, V_BATT / 2, V_BATT, V_BATT, 0.0])
    np.testing.assert_allclose(M, [0.0, 0.0, M_MAX / 2, M_MAX, M_MAX])


def test_inverses():
    assert brake_to_action(0.0, M_MAX) == 0.0
    np.testing.assert_allclose(brake_to_action([M_MAX / 4, M_MAX, -5.0, 2 * M_MAX], M_MAX),
                               [0.25, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(volts_to_action([0.0, V_BATT / 2, V_BATT, 99.0], V_BATT),
                               [-1.0, 0.0, 1.0, 1.0])
    V, M = np.array([3.0, 25.0, 50.9]), np.array([0.0, 100.0, 550.0])
    got = action_to_inputs(volts_to_action(V, V_BATT), brake_to_action(M, M_MAX), V_BATT, M_MAX)
    np.testing.assert_allclose(got, (V, M), rtol=1e-12, atol=1e-12)


def test_the_envs_apply_the_mapping():
    rng = np.random.default_rng(3)
    A = rng.uniform(-1.2, 1.2, (20, 2)).astype(np.float32)
    env = gym.make("mvm_env/TimeTrial-v3")
    env.reset(seed=0)
    vec = MVMRaceVectorEnv(2, {"format": "TimeTrial"})
    vec.reset(seed=0)
    for a in A:
        *_, info = env.step(a)
        V, M = action_to_inputs(float(a[0]), float(a[1]), V_BATT, M_MAX)
        assert (info["V"], info["M_brake"]) == (V, M)
        *_, vinfo = vec.step(np.stack([a, -a]))
        np.testing.assert_array_equal(vinfo["M_brake"], [M, action_to_inputs(
            -float(a[0]), -float(a[1]), V_BATT, M_MAX)[1]])


def test_toolkit_uses_the_runtime_inverses():
    from agents.drivers import policy
    assert policy.volts_to_action is volts_to_action
    assert policy.brake_to_action is brake_to_action
    dec = policy.ObsDecoder({"format": "Sprint"})
    sched = policy.SchedulePolicy([50.9, 10.0], [0.0, 110.0], 0.1, dec)
    np.testing.assert_allclose(sched._a1, [0.0, 0.2])           # 0 N*m -> no brake at a1 = 0


def _sprint(policy_fn):
    env = gym.make("mvm_env/Sprint-v3")
    obs, _ = env.reset(seed=0)
    while True:
        obs, _, term, trunc, info = env.step(policy_fn(obs))
        if term or trunc:
            return info["race"]


def test_zero_action_policy_finishes_the_sprint():
    """The issue: action 0 meant half brake (275 N*m), so a zero-mean policy stalled."""
    race = _sprint(lambda obs: np.zeros(2, np.float32))
    assert race["finished"] and race["dnf_reason"] is None


def test_untrained_gaussian_policy_finishes_the_sprint():
    rng = np.random.default_rng(0)
    race = _sprint(lambda obs: rng.normal(0.0, 0.3, 2).astype(np.float32))
    assert race["finished"] and race["distance"] == 200.0
