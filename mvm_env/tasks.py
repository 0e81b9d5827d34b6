"""Race formats and the one reward formula, shared by the single env, the vector env and SB3.

A ``RaceFormat`` says what ends an episode and what the race ranks by. ``compile_task`` turns
a format (plus config overrides and the car) into a flat float64 ``task`` vector; the numba
functions below take a batch of cars (rows) and that vector, so ``MVMRaceEnv`` (one row),
``MVMRaceVectorEnv`` and the SB3 adapter (N rows) run literally the same reward code.

Formats (standing start from exact rest in all of them):

=============  ========  ==========  ==========  =========================================
name           distance  time limit  budget      ranked by
=============  ========  ==========  ==========  =========================================
Sprint         200 m     60 s        -           time to cover the distance (least)
TimeTrial      -         60 s        -           distance covered in the time (most)
EnergyBudget   -         120 s       20 Wh       distance covered in the time (most)
Eco            1000 m    144 s       -           battery energy to finish (least); the
                                                 limit is 25 km/h average, slower = DNF
SilesiaRace    11 laps   2100 s      -           battery energy to finish 11 laps of Silesia
                                                 Ring (14.52 km), the real event's rule
SilesiaLap     1 lap     190.9 s     -           energy; one lap at the same pace
SilesiaStop    1 lap     190.9 s     -           energy; a full stop in the stop zone
                                                 (320-370 m) on every lap, missed = DNF
=============  ========  ==========  ==========  =========================================

The circuit formats (``RaceFormat.circuit``, a ``Circuit``) race laps of a ``Track``
(config "track", "laps", "stop_zone"): the goal is D = laps x the track's length (1319.70 m
for Silesia), the time limit laps x length / v_pace with v_pace = 11 x 1319.70 m / 2100 s
(24.9 km/h, so the real race gets exactly 35 min), rounded down to a whole control step.
``circuit_step`` counts laps (the time and energy at each lap line interpolated inside the
step) and applies the stop rule: a stop is due on every lap; v <= STOP_V_TOL at the end of a
control step with the car inside the zone makes it; passing the zone's end with the stop
still due is a DNF ("missed stop"), ended like a crash. ``apply_wind`` writes each car's head
wind from the wind field (``mvm_env.conditions``) into its parameter row before every step.

Reward (every format, per control step from (t0, x0, E0) to (t1, x1, E1))::

    r = w_p (x_e - x0) / x_s  -  w_t (t_e - t0) / T  -  w_E (E_e - E0) / E_s
        + [finished this step] w_f  -  [time limit reached unfinished, crashed, or a stop
                                           missed] w_dnf

A crash is one of the car's own faults that a driver can cause (``layout.RACE_FAULTS``: a
wheel lifts, the car leaves the road in a corner, it rolls back): the episode ends there, a
DNF with the reason in ``info["race"]["dnf_reason"]``, and the time term is charged for the
rest of the clock, so a crash never ends a race more cheaply than driving on would. Every
other fault is an error of the model's domain or the integration and raises PhysicsError.

x_s is the goal distance D (or the format's x_ref), T the time limit, E_s the energy budget
(or the format's E_ref). On the finishing step (t_e, x_e, E_e) is the crossing of the line,
interpolated linearly inside the step (x_e = D), otherwise it is (t1, x1, E1). Progress
therefore sums to exactly w_p for every finisher, and the time and energy terms sum to the
race's own result: -w_t t_finish / T and -w_E E_finish / E_s.

Why the weights rank policies the way the race does (G = return):

* finisher:     G_f = w_p + w_f - w_t t_f / T - w_E E_f / E_s
* non-finisher: G_n = w_p x_n / D - w_t - w_E E_n / E_s - w_dnf      (x_n < D, t = T)
* Earlier / cheaper: among finishers G_f falls strictly with t_f (w_t > 0, Sprint) and with
  E_f (w_E > 0, Eco); each format weights only what its race ranks (w_E = 0 in Sprint,
  w_t = 0 in Eco) so no trade-off the race does not make can enter.
* Finisher beats every non-finisher: G_f - G_n > w_f - w_E E_f / E_s + w_dnf. The battery
  delivers at most P_bound = V_max^2 / R_total (the current of a series motor cannot exceed
  V / R_total, its back-EMF being >= 0), so E_f <= E_bound = 1.1 P_bound T (10 % margin for
  RK4 transients; V_max is the highest EMF randomisation can draw). ``compile_task`` sets
  w_f = w_f,base + w_E E_bound / E_s, hence G_f - G_n > w_f,base + w_dnf > 0 for any
  driving whatsoever.
* Ending early never pays: the only early end is finishing, and from any step a finisher's
  reward-to-go is w_p (1 - x/D) + w_f - w_t (t_f - t)/T - w_E (E_f - E)/E_s
  > w_f,base - w_t >= 0 (w_f,base >= w_t in every format), so crossing the line is always
  worth more than stopping short. The race time limit is a rule (``terminated``, observable
  through "time remaining"); the ids register no ``max_episode_steps``, so truncation only
  comes from a step counter the user asks for (a TimeLimit, ``mvm_env.make``, the vector
  env's), which ``mvm_env.make`` and the vector env set above the limit.
* Standing still never pays: it earns r = 0 (Eco, TimeTrial, EnergyBudget) or r < 0
  (Sprint) every step and finishes nothing (Sprint, Eco: -w_dnf at the limit). It is the
  worst possible policy in Sprint (G = -w_t - w_dnf), TimeTrial and EnergyBudget (G = 0),
  and in Eco it ranks below every finisher.
* Throttle and brake at once only waste: no term rewards braking. It costs time (Sprint),
  distance (TimeTrial, EnergyBudget: the budget burns faster) or energy (Eco) through the
  physics alone, so it can only lower the return.

Laps and stops (SilesiaRace, SilesiaLap, SilesiaStop: Eco's weights, w_t = 0, w_E = 1,
E_s = 40 Wh per lap). Nothing in the reward is per lap: progress is the distance over
D = laps L, so the proofs above carry over with D = laps L and T the circuit's limit, and:

* Finisher beats every non-finisher, the stop rule included: a missed stop ends the race
  as a DNF like a crash (G_n as above, x_n < D, charged -w_dnf and the rest of the clock),
  and E_bound is taken over the whole limit T, so G_f - G_n > w_f,base + w_dnf > 0 holds
  for every lap count, stop or no stop. Among finishers (who all made every stop: a stop
  can only be made, never bought) the ranking is by energy alone, as the race ranks.
* Ending early never pays: the early ends are finishing, a crash and a missed stop. From any
  step a finisher's reward-to-go is > w_f,base >= 0 as above (w_t = 0), while a crash or a
  missed stop from the same state earns at most w_p (1 - x/D) - w_dnf: finishing beats it
  by more than w_f,base + w_dnf. Skipping a stop to save the launch after it therefore
  never pays, however far from the line.
* Standing still never pays: r = 0 every step (w_t = 0, no energy drawn) and -w_dnf at the
  time limit, below every finisher (G_f = w_p + w_f,base + w_E (E_bound - E_f) / E_s >
  w_p + w_f,base > 0). Standing in the stop zone makes the stop, then earns nothing more.
* ``tests/test_circuit.py`` checks these on controllers over 2 laps with a stop each lap.

All weights are dimensionless; the defaults are in ``FORMATS`` and can be overridden with
``config["reward_weights"]`` (the derived part of w_f is always added).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace

import numpy as np
from numba import njit

from .physics.layout import (
    E_BATT,
    FAULT,
    FAULT_NAMES,
    FREE,
    I_M,
    OMEGA_B,
    OMEGA_F,
    OMEGA_R,
    P_I12,
    P_M_BRAKE_MAX,
    P_R,
    P_R_BATT,
    P_R_R,
    P_R_S,
    P_R_WIRE,
    P_V_BATT,
    P_V_EPS,
    P_V_WIND,
    V_S,
    X,
)
from .actions import action_to_inputs
from .conditions import gust_normals
from .physics.tyre import slip

WH = 3600.0  # [J / Wh]
#: the largest reward weight (the defaults are 1; w_f's derived part is about 27 in Eco)
MAX_WEIGHT = 1e6


@dataclass(frozen=True)
class RewardWeights:
    """Dimensionless weights of the reward parts (see the module docstring)."""

    progress: float = 1.0   # per goal distance (or x_ref) covered
    time: float = 0.0       # per time limit elapsed
    energy: float = 0.0     # per energy scale (budget or E_ref) drawn from the battery
    finish: float = 0.0     # base finish bonus; compile_task adds w_E E_bound / E_s
    dnf: float = 0.0        # penalty for reaching the time limit without finishing

    def replace(self, **changes) -> RewardWeights:
        names = [f.name for f in fields(self)]
        for k, v in changes.items():
            if k not in names:
                raise ValueError(f"reward_weights: unknown key {k!r} (valid: {', '.join(names)})")
            # numpy's numbers are numbers.Real (np.bool_ is not); float() of a huge int overflows
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool)
            try:
                ok = ok and 0.0 <= float(v) <= MAX_WEIGHT
            except OverflowError:
                ok = False
            if not ok:
                raise ValueError(f"reward_weights.{k} = {v!r}: must be a finite number in "
                                 f"[0, {MAX_WEIGHT:g}] (larger weights can overflow the reward)")
        return replace(self, **{k: float(v) for k, v in changes.items()})


@dataclass(frozen=True)
class Circuit:
    """The laps of a circuit format: the track, the lap count and the pace rule.

    The time limit of ``laps`` laps of a track of length L is laps L / v_pace, with v_pace =
    pace_laps L_ref / pace_time and L_ref the length of the format's own track (so the
    format's own race gets exactly pace_time), rounded down to a whole control step (a
    rule is never loosened). stop_zone (start, end) [m into the lap]: a full stop (v <=
    STOP_V_TOL at the end of a control step) inside it is required on every lap.
    """

    track: str = "silesia_ring_2025"
    laps: int = 11
    pace_laps: int = 11
    pace_time: float = 2100.0             # [s]
    stop_zone: tuple | None = None        # [m] (start, end) into the lap
    E_ref_lap_Wh: float = 40.0            # [Wh] energy scale per lap


@dataclass(frozen=True)
class RaceFormat:
    """One race: what ends it, what it ranks by, and the reward weights that rank the same way.

    distance [m] is the goal (None: drive as far as possible); time_limit [s] the race rule
    (an Eco-style format gives min_avg_speed [m/s] instead: time_limit = distance /
    min_avg_speed); energy_budget_Wh [Wh] a battery budget after which the supply is cut
    (V = 0). x_ref [m] and E_ref_Wh [Wh] are the normalisation scales when there is no goal
    distance / no budget.
    """

    name: str
    description: str
    ranking: str                       # "time", "distance" or "energy"
    time_limit: float                  # [s]
    distance: float | None = None      # [m]
    energy_budget_Wh: float | None = None   # [Wh]
    min_avg_speed: float | None = None      # [m/s]
    x_ref: float = 1000.0              # [m]
    E_ref_Wh: float = 20.0             # [Wh]
    weights: RewardWeights = field(default_factory=RewardWeights)
    circuit: Circuit | None = None     # laps of a Track (None: the straight, flat road)


_ECO_WEIGHTS = RewardWeights(progress=1.0, energy=1.0, finish=1.0, dnf=1.0)
#: a full stop: v <= this [m/s] at the end of a control step (1 cm/s: a 0.25 m wheel turns
#: less than 0.25 deg per 0.1 s; the physics' stick band brings a braked car to exactly 0)
STOP_V_TOL = 0.01

FORMATS: dict[str, RaceFormat] = {
    "Sprint": RaceFormat(
        "Sprint", "standing start, cover 200 m in the least time", "time",
        time_limit=60.0, distance=200.0, E_ref_Wh=20.0,
        weights=RewardWeights(progress=1.0, time=1.0, finish=1.0, dnf=1.0)),
    "TimeTrial": RaceFormat(
        "TimeTrial", "standing start, cover the longest distance in 60 s", "distance",
        time_limit=60.0, x_ref=1000.0, E_ref_Wh=60.0,
        weights=RewardWeights(progress=1.0)),
    "EnergyBudget": RaceFormat(
        "EnergyBudget", "longest distance in 120 s on a 20 Wh battery budget (supply cut "
        "when spent)", "distance", time_limit=120.0, energy_budget_Wh=20.0, x_ref=1000.0,
        weights=RewardWeights(progress=1.0)),
    "Eco": RaceFormat(
        "Eco", "Shell Eco-marathon style: 1 km at >= 25 km/h average (144 s) with the least "
        "battery energy; not finishing in time is a DNF", "energy",
        time_limit=1000.0 / (25.0 / 3.6), distance=1000.0, min_avg_speed=25.0 / 3.6,
        E_ref_Wh=40.0, weights=RewardWeights(progress=1.0, energy=1.0, finish=1.0, dnf=1.0)),
    "SilesiaRace": RaceFormat(
        "SilesiaRace", "Shell Eco-marathon Europe 2025 at Silesia Ring: 11 laps from a standing "
        "start within 35 min on the least battery energy; late, off the road or a crash = DNF",
        "energy", time_limit=2100.0, E_ref_Wh=11 * 40.0, weights=_ECO_WEIGHTS,
        circuit=Circuit(laps=11)),
    "SilesiaLap": RaceFormat(
        "SilesiaLap", "one lap of Silesia Ring from a standing start at the race's pace "
        "(35 min / 11 = 190.9 s) on the least battery energy", "energy",
        time_limit=2100.0 / 11, E_ref_Wh=40.0, weights=_ECO_WEIGHTS, circuit=Circuit(laps=1)),
    "SilesiaStop": RaceFormat(
        "SilesiaStop", "one lap of Silesia Ring at the race's pace with a full stop in the stop "
        "zone (320-370 m, the back straight) on every lap; missing it = DNF", "energy",
        time_limit=2100.0 / 11, E_ref_Wh=40.0, weights=_ECO_WEIGHTS,
        circuit=Circuit(laps=1, stop_zone=(320.0, 370.0))),
}
#: the formats that race laps of a Track
CIRCUIT_FORMATS = tuple(k for k, f in FORMATS.items() if f.circuit is not None)

#: Reward part names, in the order of the ``parts`` arrays and of info["rewards"].
REWARD_PARTS = ("progress", "time", "energy", "finish", "dnf")


def get_format(name) -> RaceFormat:
    if isinstance(name, RaceFormat):
        return name
    if name not in FORMATS:
        raise ValueError(f"format = {name!r}: unknown race format (valid: {', '.join(FORMATS)})")
    return FORMATS[name]


# --- task vector (constants shared by every car of a batch) ---------------------------------
(K_HAS_GOAL, K_D, K_T, K_N_LIMIT, K_CDT, K_HAS_BUDGET, K_BUDGET, K_W_P, K_W_T, K_W_E, K_W_F,
 K_W_DNF, K_XS, K_ES, K_VS, K_IS, K_OMS, K_E_BOUND) = range(18)
N_OBS = 13                     # the straight formats' observation
#: what the circuit formats add: lap state, the stop rule and a preview of the road ahead
PREVIEW_M = (0.0, 10.0, 25.0, 50.0, 100.0, 200.0)   # [m] ahead of the car
N_PREVIEW = len(PREVIEW_M)
N_OBS_CIRCUIT = N_OBS + 6 + 2 * N_PREVIEW + 1     # ... and the clutch state
K_OBS_LO = 18
K_OBS_HI = K_OBS_LO + N_OBS_CIRCUIT
# circuit constants (0 for the straight formats)
K_CIRCUIT = K_OBS_HI + N_OBS_CIRCUIT
(K_C_N, K_C_DS, K_C_LAP, K_C_CLOSED, K_LAPS, K_HAS_STOP, K_STOP_A, K_STOP_B,
 K_T_LAP_S, K_E_LAP_S) = range(K_CIRCUIT + 1, K_CIRCUIT + 11)
K_PREVIEW = K_CIRCUIT + 11
N_TASK = K_PREVIEW + N_PREVIEW

# --- per-car race state R[j, :] -----------------------------------------------------------
(R_K, R_X0, R_E0, R_A0, R_A1, R_V, R_M, R_CUT, R_DONE, R_FIN, R_TEND, R_XEND,
 R_EEND) = range(13)
R_T, R_X, R_VS, R_E = 13, 14, 15, 16   # t [s], x [m], v [m/s], E_batt [J] after the step
R_PARTS = 17                          # the weighted reward parts, in REWARD_PARTS order
R_DNF = R_PARTS + 5                   # why the car did not finish: 0, DNF_TIME or a fault code
# circuits: laps done, time [s] and energy [J] at the start of the lap, the stop rule
(R_LAP, R_TLAP0, R_ELAP0, R_DUE, R_DUE_LAP, R_STOPS, R_MISSED) = range(R_DNF + 1, R_DNF + 8)
# the wind: mean speed [m/s], unit vector along it (east, north), gust sigmas [m/s] and
# OU factors exp(-dt / tau), gust state [m/s], gust seed, head and cross wind of the step
(R_W_U, R_W_EE, R_W_EN, R_W_SU, R_W_SV, R_W_AU, R_W_AV, R_W_GU, R_W_GV, R_W_SEED, R_W_HEAD,
 R_W_CROSS) = range(R_DNF + 8, R_DNF + 20)
N_RACE = R_DNF + 20
DNF_TIME = -1.0
DNF_STOP = -2.0

#: Observation names, in order; physical value = obs * scale (see ``obs_scales``).
OBS_NAMES = ("v", "x", "x_remaining", "t", "t_remaining", "I", "omega_motor", "slip_b",
             "slip_f", "E_used", "E_remaining", "a_voltage", "a_brake")
OBS_UNITS = ("m/s", "m", "m", "s", "s", "A", "rad/s", "-", "-", "J", "J", "-", "-")
CIRCUIT_OBS_NAMES = OBS_NAMES + (
    "lap", "s_lap", "t_lap", "E_lap", "stop_due", "d_stop",
    *(f"grade_{d:g}m" for d in PREVIEW_M), *(f"kappa_{d:g}m" for d in PREVIEW_M), "coupled")
CIRCUIT_OBS_UNITS = OBS_UNITS + ("-", "m", "s", "J", "-", "m") + ("-",) * N_PREVIEW \
    + ("1/m",) * N_PREVIEW + ("-",)
V_SCALE = 20.0   # [m/s] speed scale (top speed of the default car is 15.5 m/s)
GRADE_SCALE = 0.05   # [-] preview grade scale (5 %; Silesia: within +-1.7 %)
KAPPA_SCALE = 0.05   # [1/m] preview curvature scale (radius 20 m, Silesia's tightest)
#: Box bounds of the normalised observation (the same for every config of a kind, so spaces
#: never change on reset); observations are clipped to them.
OBS_LOW = np.array([0, 0, 0, 0, 0, 0, 0, -1, -1, 0, 0, -1, -1], dtype=np.float32)
OBS_HIGH = np.array([2, 3, 1, 1, 1, 1.5, 2, 1, 1, 50, 1, 1, 1], dtype=np.float32)
#: the circuit formats': the 13 above, then lap, s_lap, t_lap, E_lap, stop_due, d_stop and
#: the preview (grade within +-0.30 and |kappa| <= 0.5 1/m are the Track's own limits), and
#: whether the rotor drives the wheels (1; 0: a freewheel has decoupled it)
CIRCUIT_OBS_LOW = np.concatenate([OBS_LOW, np.array(
    [0, 0, 0, 0, 0, -1] + [-6] * N_PREVIEW + [-10] * N_PREVIEW + [0], dtype=np.float32)])
CIRCUIT_OBS_HIGH = np.concatenate([OBS_HIGH, np.array(
    [1, 1, 5, 50, 1, 1] + [6] * N_PREVIEW + [10] * N_PREVIEW + [1], dtype=np.float32)])
E_BOUND_MARGIN = 1.1


@dataclass(frozen=True)
class Course:
    """A circuit race resolved: the track, its lap count and stop zone, the time limit."""

    track: object                 # mvm_env.track.Track
    laps: int
    stop_zone: tuple | None       # [m] (start, end) into the lap
    pace: float                   # [m/s] the rule's average speed
    table: np.ndarray             # float64 (3, n): grade, kappa, heading on the track's grid


@dataclass(frozen=True)
class Task:
    """A compiled race: the format with overrides applied and the derived constants."""

    format: RaceFormat
    distance: float | None        # [m]
    time_limit: float             # [s]
    energy_budget: float | None   # [J]
    weights: RewardWeights        # as configured (finish is the base value)
    finish_bonus: float           # effective w_f (base + derived)
    E_bound: float                # [J] upper bound on battery energy in one race
    x_scale: float                # [m] progress / distance scale (D, else x_ref)
    E_scale: float                # [J] energy scale (budget, else E_ref)
    n_limit: int                  # control steps to the time limit
    vector: np.ndarray            # float64 (N_TASK,)
    scales: np.ndarray            # float64 (n_obs,) physical value = obs * scale
    obs_low: np.ndarray           # float32 (n_obs,)
    obs_high: np.ndarray          # float32 (n_obs,)
    names: tuple = OBS_NAMES      # observation names (n_obs)
    units: tuple = OBS_UNITS
    course: Course | None = None  # the circuit (None: the straight formats)

    @property
    def n_obs(self) -> int:
        return len(self.names)


def compile_task(fmt: RaceFormat, p_nominal: np.ndarray, *, control_dt: float,
                 V_max_bound: float, distance=None, time_limit=None, energy_budget_Wh=None,
                 weights: dict | None = None, course: Course | None = None) -> Task:
    """Resolve a format with overrides against a car (its packed parameter vector).

    V_max_bound [V] is the highest battery EMF a car of this config can have (randomisation
    included); it sets the energy bound behind the derived finish bonus. A circuit format
    takes its ``course`` (``mvm_env.fleet`` resolves it): the goal is laps x the track's
    length, the time limit (unless given) laps x length / pace rounded down to a whole
    control step.
    """
    D = fmt.distance if distance is None else distance
    T = fmt.time_limit if time_limit is None else time_limit
    if time_limit is None and distance is not None and fmt.min_avg_speed is not None:
        T = D / fmt.min_avg_speed        # Eco: the rule is the average speed
    n_limit = None
    if course is not None:
        L = course.track.length
        D = course.laps * L
        if time_limit is None:           # the pace rule, never loosened by the rounding
            T_rule = D / course.pace
            n_limit = int(math.floor(T_rule / control_dt + 1e-9))
            if n_limit < 1:
                raise ValueError(f"control_dt = {control_dt} s: longer than the race's time "
                                 f"limit ({T_rule:g} s)")
            T = n_limit * control_dt
    B_Wh = fmt.energy_budget_Wh if energy_budget_Wh is None else energy_budget_Wh
    w = fmt.weights.replace(**(weights or {}))
    if n_limit is None:
        n_limit = int(round(T / control_dt))
        if abs(n_limit * control_dt - T) > 1e-9 * max(T, 1.0) or n_limit < 1:
            raise ValueError(f"time_limit = {T} s with control_dt = {control_dt} s: the race "
                             "time limit must be a whole number (>= 1) of control steps")
    R_total = p_nominal[P_R_S] + p_nominal[P_R_R] + p_nominal[P_R_BATT] + p_nominal[P_R_WIRE]
    E_bound = E_BOUND_MARGIN * V_max_bound ** 2 / R_total * T
    if B_Wh is not None:
        E_s = B_Wh * WH
    elif course is not None:
        E_s = fmt.circuit.E_ref_lap_Wh * course.laps * WH
    else:
        E_s = fmt.E_ref_Wh * WH
    x_s = D if D is not None else fmt.x_ref
    w_f = w.finish + (w.energy * E_bound / E_s if D is not None else 0.0)
    if D is None:
        w_f = 0.0

    I_s = p_nominal[P_V_BATT] / R_total                  # locked-rotor current [A]
    om_s = p_nominal[P_I12] * V_SCALE / p_nominal[P_R]   # motor speed at V_SCALE [rad/s]
    scales = [V_SCALE, x_s, x_s, T, T, I_s, om_s, 1.0, 1.0, E_s, E_s, 1.0, 1.0]
    low, high = OBS_LOW.astype(np.float64), OBS_HIGH.astype(np.float64)
    names, units = OBS_NAMES, OBS_UNITS

    k = np.zeros(N_TASK)
    if course is not None:
        L, laps = course.track.length, course.laps
        scales += [laps, L, T / laps, E_s / laps, 1.0, L] + [GRADE_SCALE] * N_PREVIEW \
            + [KAPPA_SCALE] * N_PREVIEW + [1.0]
        low, high = CIRCUIT_OBS_LOW.astype(np.float64), CIRCUIT_OBS_HIGH.astype(np.float64)
        names, units = CIRCUIT_OBS_NAMES, CIRCUIT_OBS_UNITS
        k[K_CIRCUIT] = 1.0
        k[K_C_N], k[K_C_DS], k[K_C_LAP] = course.track.n, course.track.ds, L
        k[K_C_CLOSED] = 1.0 if course.track.closed else 0.0
        k[K_LAPS] = laps
        if course.stop_zone is not None:
            k[K_HAS_STOP] = 1.0
            k[K_STOP_A], k[K_STOP_B] = course.stop_zone
        k[K_T_LAP_S], k[K_E_LAP_S] = T / laps, E_s / laps
        k[K_PREVIEW:K_PREVIEW + N_PREVIEW] = PREVIEW_M
    scales = np.array(scales)
    n_obs = len(names)
    k[K_HAS_GOAL] = D is not None
    k[K_D] = D if D is not None else 0.0
    k[K_T], k[K_N_LIMIT], k[K_CDT] = T, n_limit, control_dt
    k[K_HAS_BUDGET] = B_Wh is not None
    k[K_BUDGET] = B_Wh * WH if B_Wh is not None else 0.0
    k[K_W_P], k[K_W_T], k[K_W_E], k[K_W_F], k[K_W_DNF] = w.progress, w.time, w.energy, w_f, w.dnf
    k[K_XS], k[K_ES], k[K_VS], k[K_IS], k[K_OMS] = x_s, E_s, V_SCALE, I_s, om_s
    k[K_E_BOUND] = E_bound
    k[K_OBS_LO:K_OBS_LO + n_obs] = low
    k[K_OBS_HI:K_OBS_HI + n_obs] = high
    return Task(fmt, D, T, B_Wh * WH if B_Wh is not None else None, w, w_f, E_bound, x_s, E_s,
                n_limit, k, scales, low.astype(np.float32), high.astype(np.float32), names,
                units, course)


# --- batch functions (rows are cars) -------------------------------------------------------
@njit(cache=True)
def _r_total(p):
    return p[P_R_S] + p[P_R_R] + p[P_R_BATT] + p[P_R_WIRE]


_to_inputs = njit(cache=True, inline="always")(action_to_inputs)


@njit(cache=True)
def apply_actions(A, Y, P, task, R, V, M):
    """Clip actions to [-1, 1] and map them to V [V] and M_brake [N*m] (``mvm_env.actions``);
    remember (x0, E0).

    Returns the flat index (car * 2 + component) of the first non-finite action, or -1 if all
    are finite, or -2 if all are finite and some car may spend its energy budget within this
    step (the caller then advances in chunks and calls ``cut_supply`` between them).
    """
    near = False
    has_budget = task[K_HAS_BUDGET] > 0.5
    margin = E_BOUND_MARGIN * task[K_CDT]
    for j in range(A.shape[0]):
        a0, a1 = A[j, 0], A[j, 1]
        if not math.isfinite(a0):
            return 2 * j
        if not math.isfinite(a1):
            return 2 * j + 1
        a0 = min(max(a0, -1.0), 1.0)
        a1 = min(max(a1, -1.0), 1.0)
        R[j, R_A0], R[j, R_A1] = a0, a1
        V[j], M[j] = _to_inputs(a0, a1, P[j, P_V_BATT], P[j, P_M_BRAKE_MAX])
        R[j, R_X0], R[j, R_E0] = Y[j, X], Y[j, E_BATT]
        if has_budget:
            left = task[K_BUDGET] - Y[j, E_BATT]
            if left <= 0.0 or R[j, R_CUT] > 0.5:
                V[j] = 0.0
                R[j, R_CUT] = 1.0
            elif left < V[j] * V[j] / _r_total(P[j]) * margin:
                near = True
        R[j, R_V], R[j, R_M] = V[j], M[j]
    return -2 if near else -1


@njit(cache=True)
def cut_supply(Y, task, R, V):
    """Battery cut-out: V = 0 for every car that has spent its energy budget."""
    if task[K_HAS_BUDGET] > 0.5:
        for j in range(Y.shape[0]):
            if Y[j, E_BATT] >= task[K_BUDGET]:
                V[j] = 0.0
                R[j, R_CUT] = 1.0
                R[j, R_V] = 0.0


@njit(cache=True, inline="always")
def _put(o, task, i, value):
    o[i] = min(max(value, task[K_OBS_LO + i]), task[K_OBS_HI + i])


@njit(cache=True)
def observe(Y, P, task, R, obs):
    """Normalised float32 observation of every car, clipped to the Box bounds."""
    xs, Es = task[K_XS], task[K_ES]
    has_goal, has_budget = task[K_HAS_GOAL] > 0.5, task[K_HAS_BUDGET] > 0.5
    for j in range(Y.shape[0]):
        y, p, o = Y[j], P[j], obs[j]
        k = R[j, R_K]
        _put(o, task, 0, y[V_S] / task[K_VS])
        _put(o, task, 1, y[X] / xs)
        _put(o, task, 2, max(task[K_D] - y[X], 0.0) / xs if has_goal else 0.0)
        _put(o, task, 3, k / task[K_N_LIMIT])
        _put(o, task, 4, (task[K_N_LIMIT] - k) / task[K_N_LIMIT])
        _put(o, task, 5, y[I_M] / task[K_IS])
        omega_m = y[OMEGA_R] if y[FREE] > 0.5 else p[P_I12] * y[OMEGA_B]   # freewheel: own
        _put(o, task, 6, omega_m / task[K_OMS])
        _put(o, task, 7, slip(y[OMEGA_B], y[V_S], p[P_R], p[P_V_EPS]))
        _put(o, task, 8, slip(y[OMEGA_F], y[V_S], p[P_R], p[P_V_EPS]))
        _put(o, task, 9, y[E_BATT] / Es)
        _put(o, task, 10, max(task[K_BUDGET] - y[E_BATT], 0.0) / Es if has_budget else 0.0)
        _put(o, task, 11, R[j, R_A0])
        _put(o, task, 12, R[j, R_A1])


@njit(cache=True)
def finish_step(Y, P, task, R, obs, reward, term):
    """After the physics: rewards and their parts, race end, results, observations."""
    has_goal = task[K_HAS_GOAL] > 0.5
    D, T, cdt = task[K_D], task[K_T], task[K_CDT]
    for j in range(Y.shape[0]):
        k = R[j, R_K] + 1.0
        R[j, R_K] = k
        t0, t1 = (k - 1.0) * cdt, k * cdt
        x0, E0 = R[j, R_X0], R[j, R_E0]
        x_e, t_e, E_e = Y[j, X], t1, Y[j, E_BATT]
        missed = R[j, R_MISSED] > 0.5            # a circuit's stop missed (circuit_step)
        finished = False
        if has_goal and x_e >= D and not missed:
            dx = x_e - x0
            f = (D - x0) / dx if dx > 0.0 else 1.0   # where inside the step the line was
            t_e = t0 + f * cdt
            E_e = E0 + f * (E_e - E0)
            x_e = D
            finished = True
        time_up = k >= task[K_N_LIMIT] - 0.5
        crashed = Y[j, FAULT] != 0.0 and not finished
        early = crashed or missed
        p_prog = task[K_W_P] * (x_e - x0) / task[K_XS]
        # a crash or a missed stop is charged the rest of the clock: ending early never pays
        p_time = 0.0 - task[K_W_T] * ((T - t0) if early else (t_e - t0)) / T
        p_energy = 0.0 - task[K_W_E] * (E_e - E0) / task[K_ES]
        p_fin = task[K_W_F] if finished else 0.0
        dnf = early or (has_goal and time_up and not finished)
        p_dnf = 0.0 - task[K_W_DNF] if dnf else 0.0
        R[j, R_PARTS], R[j, R_PARTS + 1], R[j, R_PARTS + 2] = p_prog, p_time, p_energy
        R[j, R_PARTS + 3], R[j, R_PARTS + 4] = p_fin, p_dnf
        R[j, R_T], R[j, R_X], R[j, R_VS], R[j, R_E] = t1, Y[j, X], Y[j, V_S], Y[j, E_BATT]
        reward[j] = p_prog + p_time + p_energy + p_fin + p_dnf
        done = finished or time_up or early
        term[j] = done
        if done:
            R[j, R_DONE] = 1.0
            R[j, R_FIN] = 1.0 if (finished or not (has_goal or early)) else 0.0
            R[j, R_DNF] = Y[j, FAULT] if crashed else (
                DNF_STOP if missed else (DNF_TIME if dnf else 0.0))
            R[j, R_TEND], R[j, R_XEND], R[j, R_EEND] = t_e, x_e, E_e
    observe(Y, P, task, R, obs)


# --- circuits: the wind, laps, the stop rule and the preview ---------------------------------
@njit(cache=True, inline="always")
def _course_at(course, row, x, task):
    """course[row] at driven distance x, exactly as ``Track.at``: wrapped modulo the lap on a
    closed track, clamped to [0, length] on an open one, linear between grid points."""
    L = task[K_C_LAP]
    if task[K_C_CLOSED] > 0.5:
        s = x % L
    else:
        s = min(max(x, 0.0), L)
    u = s / task[K_C_DS]
    i = min(max(int(math.floor(u)), 0), int(task[K_C_N]) - 2)
    t = u - i
    v0 = course[row, i]
    return v0 + t * (course[row, i + 1] - v0)


@njit(cache=True)
def apply_wind(Y, P, task, R, course):
    """Before a control step: advance every car's gusts and write its head wind into
    P[j, P_V_WIND] from the track heading at its position (``mvm_env.conditions``)."""
    for j in range(Y.shape[0]):
        k = int(R[j, R_K])
        xu, xv = gust_normals(R[j, R_W_SEED], k)
        su, sv = R[j, R_W_SU], R[j, R_W_SV]
        if k == 0:                     # the stationary distribution
            gu, gv = su * xu, sv * xv
        else:
            au, av = R[j, R_W_AU], R[j, R_W_AV]
            gu = au * R[j, R_W_GU] + su * math.sqrt(1.0 - au * au) * xu
            gv = av * R[j, R_W_GV] + sv * math.sqrt(1.0 - av * av) * xv
        R[j, R_W_GU], R[j, R_W_GV] = gu, gv
        eue, eun = R[j, R_W_EE], R[j, R_W_EN]
        along = R[j, R_W_U] + gu
        we = along * eue + gv * (-eun)
        wn = along * eun + gv * eue
        h = _course_at(course, 2, Y[j, X], task)
        c, s = math.cos(h), math.sin(h)
        head = -(we * c + wn * s)
        R[j, R_W_HEAD], R[j, R_W_CROSS] = head, -we * s + wn * c
        P[j, P_V_WIND] = head


@njit(cache=True)
def circuit_step(Y, task, R):
    """After the physics, before ``finish_step``: the stop rule, then laps (with the time and
    energy at the lap line, interpolated inside the step). A car that leaves the stop zone
    of a lap without a full stop in it gets R_MISSED: finish_step ends its race as a DNF."""
    L, laps, cdt = task[K_C_LAP], task[K_LAPS], task[K_CDT]
    has_stop, a, b = task[K_HAS_STOP] > 0.5, task[K_STOP_A], task[K_STOP_B]
    closed = task[K_C_CLOSED] > 0.5
    for j in range(Y.shape[0]):
        x1, v1 = Y[j, X], Y[j, V_S]
        if has_stop and R[j, R_DUE] > 0.5:
            base = R[j, R_DUE_LAP] * L
            if v1 <= STOP_V_TOL and base + a <= x1 <= base + b:
                R[j, R_DUE] = 0.0
                R[j, R_STOPS] += 1.0
            elif x1 > base + b:
                R[j, R_MISSED] = 1.0
        if closed:
            done_laps = min(float(math.floor(x1 / L)), laps)
        else:
            done_laps = laps if x1 >= L else 0.0
        if done_laps > R[j, R_LAP]:
            x0, E0 = R[j, R_X0], R[j, R_E0]
            dx = x1 - x0
            f = (done_laps * L - x0) / dx if dx > 0.0 else 1.0
            R[j, R_TLAP0] = R[j, R_K] * cdt + f * cdt
            R[j, R_ELAP0] = E0 + f * (Y[j, E_BATT] - E0)
            R[j, R_LAP] = done_laps
            if has_stop and R[j, R_MISSED] < 0.5 and done_laps < laps:
                R[j, R_DUE] = 1.0
                R[j, R_DUE_LAP] = done_laps


@njit(cache=True)
def observe_circuit(Y, task, R, course, obs):
    """The circuit formats' entries after the 13 of ``observe`` (which writes those)."""
    L, laps = task[K_C_LAP], task[K_LAPS]
    closed = task[K_C_CLOSED] > 0.5
    for j in range(Y.shape[0]):
        x, o = Y[j, X], obs[j]
        t = R[j, R_K] * task[K_CDT]
        _put(o, task, 13, R[j, R_LAP] / laps)
        _put(o, task, 14, ((x % L) if closed else min(x, L)) / L)
        _put(o, task, 15, (t - R[j, R_TLAP0]) / task[K_T_LAP_S])
        _put(o, task, 16, (Y[j, E_BATT] - R[j, R_ELAP0]) / task[K_E_LAP_S])
        due = R[j, R_DUE] > 0.5
        _put(o, task, 17, 1.0 if due else 0.0)
        _put(o, task, 18, (R[j, R_DUE_LAP] * L + task[K_STOP_A] - x) / L if due else 0.0)
        for i in range(N_PREVIEW):
            s = x + task[K_PREVIEW + i]
            _put(o, task, 19 + i, _course_at(course, 0, s, task) / GRADE_SCALE)
            _put(o, task, 19 + N_PREVIEW + i, _course_at(course, 1, s, task) / KAPPA_SCALE)
        _put(o, task, 19 + 2 * N_PREVIEW, 0.0 if Y[j, FREE] > 0.5 else 1.0)


