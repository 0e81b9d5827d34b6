import numpy as np

from mvm_env import CarParams, simulate


def test_launch_from_exact_rest_is_finite_and_moves():
    tel = simulate(2.0, 50.9)
    assert np.all(np.isfinite(tel.states))
    assert tel.v[0] == 0.0 and tel.v[-1] > 5.0
    assert CarParams().powertrain.i12 == 8.0
