"""Chain drive: omega_motor = i12 omega_b and the torque transfer of equation XI.

The paper writes M_wheel = eta i12 M_load (as magnitudes). That holds while the motor drives the
wheels. When power flows back from the wheels into the rotor (coasting, or the rotor's inertia
being slowed through the chain) the loss must still be a loss: then M_wheel = i12 M_load / eta.
Either way the chain dissipates M_load omega_motor - M_wheel omega_b >= 0.
"""

from numba import njit


@njit(cache=True, inline="always")
def motor_speed(omega_b, i12):
    return i12 * omega_b


@njit(cache=True, inline="always")
def chain_factor(M_load_sign, eta):
    """k in M_wheel = k i12 M_load: eta for motor -> wheel power flow, 1/eta for wheel -> motor."""
    return eta if M_load_sign >= 0.0 else 1.0 / eta