def reset_circuit_row(R_row, wind, seed: int, control_dt: float, has_stop: bool) -> None:
    """A car's circuit state at the start: the episode's wind and gust seed, the stop due."""
    eu_e, eu_n = wind.mean_vector()
    if wind.speed > 0.0:
        eu_e, eu_n = eu_e / wind.speed, eu_n / wind.speed
    else:                              # calm: the direction still orients the gusts
        a = math.radians(wind.from_deg)
        eu_e, eu_n = -math.sin(a), -math.cos(a)
    R_row[R_W_U], R_row[R_W_EE], R_row[R_W_EN] = wind.speed, eu_e, eu_n
    R_row[R_W_SU], R_row[R_W_SV] = wind.sigma_u, wind.sigma_v
    R_row[R_W_AU] = math.exp(-control_dt / wind.tau_u)
    R_row[R_W_AV] = math.exp(-control_dt / wind.tau_v)
    R_row[R_W_SEED] = float(seed)
    R_row[R_DUE] = 1.0 if has_stop else 0.0


def race_result(R_row, fmt_name: str, circuit: bool = False) -> dict:
    """info["race"] of a finished episode from its race-state row (circuits: + laps done and
    stops made)."""
    E_Wh = float(R_row[R_EEND]) / WH
    dist = float(R_row[R_XEND])
    out = {"finished": bool(R_row[R_FIN] > 0.5), "time": float(R_row[R_TEND]),
           "distance": dist, "energy_Wh": E_Wh,
           "m_per_Wh": dist / E_Wh if E_Wh > 0.0 else 0.0, "format": fmt_name,
           "dnf_reason": dnf_reason(R_row[R_DNF])}
    if circuit:
        out["laps"] = int(R_row[R_LAP])
        out["stops"] = int(R_row[R_STOPS])
    return out


