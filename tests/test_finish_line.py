"""The finish line: time and energy of the crossing are interpolated inside the control step."""

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env import simulate
from mvm_env.tasks import WH


@pytest.mark.parametrize("env_id, action", [("mvm_env/Sprint-v3", [1.0, -1.0]),
                                            ("mvm_env/Eco-v3", [-0.3, -1.0])])
def test_finish_time_and_energy_are_interpolated(env_id, action):
    env = gym.make(env_id)
    env.reset(seed=0)
    hist = [(0.0, 0.0, 0.0)]
    while True:
        _, _, term, trunc, info = env.step(np.array(action, dtype=np.float32))
        if term or trunc:
            break
        hist.append((info["t"], info["x"], info["E_batt"]))
    race = info["race"]
    assert race["finished"]
    D = race["distance"]
    (t0, x0, E0), (t1, x1, E1) = hist[-1], (info["t"], info["x"], info["E_batt"])
    assert x0 < D <= x1 and x1 - D > 0.01              # the line lies inside the last step
    f = (D - x0) / (x1 - x0)
    assert race["time"] == pytest.approx(t0 + f * (t1 - t0), abs=1e-12)
    assert race["energy_Wh"] * WH == pytest.approx(E0 + f * (E1 - E0), rel=1e-12)
    assert race["time"] < t1 - 1e-3 and race["energy_Wh"] * WH < E1 - 1.0
    # against the continuous crossing of the same constant command (simulate, fine samples)
    V = info["V"]
    tel = simulate(t1 + 0.1, V, control_dt=0.1, record_dt=2e-4 * 10)
    t_cross = tel.time_to(D)
    assert race["time"] == pytest.approx(t_cross, abs=2e-3)
    E_cross = np.interp(t_cross, tel.t, tel.E_batt)
    assert race["energy_Wh"] * WH == pytest.approx(E_cross, rel=2e-3)
