"""The action mapping: action (a0, a1) in [-1, 1]^2 -> supply voltage [V], braking torque [N*m].

    V       = (a0 + 1) / 2 * V_batt        a0 = -1: 0 V, a0 = 0: half, a0 = 1: V_batt
    M_brake = max(a1, 0) * M_brake_max     a1 <= 0: no brake, a1 = 1: M_brake_max

Brake off for a1 <= 0 so that the zero action (the mean of a fresh Gaussian policy) drives
instead of braking at half torque. The envs run ``action_to_inputs`` inside their numba step
(``mvm_env.tasks.apply_actions``); controllers that think in volts and N*m use the inverses.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ACTION_NAMES", "action_to_inputs", "brake_to_action", "volts_to_action"]

ACTION_NAMES = ("voltage", "brake")


def action_to_inputs(a0, a1, V_batt, M_brake_max):
    """(V [V], M_brake [N*m]) of actions clipped to [-1, 1]; scalars or arrays (broadcast).

    Plain numpy ufuncs, so numba compiles the same function for the env kernels.
    """
    a0 = np.minimum(np.maximum(a0, -1.0), 1.0)
    a1 = np.minimum(np.maximum(a1, -1.0), 1.0)
    return 0.5 * (a0 + 1.0) * V_batt, np.maximum(a1, 0.0) * M_brake_max


def volts_to_action(V, V_max):
    """Supply voltage [V] -> a0 in [-1, 1] (clipped)."""
    return np.clip(2.0 * np.asarray(V, dtype=np.float64) / V_max - 1.0, -1.0, 1.0)


def brake_to_action(M, M_max):
    """Braking torque [N*m] -> a1 = M / M_max in [0, 1] (clipped; M = 0 gives 0.0, no brake)."""
    return np.clip(np.asarray(M, dtype=np.float64) / M_max, 0.0, 1.0)