MISSED_STOP = (f"missed stop: left the stop zone without a full stop (v <= {STOP_V_TOL:g} m/s "
               "at the end of a control step)")


def dnf_reason(code) -> str | None:
    """None for a finisher (or a format without a goal that ran its time), else why not."""
    code = float(code)
    if code == 0.0:
        return None
    if code == DNF_TIME:
        return "time limit"
    if code == DNF_STOP:
        return MISSED_STOP
    return FAULT_NAMES.get(int(code), f"fault {int(code)}")


# --- the tables of docs/env.md (tests/test_docs_tables.py keeps the page equal to them) ------
def format_table(control_dt: float = 0.1, version: str = "v3") -> str:
    """The race formats (``FORMATS``) as a Markdown table: id, goal, time limit, budget, ranked
    by. A circuit's limit is the pace rule's on its own track, rounded down to a whole control
    step of ``control_dt`` [s] (the env's default); ``version`` is that of the registered ids."""
    rows = [("id", "goal", "time limit", "budget", "ranked by")]
    for name, f in FORMATS.items():
        c = f.circuit
        if c is None:
            goal = "-" if f.distance is None else f"{f.distance:g} m"
            limit = f"{f.time_limit:g} s"
            if f.min_avg_speed is not None:
                limit += f" ({3.6 * f.min_avg_speed:g} km/h average)"
        else:
            goal = f"{c.laps} lap{'s' if c.laps > 1 else ''} of `{c.track}`"
            if c.stop_zone is not None:
                goal += f", a full stop in {c.stop_zone[0]:g}-{c.stop_zone[1]:g} m every lap"
            n = math.floor(c.laps * c.pace_time / c.pace_laps / control_dt + 1e-9)
            limit = f"{n * control_dt:g} s " + (
                f"({c.pace_time / 60:g} min)" if c.laps == c.pace_laps else
                f"({c.pace_time:g} s x {c.laps}/{c.pace_laps}, rounded down to the "
                f"{control_dt:g} s step)")
        budget = "-" if f.energy_budget_Wh is None else \
            f"{f.energy_budget_Wh:g} Wh (supply cut when spent)"
        ranked = {"time": f"time to {goal} (least)", "distance": "distance (most)",
                  "energy": "battery energy to finish (least)"}[f.ranking]
        if c is not None and c.stop_zone is not None:
            ranked += "; late or a missed stop = DNF"
        elif f.distance is not None or c is not None:
            ranked += "; late = DNF"
        rows.append((f"{name}-{version}", goal, limit, budget, ranked))
    return _markdown(rows)


