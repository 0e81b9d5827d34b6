"""Reference optimum of each race format: the best piecewise-constant control schedule.

Method (of the reference optimum that J/J* and NS are scored against)
---------------------------------------------------------------------
Direct multiple shooting on the CasADi transcription of the physics (agents.optimal.casadi_model),
controls (V, M_brake) piecewise constant per control period (env default 0.1 s). Shooting
segments (``segments``): every period during the launch (t < 2 s), blocks of 0.5 s (Sprint)
or 1 s later (still env schedules: the value is repeated per period). Inside a segment the
integrator is RK4 with the env's own substep ``DEFAULT_DT`` and the kernel's projection for
t < 1 s (the stiff launch: the slip floor at low speed), then RK4 at 5e-4 s (Sprint,
TimeTrial) or 1e-3 s (EnergyBudget, Eco), which changes the predicted score by 1e-13 at full
voltage and ~1e-5 on partial throttle. So the NLP is (nearly) the env's discrete-time map, not
a different discretisation of the ODE: no re-validation of a collocation solution is needed,
and the stiff modes (lambda ~ 2e3-5e3 1/s) are inside RK4's stability region at these steps.

NLP: scaled states (x/D, v/20, omega/80, I/500, E/1e5) and controls (V/V_batt, M/M_max),
IPOPT (CasADi's bundled build, MUMPS), limited-memory Hessian, NLP functions JIT-compiled with
the system C compiler when one is available. Starts: full voltage, a traction-control ramp, a
cruise controller, or a given schedule; each start schedule is itself a candidate and controls
within 1e-3 of a bound are snapped onto it when that scores better. Every candidate is
replayed through ``mvm_env.env.MVMRaceEnv``: J* is the env's own race result.

Objectives (the race formats of mvm_env.tasks):
- min_time     (Sprint): the env's finishing time, (N - 1) dt + dt (D - x_(N-1)) / (x_N -
                x_(N-1)) (linear interpolation inside the period that crosses the line),
                subject to x_(N-1) <= D <= x_N; N is shifted if a bound is active.
- max_distance (TimeTrial; EnergyBudget with E_batt(T) <= budget*(1 - 1e-5)).
- min_energy   (Eco): minimise E_batt(T) subject to x(T) >= D + 0.01 m, T = D / v_avg_min.

Checks: (1) the integrator: the schedule replayed in the env with physics_dt = DEFAULT_DT/2
(the env's own discretisation error); (2) the control grid: the problem re-solved with
control period control_dt/2 (segments halved, same RK4 substeps) -- what the 0.1 s hold costs.
Eco / budget: if the replay misses the end constraint, the margin is widened and re-solved.

    python -m agents optimal --format Sprint       # or TimeTrial, EnergyBudget, Eco, all
    >>> from agents.optimal import load_optimum
    >>> opt = load_optimum("Sprint"); opt["race"]["time"], opt["V"][:3]
"""

from agents.optimal.shooting import ShootingNLP, segments
from agents.optimal.solve import solve
from agents.optimal.spec import FORMATS, OBJECTIVES, RaceSpec, env_config, race_spec, replay
from agents.optimal.straight_cache import (
           baseline_schedule,
           cache_path,
           cache_table,
           load_optimum,
)
from agents.optimal.warm import heuristic

__all__ = ["FORMATS", "OBJECTIVES", "RaceSpec", "ShootingNLP", "baseline_schedule",
           "cache_path", "cache_table", "env_config", "heuristic", "load_optimum",
           "race_spec", "replay", "segments", "solve"]
