"""The paper's vehicle model as numba-compiled pure functions, one module per structural unit.

motor (X, XII) · powertrain (omega_b = omega_motor / i12, XI) · front_wheels (I-III) ·
rear_wheels (IV-VI) · body (VII-IX and the algebraic loop) · tyre (slip, Pacejka) · air ·
rolling · derivatives (the composed right-hand side) · integrate (RK4 kernels).

Glossary (SI units): x distance [m]; v_s, a_s vehicle speed [m/s] and acceleration [m/s^2];
omega_f, omega_b, eps_f, eps_b front/back wheel angular speed [rad/s] and acceleration
[rad/s^2]; I current [A]; V supply voltage [V]; F_tf, F_tb tangential and F_nf, F_nb normal
road forces on the front/back wheels [N]; T_f, T_b, N_f, N_b tangential and normal shaft loads
[N]; M_* torques [N*m]; i12 gear ratio; eta chain efficiency; m0 body mass; m_f, m_b, J_f, J_b
axle masses [kg] and inertias [kg*m^2]; J_r rotor inertia; l_f, l_b, w CoG position [m].
"""

from .integrate import (DEFAULT_DT, evaluate, rk4_advance, rk4_advance_batch,
                        rk4_advance_batch_parallel, rk4_step, run_schedule)
from .layout import N_OUT, N_PARAM, N_STATE, OUTPUT_NAMES, STATE_NAMES, pack

__all__ = ["DEFAULT_DT", "evaluate", "rk4_advance", "rk4_advance_batch",
           "rk4_advance_batch_parallel", "rk4_step", "run_schedule", "N_OUT", "N_PARAM",
           "N_STATE", "OUTPUT_NAMES", "STATE_NAMES", "pack"]