def observation_table() -> str:
    """The observation as a Markdown table: #, name, meaning, min, max, scale, unit (physical
    value = obs x scale): the 13 entries of every format, then the circuit formats' own.
    The current's and the motor speed's scales are given for the default car."""
    from .params import CarParams     # the default car's numbers; only this helper needs them

    car = CarParams()
    R_total = car.motor.R_s + car.motor.R_r + car.battery.R_batt + car.battery.R_wire
    I_s = car.battery.V_batt / R_total
    om_s = car.powertrain.i12 * V_SCALE / car.tyre.R
    E_ref = ", ".join(f"{n} {f.E_ref_Wh:g} Wh" for n, f in FORMATS.items()
                      if f.circuit is None and f.energy_budget_Wh is None)
    lap_Wh = Circuit().E_ref_lap_Wh
    text = {
        "v": ("speed", f"{V_SCALE:g} m/s"),
        "x": ("distance covered", f"goal D, else x_ref ({FORMATS['TimeTrial'].x_ref:g} m)"),
        "x_remaining": ("D - x (0 without a goal)", "as x"),
        "t": ("time elapsed", "time limit T"),
        "t_remaining": ("T - t", "T"),
        "I": ("motor current", f"V_batt / R_total ({I_s:.0f} A)"),
        "omega_motor": ("motor speed (i12 omega_b; a free rotor: its own)",
                        f"i12 x {V_SCALE:g} m/s / R ({om_s:.0f} rad/s)"),
        "slip_b": ("rear (driven) wheel slip", "1"),
        "slip_f": ("front wheel slip", "1"),
        "E_used": ("battery energy drawn",
                   f"budget, else E_ref ({E_ref}; circuits {lap_Wh:g} Wh a lap)"),
        "E_remaining": ("budget - E_used (0 without a budget)", "budget"),
        "a_voltage": ("last action[0] (clipped)", "1"),
        "a_brake": ("last action[1] (clipped)", "1"),
        "lap": ("laps completed", "laps"),
        "s_lap": ("distance into the lap", "lap length L"),
        "t_lap": ("time since the lap line", "T / laps"),
        "E_lap": ("battery energy drawn since the lap line", f"E_ref / laps ({lap_Wh:g} Wh)"),
        "stop_due": ("a stop still required on this lap (1)", "1"),
        "d_stop": ("stop zone start - position while a stop is due, else 0", "L"),
        "coupled": ("the rotor drives the wheels (1); 0 while a freewheel has decoupled it", "1"),
    }
    for d in PREVIEW_M:
        text[f"grade_{d:g}m"] = (f"road grade {d:g} m ahead", f"{GRADE_SCALE:g}")
        text[f"kappa_{d:g}m"] = (f"curvature (> 0 left) {d:g} m ahead",
                                 f"{KAPPA_SCALE:g} (radius {1 / KAPPA_SCALE:g} m)")
    rows = [("#", "name", "meaning", "min", "max", "scale", "unit")]
    for i, name in enumerate(CIRCUIT_OBS_NAMES):
        meaning, scale = text[name]
        rows.append((str(i), name, meaning, f"{CIRCUIT_OBS_LOW[i]:g}", f"{CIRCUIT_OBS_HIGH[i]:g}",
                     scale, CIRCUIT_OBS_UNITS[i]))
    return _markdown(rows)


def _markdown(rows) -> str:
    lines = ["| " + " | ".join(r) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("---" for _ in rows[0]) + "|")
    return "\n".join(lines)
