"""The paper's vehicle model as numba-compiled pure functions, one module per structural unit.

motor (X, XII) · chopper (the battery behind an averaged buck converter) · powertrain
(omega_b = omega_motor / i12, XI) · front_wheels (I-III) · rear_wheels (IV-VI) · body (VII-IX,
the body couple) · tyre (slip, Pacejka) · air · rolling · road (grade, curvature at x) ·
derivatives (the composed right-hand side and the load-transfer loop) · rk4 (one step) ·
step_size (the step per control period) · audit (the energy balance a period must close) ·
integrate (the drivers).

Glossary (SI units): x distance [m]; v_s, a_s vehicle speed [m/s] and acceleration [m/s^2];
omega_f, omega_b, eps_f, eps_b front/back wheel angular speed [rad/s] and acceleration
[rad/s^2]; I current [A]; V supply voltage [V]; F_tf, F_tb tangential and F_nf, F_nb normal
road forces on the front/back wheels [N]; T_f, T_b, N_f, N_b tangential and normal shaft loads
[N]; M_* torques [N*m]; i12 gear ratio; eta chain efficiency; m0 body mass; m_f, m_b, J_f, J_b
axle masses [kg] and inertias [kg*m^2]; J_r rotor inertia; l_f, l_b, w CoG position [m].
"""

import hashlib as _hashlib
from pathlib import Path as _Path


def _drop_stale_numba_cache():
    """numba's on-disk cache is keyed on each kernel's own file only, but the kernels inline
    functions from the other modules here: after an edit of any of them, drop the whole cache."""
    here = _Path(__file__).parent
    sources = b"".join(f.read_bytes() for f in sorted(here.glob("*.py")))
    digest = _hashlib.sha256(sources).hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "mvm_sources.sha256"
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            f.unlink()
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass    # read-only install: its sources do not change either


_drop_stale_numba_cache()

# the kernels are imported after the stale cache is gone (numba reads it at import)
from .integrate import (DEFAULT_DT, evaluate, rk4_advance, rk4_advance_batch,
                        rk4_advance_batch_parallel, rk4_period, rk4_period_batch,
                        rk4_period_batch_parallel, run_schedule)
from .rk4 import rk4_step
from .layout import N_OUT, N_PARAM, N_STATE, OUTPUT_NAMES, STATE_NAMES
from .pack import pack

__all__ = ["DEFAULT_DT", "evaluate", "rk4_advance", "rk4_advance_batch",
           "rk4_advance_batch_parallel", "rk4_period", "rk4_period_batch",
           "rk4_period_batch_parallel", "rk4_step", "run_schedule", "N_OUT", "N_PARAM",
           "N_STATE", "OUTPUT_NAMES", "STATE_NAMES", "pack"]
