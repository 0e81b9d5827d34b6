"""Accuracy and speed of the RK4 core against Radau over whole races.

Every scenario is a piecewise-constant control schedule, one (V, M_brake) per control interval
of CONTROL_DT = 0.1 s, run through ``mvm_env.simulate`` (record_dt = control_dt) at each
integrator setting: a fixed step (``dt=<float>``) or ``dt=None`` ("adaptive": a step chosen
per control period). Each run is compared
on the control grid with a Radau reference of the same compiled right-hand side
(``mvm_env.physics.evaluate``):

    max|dv|       max over the samples of |v - v_ref|                      [m/s]  (<= 1e-6)
    dE/E end      |E_batt - E_ref| / E_ref at the end                      [-]
    max dE/E      max over the samples t > 0 of |E_batt - E_ref| / E_ref(t) [-]   (<= 1e-6)
    max|dx|       max over the samples of |x - x_ref|                      [m]

with the number of RK4 steps (``tel.n_steps`` if simulate exposes it, else duration / dt),
the wall time of the simulate call (best of --repeats, interleaved over the settings, after
a warm-up call so numba's compile time is left out) and the speed against the fixed 2e-4 s
step timed side by side in the same run.

    .venv/bin/python benchmarks/bench_accuracy.py                          # everything
    .venv/bin/python benchmarks/bench_accuracy.py --scenarios cruise,track --dts 2e-4,adaptive
    .venv/bin/python benchmarks/bench_accuracy.py --list                   # the scenarios

Reference: scipy's Radau over (x, v, omega_f, omega_b, I, E_batt), E_batt integrating the
E_BATT component of dy/dt (P_batt = V I; the energies do not feed back), atol = rtol x
(1 m, 0.1 m/s, 0.4 rad/s, 0.4 rad/s, 1 A, 1 J), a central-difference Jacobian (the x column
only on a track: nothing else depends on x). It restarts at every change of the controls;
between changes one solver runs on and stops exactly on every sample (t_bound moved along,
so samples are step ends, not interpolated). A launch from exact rest integrates its first
millisecond (current rise, both wheels released from their Coulomb holds) separately with
steps <= 10 us. The reference is computed twice, at --rtol and at rtol / 10: runs are
compared with the tighter one, and the difference of the two is reported as its error floor
(an upper estimate). No scenario comes to rest (braking ends at v ~ 0.5 m/s), where the
RHS switches (Coulomb holds) and Radau's error control would not be meaningful. References
are cached under --out/reference, keyed by the scenario, a hash of the car (the packed
parameter and table arrays, road included), the schedule, the reference settings and the
sources of mvm_env/physics/*.py: a physics change recomputes them.

Stiffness: at N_PROBES states of each phase (from the reference), the eigenvalues of a
central-difference Jacobian of (v, omega_f, omega_b, I) (x left out; states held at rest
left out, as in agents.design.step_size_study.stiffness). dt_2.6 = 2.6 / max|lambda| over the
damped modes (Re < 0) is the RK4 step limit used for the per-period step; dt_ray is the exact
limit along each eigenvalue's ray (|R(h lambda)| = 1). Modes with Re > 0 (the wheel spin's
physical instability) are reported as the growth rate.

Phase-local errors: each phase after the first is also rerun on its own from the reference
state at its start, so its own error shows without what the launch carried in.

Timing: the settings are timed in interleaved rounds, each at least --repeats times and more
(up to --max-repeats) until its calls add up to --min-time, as the machine is shared; both
the wall and the CPU time (time.process_time) are kept, best of each.

Outputs in --out: accuracy.md (the tables) and accuracy.json (every number).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import platform
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import mvm_env
from mvm_env import CarParams, simulate
from mvm_env.physics import N_STATE, evaluate, pack
from mvm_env.physics import layout as L

CONTROL_DT = 0.1            # [s] one (V, M_brake) per interval
BASELINE_DT = 2e-4          # [s] the fixed step the speed ratios are against
DEFAULT_DTS = "2e-4,1e-4,5e-4,1e-3,adaptive"
RTOL = 1e-10                # Radau; the reference proper is at RTOL / 10
T_SPLIT = 1e-3              # [s] a launch from rest integrates [0, T_SPLIT] on its own
FIRST_MAX_STEP = 1e-5       # [s] Radau's step cap on [0, T_SPLIT]
STATES = ("x", "v", "omega_f", "omega_b", "I", "E_batt")
IDX = (L.X, L.V_S, L.OMEGA_F, L.OMEGA_B, L.I_M, L.E_BATT)   # into the full state vector
SCALE = np.array([1.0, 0.1, 0.4, 0.4, 1.0, 1.0])            # atol = rtol * SCALE
V_TOL, E_TOL = 1e-6, 1e-6   # the accuracy targets: [m/s] and relative
RK4_LIMIT = 2.6             # |h lambda| for a damped mode
N_PROBES = 20               # stiffness samples per phase
V_REST = 0.1                # [m/s] a reference slower than this is near the Coulomb holds
REF_VERSION = "bench_accuracy-ref-1"   # bump when the reference algorithm changes


# ---------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------
@dataclass
class Scenario:
    name: str
    what: str
    V: np.ndarray                    # [V] per control interval
    M: np.ndarray                    # [N*m] per control interval
    params: CarParams
    track: str | None = None         # builtin track name
    phases: tuple = ()               # ((kind, t0, t1), ...) for the stiffness probes
    tags: tuple = ()                 # "cruise-dominated" / "launch": which speed target applies

    @property
    def n_ctrl(self):
        return len(self.V)

    @property
    def duration(self):
        return self.n_ctrl * CONTROL_DT

    def controls_at(self, t):
        c = min(int(math.floor(t / CONTROL_DT + 1e-9)), self.n_ctrl - 1)
        return float(self.V[c]), float(self.M[c])


def _n(seconds):
    return int(round(seconds / CONTROL_DT))


def scenarios():
    """The scenarios by name (default car unless stated, V_batt = 50.9 V)."""
    car = CarParams()
    Vb = car.battery.V_batt
    out = {}

    def add(name, what, parts, params=car, track=None, phases=(), tags=()):
        V = np.concatenate([np.full(_n(d), v) if np.ndim(v) == 0 else np.asarray(v, float)
                            for d, v, _ in parts])
        M = np.concatenate([np.full(_n(d), m) if np.ndim(m) == 0 else np.asarray(m, float)
                            for d, _, m in parts])
        out[name] = Scenario(name, what, V, M, params, track, phases, tags)

    add("launch_spin", "i12 = 8, full voltage 20 s from rest (wheel spin at launch)",
        [(20.0, Vb, 0.0)], params=car.replace(i12=8.0), phases=(("launch", 0.0, 20.0),),
        tags=("launch",))
    add("cruise", "launch 4 s at full voltage, then 17.3 V for 140 s (Eco-like, ~1.07 km)",
        [(4.0, Vb, 0.0), (140.0, 17.3, 0.0)],
        phases=(("launch", 0.0, 4.0), ("cruise", 4.0, 144.0)), tags=("cruise-dominated",))
    add("coast", "launch 10 s at full voltage, then V = 0 for 20 s",
        [(10.0, Vb, 0.0), (20.0, 0.0, 0.0)],
        phases=(("launch", 0.0, 10.0), ("coast", 10.0, 30.0)))
    add("braking", "launch 10 s, then V = 0 and 300 N*m to v ~ 0.43 m/s (2.8 s)",
        [(10.0, Vb, 0.0), (2.8, 0.0, 300.0)],
        phases=(("launch", 0.0, 10.0), ("braking", 10.0, 12.8)))
    add("braking_mod", "launch 10 s, then V = 0 and 100 N*m to v ~ 0.57 m/s (7.4 s)",
        [(10.0, Vb, 0.0), (7.4, 0.0, 100.0)],
        phases=(("launch", 0.0, 10.0), ("braking", 10.0, 17.4)))
    add("track", "silesia_ring_2025, one lap: 3 s at full voltage, then 15 V (~23 km/h), 205 s",
        [(3.0, Vb, 0.0), (202.0, 15.0, 0.0)], track="silesia_ring_2025",
        phases=(("launch", 0.0, 3.0), ("track", 3.0, 205.0)), tags=("cruise-dominated",))
    pulse = np.resize(np.r_[np.full(_n(1.0), Vb), np.zeros(_n(5.0))], _n(164.0))
    add("track_pg", "silesia_ring_2025, one lap pulse-and-glide: 3 s at full voltage, then "
        "1 s full / 5 s zero, 167 s (~29 km/h)",
        [(3.0, Vb, 0.0), (164.0, pulse, 0.0)], track="silesia_ring_2025",
        phases=(("launch", 0.0, 3.0), ("track", 3.0, 167.0)), tags=("cruise-dominated",))
    rng = np.random.default_rng(9)
    n = _n(22.0)
    Vr = rng.uniform(0.0, Vb, n)
    Mr = np.where(rng.random(n) < 0.15, rng.uniform(0.0, 200.0, n), 0.0)
    Vr[Mr > 0] = 0.0
    add("random", "launch 3 s at full voltage, then 22 s of seeded random controls (seed 9): "
        "V ~ U(0, V_batt) per interval, or with p = 0.15 V = 0 and M ~ U(0, 200) N*m",
        [(3.0, Vb, 0.0), (22.0, Vr, Mr)],
        phases=(("launch", 0.0, 3.0), ("random", 3.0, 25.0)))
    return out


def probe_times(sc):
    """N_PROBES stiffness samples per phase: log-spaced from 0.1 ms in a launch from rest,
    plus 12 on 1-20 ms (its stiffest point, at the front wheels' release, is near 2 ms: a
    scan every 20 us finds 2.6/|lambda| = 1.40e-3 s at 2.24 ms); uniform elsewhere."""
    t = []
    for kind, t0, t1 in sc.phases:
        if kind == "launch" and t0 == 0.0:
            t.append(np.geomspace(1e-4, t1 - 1e-3, N_PROBES))
            t.append(np.geomspace(1e-3, 2e-2, 12))   # the front wheels' release (~2 ms)
        else:
            t.append(np.linspace(t0 + 1e-3, t1 - 1e-3, N_PROBES))
    return np.unique(np.round(np.concatenate(t), 9)) if t else np.zeros(0)


def _track(sc):
    if sc.track is None:
        return None
    from mvm_env.track import get_track
    return get_track(sc.track)


# ---------------------------------------------------------------------------------------------
# Radau reference
# ---------------------------------------------------------------------------------------------
#: the integrator's own files: the Radau reference does not depend on them
_INTEGRATOR_FILES = ("integrate.py", "rk4.py", "step_size.py", "audit.py")


def physics_sources_hash():
    """Hash of the right-hand side's sources (the references' cache key)."""
    here = Path(mvm_env.physics.__file__).parent
    h = hashlib.sha256()
    for f in sorted(here.glob("*.py")):
        if f.name not in _INTEGRATOR_FILES:
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def reference_key(sc, rtol):
    p, tab = pack(sc.params, track=_track(sc))
    h = hashlib.sha256()
    for part in (REF_VERSION, sc.name, repr(sc.params), sc.track or "", repr(CONTROL_DT),
                 repr(rtol), repr(T_SPLIT), repr(FIRST_MAX_STEP), repr(SCALE.tolist()),
                 physics_sources_hash()):
        h.update(str(part).encode() + b"\0")
    for a in (p, tab, sc.V, sc.M, probe_times(sc)):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()[:16]


def _rhs6(p, tab, V, M, with_x):
    """f(t, y6) and a central-difference Jacobian on (x, v, omega_f, omega_b, I, E_batt)."""
    buf = np.zeros(N_STATE)
    idx = list(IDX)
    count = [0]

    def f(t, y):
        count[0] += 1
        buf[idx] = y
        return evaluate(buf, V, M, p, tab)[0][idx]

    def jac(t, y):
        J = np.zeros((6, 6))            # the E_batt column stays zero: nothing depends on it
        for j in range(0 if with_x else 1, 5):
            h = 1e-7 * max(abs(y[j]), SCALE[j])
            e = np.zeros(6)
            e[j] = h
            J[:, j] = (f(t, y + e) - f(t, y - e)) / (2.0 * h)
        return J

    return f, jac, count


def radau_reference(sc, rtol):
    """Radau over the schedule: {'t', 'Y' (n_ctrl + 1, 6), 't_probe', 'Y_probe', stats}."""
    from scipy.integrate import Radau

    track = _track(sc)
    p, tab = pack(sc.params, track=track)
    with_x = track is not None and not track.flat
    grid = np.arange(sc.n_ctrl + 1) * CONTROL_DT
    probes = probe_times(sc)
    # restarts: every change of the controls (and the end of a launch's first millisecond)
    changes = [0] + [c for c in range(1, sc.n_ctrl)
                     if sc.V[c] != sc.V[c - 1] or sc.M[c] != sc.M[c - 1]]
    restarts = [(c * CONTROL_DT, c) for c in changes] + [(T_SPLIT, 0)]
    restarts.sort()
    stops = np.unique(np.concatenate([grid[1:], probes, [T_SPLIT]]))
    y = np.zeros(6)
    values = {0.0: y.copy()}
    n_steps, n_jev, n_rhs = 0, 0, 0
    start = time.perf_counter()
    for k, (t0, c) in enumerate(restarts):
        t1 = restarts[k + 1][0] if k + 1 < len(restarts) else sc.duration
        f, jac, count = _rhs6(p, tab, float(sc.V[c]), float(sc.M[c]), with_x)
        first = t0 == 0.0
        seg_stops = stops[(stops > t0 + 1e-12) & (stops <= t1 + 1e-12)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            solver = Radau(f, t0, y, float(seg_stops[0]), rtol=rtol, atol=rtol * SCALE,
                           jac=jac, max_step=FIRST_MAX_STEP if first else np.inf,
                           first_step=1e-8 if first else None)
            for s in seg_stops:
                solver.t_bound = float(s)
                solver.status = "running"
                while solver.status == "running":
                    msg = solver.step()
                    n_steps += 1
                if solver.status != "finished":
                    raise RuntimeError(f"{sc.name}: Radau failed at t = {solver.t:.6f} s "
                                       f"(rtol {rtol:g}): {msg}")
                values[round(float(s), 9)] = solver.y.copy()
        n_jev += solver.njev
        n_rhs += count[0]
        y = solver.y.copy()
    Y = np.array([values[round(float(t), 9)] for t in grid])
    Yp = np.array([values[round(float(t), 9)] for t in probes]).reshape(-1, 6)
    return dict(t=grid, Y=Y, t_probe=probes, Y_probe=Yp, rtol=rtol, n_steps=n_steps,
                n_rhs=n_rhs, n_jev=n_jev, n_restarts=len(restarts),
                seconds=time.perf_counter() - start)


def cached_reference(sc, rtol, cache_dir, say):
    key = reference_key(sc, rtol)
    path = Path(cache_dir) / f"{sc.name}-rtol{rtol:g}-{key}.npz"
    if path.exists():
        with np.load(path) as z:
            ref = {k: z[k] for k in z.files}
        ref = {k: (v.item() if v.ndim == 0 else v) for k, v in ref.items()}
        ref["cached"] = True
        return ref
    say(f"  Radau {sc.name} rtol {rtol:g} ...")
    ref = radau_reference(sc, rtol)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **ref)
    tmp.replace(path)
    say(f"    {ref['n_steps']} steps, {ref['n_rhs']} RHS calls, {ref['seconds']:.1f} s")
    ref["cached"] = False
    return ref


def reference_floor(loose, tight):
    """|loose - tight| on the grid: an upper estimate of the tight reference's error."""
    d = np.abs(loose["Y"] - tight["Y"])
    E = tight["Y"][:, 5]
    pos = E > 0
    return dict(dx=float(d[:, 0].max()), dv=float(d[:, 1].max()), domega_f=float(d[:, 2].max()),
                domega_b=float(d[:, 3].max()), dI=float(d[:, 4].max()),
                dE_end=float(d[-1, 5] / E[-1]) if E[-1] > 0 else math.nan,
                dE_max=float(np.max(d[pos, 5] / E[pos])) if pos.any() else math.nan)


# ---------------------------------------------------------------------------------------------
# RK4 runs through simulate
# ---------------------------------------------------------------------------------------------
def parse_dts(text):
    out = []
    for s in text.split(","):
        s = s.strip().lower()
        if not s:
            continue
        out.append(None if s in ("adaptive", "none", "auto") else float(s))
    return out


def label(dt):
    return "adaptive" if dt is None else f"{dt:g}"


@dataclass
class Run:
    dt: float | None
    error: str | None = None
    n_steps: int | None = None
    n_steps_source: str = ""           # "tel.n_steps", "duration/dt", "bitwise = fixed 2e-4"
    steps_per_period: tuple | None = None   # (min, mean, max) over the control periods
    wall: list = field(default_factory=list)
    cpu: list = field(default_factory=list)
    errors: dict = field(default_factory=dict)
    local: dict = field(default_factory=dict)   # phase-local errors (phase_local)
    states: np.ndarray | None = None   # kept to compare with the baseline, not written

    @property
    def best_wall(self):
        return min(self.wall) if self.wall else math.nan

    @property
    def best_cpu(self):
        return min(self.cpu) if self.cpu else math.nan


def _call(sc, dt, track):
    return simulate(sc.duration, sc.V, sc.M, params=sc.params, dt=dt, control_dt=CONTROL_DT,
                    record_dt=CONTROL_DT, track=track)


def compare(tel, ref, phases=()):
    """Errors of a run's telemetry against the reference on the control grid; per phase,
    max|dv| over the phase's samples (errors carry over from the phases before)."""
    t = np.asarray(tel.t, float)
    if len(t) != len(ref["t"]) or np.max(np.abs(t - ref["t"])) > 1e-6:
        raise RuntimeError(f"telemetry grid ({len(t)} samples, t_end = {t[-1]:g} s) is not the "
                           f"control grid ({len(ref['t'])} samples)")
    Yr = ref["Y"]
    E, Er = np.asarray(tel.E_batt, float), Yr[:, 5]
    pos = Er > 0
    dE = np.abs(E - Er)
    dv = np.abs(tel.v - Yr[:, 1])
    per_phase = {}
    for kind, t0, t1 in phases:
        m = (t > t0 + 1e-9) & (t <= t1 + 1e-9)
        if m.any():
            per_phase[f"{kind} {t0:g}-{t1:g} s"] = float(np.max(dv[m]))
    return dict(dv=float(np.max(dv)), t_dv=float(t[int(np.argmax(dv))]), dv_phase=per_phase,
                dx=float(np.max(np.abs(tel.x - Yr[:, 0]))),
                domega_f=float(np.max(np.abs(tel.omega_f - Yr[:, 2]))),
                domega_b=float(np.max(np.abs(tel.omega_b - Yr[:, 3]))),
                dI=float(np.max(np.abs(tel.I - Yr[:, 4]))),
                dE_end=float(dE[-1] / Er[-1]) if Er[-1] > 0 else math.nan,
                dE_max=float(np.max(dE[pos] / Er[pos])) if pos.any() else math.nan,
                t_dE=float(t[pos][int(np.argmax(dE[pos] / Er[pos]))]) if pos.any() else math.nan,
                E_end=float(Er[-1]), v_end=float(Yr[-1, 1]), x_end=float(Yr[-1, 0]))


def _telemetry_steps(tel, sc, dt, r):
    ns = getattr(tel, "n_steps", None)
    if ns is not None:
        arr = np.atleast_1d(np.asarray(ns))
        r.n_steps, r.n_steps_source = int(arr.sum()), "tel.n_steps"
        if arr.size == sc.n_ctrl:
            r.steps_per_period = (int(arr.min()), float(arr.mean()), int(arr.max()))
    elif dt is not None:
        r.n_steps, r.n_steps_source = int(round(sc.duration / dt)), "duration/dt"


def phase_local(sc, dt, ref, track):
    """Each phase after the first rerun on its own from the reference state at its start:
    {phase: {dv, dx, dE}} with the error of that phase alone (no carry-over from before)."""
    out = {}
    for kind, t0, t1 in sc.phases:
        if t0 <= 0.0:
            continue
        c0, c1 = _n(t0), _n(t1)
        y0 = np.zeros(N_STATE)
        y0[list(IDX)] = ref["Y"][c0]
        key = f"{kind} {t0:g}-{t1:g} s"
        try:
            tel = simulate((c1 - c0) * CONTROL_DT, sc.V[c0:c1], sc.M[c0:c1], params=sc.params,
                           dt=dt, control_dt=CONTROL_DT, record_dt=CONTROL_DT, y0=y0,
                           track=track)
            Yr = ref["Y"][c0:c1 + 1]
            if len(tel.t) != len(Yr):
                raise RuntimeError(f"{len(tel.t)} samples, expected {len(Yr)}")
            Er = Yr[:, 5]
            out[key] = dict(dv=float(np.max(np.abs(tel.v - Yr[:, 1]))),
                            dx=float(np.max(np.abs(tel.x - Yr[:, 0]))),
                            dE=float(np.max(np.abs(tel.E_batt - Er)[1:] / Er[1:]))
                            if Er[-1] > 0 else math.nan)
        except Exception as e:
            out[key] = dict(error=f"{type(e).__name__}: {e}")
    return out


def run_scenario(sc, dts, ref, repeats, min_time, max_repeats, local=True):
    """Every setting once (warm-up and the accuracy), the phase-local reruns, then the timed
    calls: interleaved rounds over the settings, each setting at least `repeats` times and
    more (up to max_repeats) until its calls add up to min_time seconds."""
    track = _track(sc)
    runs = []
    for dt in dts:
        r = Run(dt)
        try:
            tel = _call(sc, dt, track)
        except Exception as e:          # PhysicsError, a dt that does not divide, ...
            r.error = f"{type(e).__name__}: {e}"
            runs.append(r)
            continue
        r.states = np.asarray(tel.states, float)
        _telemetry_steps(tel, sc, dt, r)
        try:
            r.errors = compare(tel, ref, sc.phases)
        except Exception as e:
            r.error = f"{type(e).__name__}: {e}"
        if local:
            r.local = phase_local(sc, dt, ref, track)
        runs.append(r)
    # a dt=None run that is bitwise the fixed-step baseline (today's simulate) took its steps
    base = next((r for r in runs if r.dt == BASELINE_DT and r.states is not None), None)
    for r in runs:
        if (r.dt is None and r.n_steps is None and base is not None and r.states is not None
                and r.states.shape == base.states.shape
                and np.array_equal(r.states, base.states)):
            r.n_steps = base.n_steps
            r.n_steps_source = f"bitwise = fixed {BASELINE_DT:g}"
        if r.n_steps is not None and r.steps_per_period is None:
            r.steps_per_period = (None, r.n_steps / sc.n_ctrl, None)
    ok = [r for r in runs if r.states is not None]
    while True:
        todo = [r for r in ok if len(r.wall) < repeats
                or (sum(r.wall) < min_time and len(r.wall) < max_repeats)]
        if not todo:
            break
        for r in todo:
            w0, c0 = time.perf_counter(), time.process_time()
            _call(sc, r.dt, track)
            r.wall.append(time.perf_counter() - w0)
            r.cpu.append(time.process_time() - c0)
    for r in runs:
        r.states = None
    return runs


# ---------------------------------------------------------------------------------------------
# stiffness
# ---------------------------------------------------------------------------------------------
def rk4_amplification(z):
    return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)


def rk4_ray_limit(lam):
    """Largest h with |R(h lam)| <= 1 along lam's ray (Re lam < 0; inf otherwise)."""
    lam = complex(lam)
    if lam.real >= 0:
        return math.inf
    lo, hi = 0.0, 4.0 / abs(lam)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rk4_amplification(mid * lam) <= 1.0 else (lo, mid)
    return lo


def jacobian4(y6, V, M, p, tab):
    """Central-difference Jacobian of (v, omega_f, omega_b, I) at the state y6."""
    buf = np.zeros(N_STATE)
    idx4 = [L.V_S, L.OMEGA_F, L.OMEGA_B, L.I_M]
    J = np.zeros((4, 4))
    for j, k in enumerate(idx4):
        h = 1e-7 * max(abs(y6[j + 1]), SCALE[j + 1])
        for sgn in (1.0, -1.0):
            buf[:] = 0.0
            buf[list(IDX)] = y6
            buf[k] += sgn * h
            J[:, j] += sgn * evaluate(buf, V, M, p, tab)[0][idx4] / (2.0 * h)
    return J


def stiffness(sc, ref):
    """Per phase: min over the probes of 2.6 / max|lambda| (damped modes) and the ray limit."""
    p, tab = pack(sc.params, track=_track(sc))
    t_all, Y_all = np.asarray(ref["t_probe"]), np.asarray(ref["Y_probe"])
    out = []
    for kind, t0, t1 in sc.phases:
        m = (t_all >= t0) & (t_all <= t1)
        best = None
        growth, lims, ray_min = 0.0, [], math.inf
        for t, y in zip(t_all[m], Y_all[m]):
            V, M = sc.controls_at(t)
            J = jacobian4(y, V, M, p, tab)
            active = np.nonzero(y[1:5] > 2e-7 * SCALE[1:5])[0]   # held states left out
            if active.size == 0:
                continue
            lam = np.linalg.eigvals(J[np.ix_(active, active)])
            damped = lam[lam.real < 0]
            growth = max(growth, float(np.max(lam.real)))
            if damped.size == 0:
                continue
            k = int(np.argmax(np.abs(damped)))
            lim = RK4_LIMIT / abs(damped[k])
            ray = min(rk4_ray_limit(z) for z in damped)
            lims.append(lim)
            if best is None or lim < best["dt_2.6"]:
                best = {"dt_2.6": lim, "t": float(t), "v": float(y[1]), "I": float(y[4]),
                        "lam": [float(damped[k].real), float(damped[k].imag)],
                        "dt_ray": ray}
            ray_min = min(ray_min, ray)
        row = {"scenario": sc.name, "phase": kind, "t0": t0, "t1": t1,
               "n_probes": int(m.sum()), "growth": growth}
        if best is not None:
            row.update(best)
            row["dt_ray_min"] = ray_min
            row["dt_2.6_median"] = float(np.median(lims))
            row["dt_2.6_max"] = float(np.max(lims))
        out.append(row)
    return out


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------
def _f(x, spec=".2e"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x, spec)


def _beyond_limit(dt, stiff):
    """The phases whose smallest RK4 ray limit dt exceeds."""
    if dt is None:
        return ""
    return ", ".join(f"{r['phase']} ({r['dt_ray_min']:.1e})" for r in stiff
                     if "dt_ray_min" in r and dt > r["dt_ray_min"])


def scenario_table(sc, runs, floor, stiff=()):
    base = next((r for r in runs if r.dt == BASELINE_DT and r.wall), None)
    lines = [f"### {sc.name}: {sc.what}\n",
             f"{sc.duration:g} s, {sc.n_ctrl} control periods; reference floor: "
             f"max|dv| {_f(floor['dv'])} m/s, max|dx| {_f(floor['dx'])} m, "
             f"max dE/E {_f(floor['dE_max'])}\n",
             "| dt [s] | RK4 steps | steps/period | wall [s] | cpu [s] | speed vs 2e-4 (wall, cpu) "
             "| max\\|dv\\| [m/s] | at t [s] | max\\|dx\\| [m] | dE/E end | max dE/E | at t [s] "
             "| <= 1e-6 (v, E) | max\\|dv\\| by phase | dt > RK4 limit in |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        if r.error:
            lines.append(f"| {label(r.dt)} | — | — | — | — | — | {r.error[:90]} | | | | | | no "
                         f"| | {_beyond_limit(r.dt, stiff)} |")
            continue
        e = r.errors
        spp = r.steps_per_period
        spp_s = "—" if spp is None else (
            f"{spp[1]:.0f}" if spp[0] is None else f"{spp[0]}–{spp[2]} (mean {spp[1]:.1f})")
        ns = "—" if r.n_steps is None else f"{r.n_steps:,}"
        if r.n_steps_source and r.n_steps_source != "duration/dt":
            ns += f" ({r.n_steps_source})"
        sw = base.best_wall / r.best_wall if base else math.nan
        sc_ = base.best_cpu / r.best_cpu if base else math.nan
        ok = e["dv"] <= V_TOL and e["dE_max"] <= E_TOL
        phases = ", ".join(f"{k.split()[0]} {v:.1e}" for k, v in e["dv_phase"].items())
        lines.append(f"| {label(r.dt)} | {ns} | {spp_s} | {r.best_wall:.3f} | {r.best_cpu:.3f} "
                     f"| {_f(sw, '.2f')}, {_f(sc_, '.2f')} | {_f(e['dv'])} | {e['t_dv']:.1f} "
                     f"| {_f(e['dx'])} | {_f(e['dE_end'])} | {_f(e['dE_max'])} "
                     f"| {_f(e['t_dE'], '.1f')} | {'yes' if ok else 'no'} | {phases} "
                     f"| {_beyond_limit(r.dt, stiff)} |")
    return "\n".join(lines)


def local_table(results, dts):
    """Phase-local max|dv| (each phase rerun from the reference state at its start)."""
    lines = ["| scenario | phase | " + " | ".join(label(d) for d in dts) + " |",
             "|---|---" + "|---" * len(dts) + "|"]
    for name, res in results.items():
        sc = res["scenario"]
        by = {label(r.dt): r for r in res["runs"]}
        for kind, t0, t1 in sc.phases:
            if t0 <= 0:
                continue
            key = f"{kind} {t0:g}-{t1:g} s"
            cells = []
            for d in dts:
                r = by.get(label(d))
                v = None if r is None else r.local.get(key)
                if v is None:
                    cells.append("—")
                elif "error" in v:
                    cells.append("fails")
                else:
                    star = "" if v["dv"] <= V_TOL and not v["dE"] > E_TOL else " *"
                    cells.append(f"{v['dv']:.1e} / {_f(v['dE'], '.1e')}{star}")
            lines.append(f"| {name} | {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_table(results, dts):
    head = "| scenario | " + " | ".join(label(d) for d in dts) + " |"
    lines = ["max|dv| [m/s] / max dE/E per setting (* = misses 1e-6):\n", head,
             "|---" * (len(dts) + 1) + "|"]
    for name, res in results.items():
        cells = []
        by = {label(r.dt): r for r in res["runs"]}
        for d in dts:
            r = by.get(label(d))
            if r is None or r.error:
                cells.append("fails" if r is not None else "—")
                continue
            e = r.errors
            star = "" if (e["dv"] <= V_TOL and e["dE_max"] <= E_TOL) else " *"
            cells.append(f"{e['dv']:.1e} / {e['dE_max']:.1e}{star}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets_table(results):
    """The targets for dt=None: accuracy everywhere; speed >= 5x the fixed 2e-4 s step on
    cruise-dominated races, >= 1x (no slower) on launch races."""
    lines = ["| scenario | kind | dt=None RK4 steps | speed vs 2e-4 (wall, cpu) "
             "| max\\|dv\\| [m/s] | max dE/E | accuracy | speed target | speed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, res in results.items():
        sc = res["scenario"]
        r = next((r for r in res["runs"] if r.dt is None), None)
        base = next((r for r in res["runs"] if r.dt == BASELINE_DT and r.wall), None)
        if r is None:
            continue
        kind = ", ".join(sc.tags) or "—"
        need = 5.0 if "cruise-dominated" in sc.tags else (1.0 if "launch" in sc.tags else None)
        if r.error or not r.wall or base is None:
            lines.append(f"| {name} | {kind} | — | — | {(r.error or '')[:60]} | | no | "
                         f"{_f(need, 'g')} | — |")
            continue
        sw, sc_ = base.best_wall / r.best_wall, base.best_cpu / r.best_cpu
        e = r.errors
        acc = e["dv"] <= V_TOL and e["dE_max"] <= E_TOL
        speed = "—" if need is None else ("yes" if min(sw, sc_) >= need else
                                          ("no" if max(sw, sc_) < need else "borderline"))
        ns = "—" if r.n_steps is None else f"{r.n_steps:,}"
        lines.append(f"| {name} | {kind} | {ns} | {sw:.2f}, {sc_:.2f} | {_f(e['dv'])} "
                     f"| {_f(e['dE_max'])} | {'yes' if acc else 'no'} "
                     f"| {'—' if need is None else f'>= {need:g}'} | {speed} |")
    return "\n".join(lines)


def floor_table(results):
    lines = ["| scenario | Radau steps (rtol, rtol/10) | restarts | seconds | floor max\\|dv\\| "
             "[m/s] | max\\|dx\\| [m] | max\\|dI\\| [A] | max dE/E | v_min ref [m/s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, res in results.items():
        lo, ti, fl = res["ref_loose"], res["ref"], res["floor"]
        vmin = float(np.min(ti["Y"][_n(0.5):, 1])) if len(ti["Y"]) > _n(0.5) else math.nan
        sec = "cached" if lo.get("cached") and ti.get("cached") else \
            f"{lo['seconds'] + ti['seconds']:.0f}"
        lines.append(f"| {name} | {lo['n_steps']:,}, {ti['n_steps']:,} | {ti['n_restarts']} "
                     f"| {sec} | {_f(fl['dv'])} | {_f(fl['dx'])} | {_f(fl['dI'])} "
                     f"| {_f(fl['dE_max'])} | {vmin:.3f} |")
    return "\n".join(lines)


def stiffness_table(rows):
    lines = ["| scenario | phase | probes | min 2.6/\\|lambda\\| [s] | at t [s] | v [m/s] "
             "| lambda [1/s] | ray limit there [s] | min ray limit [s] "
             "| median 2.6/\\|lambda\\| [s] | max 2.6/\\|lambda\\| [s] | max Re lambda [1/s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "dt_2.6" not in r:
            lines.append(f"| {r['scenario']} | {r['phase']} | {r['n_probes']} | — |||||||")
            continue
        lam = r["lam"]
        lines.append(f"| {r['scenario']} | {r['phase']} | {r['n_probes']} | {r['dt_2.6']:.2e} "
                     f"| {r['t']:.4g} | {r['v']:.3f} | {lam[0]:.0f}{lam[1]:+.0f}j "
                     f"| {r['dt_ray']:.2e} | {r['dt_ray_min']:.2e} | {r['dt_2.6_median']:.2e} "
                     f"| {r['dt_2.6_max']:.2e} | {r['growth']:+.1f} |")
    kinds = {}
    for r in rows:
        if "dt_2.6" in r and (r["phase"] not in kinds or r["dt_2.6"] < kinds[r["phase"]]["dt_2.6"]):
            kinds[r["phase"]] = r
    lines += ["", "| phase | min 2.6/\\|lambda\\| over its scenarios [s] | where | RK4 steps per "
              f"{CONTROL_DT:g} s period at that limit |", "|---|---|---|---|"]
    for kind, r in kinds.items():
        lines.append(f"| {kind} | {r['dt_2.6']:.2e} | {r['scenario']}, t = {r['t']:.4g} s, "
                     f"v = {r['v']:.2f} m/s | {math.ceil(CONTROL_DT / r['dt_2.6'])} |")
    return "\n".join(lines)


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def _git_rev():
    import subprocess
    try:
        root = Path(mvm_env.__file__).resolve().parent.parent
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                             capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "mvm_env"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + ("+dirty" if dirty else "")) or "?"
    except Exception:
        return "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=None,
                    help="names, space- or comma-separated (default: all; --list shows them)")
    ap.add_argument("--dts", default=DEFAULT_DTS,
                    help=f"integrator settings: fixed steps [s] and 'adaptive' (dt=None); "
                         f"{BASELINE_DT:g} is always added as the speed baseline "
                         f"(default {DEFAULT_DTS})")
    ap.add_argument("--out", default="out/accuracy", help="output folder (default out/accuracy)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed calls per setting, at least (best of; default 3)")
    ap.add_argument("--min-time", type=float, default=1.0,
                    help="more timed calls of a setting until they add up to this [s] (1)")
    ap.add_argument("--max-repeats", type=int, default=20, help="at most this many (20)")
    ap.add_argument("--no-local", action="store_true",
                    help="skip the phase-local reruns (each phase from the reference state)")
    ap.add_argument("--rtol", type=float, default=RTOL,
                    help=f"Radau rtol of the floor check; the reference is at rtol / 10 "
                         f"(default {RTOL:g})")
    ap.add_argument("--no-stiffness", action="store_true", help="skip the eigenvalue study")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    args = ap.parse_args(argv)

    def say(*a):
        print(*a, flush=True)

    all_sc = scenarios()
    if args.list:
        for s in all_sc.values():
            say(f"{s.name:12s} {s.duration:6.1f} s  {s.what}")
        return 0
    names = list(all_sc) if not args.scenarios else [
        n for a in args.scenarios for n in a.split(",") if n]
    unknown = [n for n in names if n not in all_sc]
    if unknown:
        ap.error(f"unknown scenarios {unknown}; known: {', '.join(all_sc)}")
    dts = parse_dts(args.dts)
    if BASELINE_DT not in dts:
        dts = [BASELINE_DT] + dts
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    say(f"mvm_env {Path(mvm_env.__file__).parent} (git {_git_rev()}), physics "
        f"{physics_sources_hash()[:12]}; settings {', '.join(label(d) for d in dts)}")
    results, stiff_rows = {}, []
    for name in names:
        sc = all_sc[name]
        say(f"\n{name}: {sc.what}")
        t0 = time.perf_counter()
        loose = cached_reference(sc, args.rtol, out / "reference", say)
        tight = cached_reference(sc, args.rtol / 10, out / "reference", say)
        floor = reference_floor(loose, tight)
        t_ref = time.perf_counter() - t0
        t0 = time.perf_counter()
        runs = run_scenario(sc, dts, tight, args.repeats, args.min_time, args.max_repeats,
                            local=not args.no_local)
        t_runs = time.perf_counter() - t0
        st = [] if args.no_stiffness else stiffness(sc, tight)
        stiff_rows += st
        results[name] = dict(scenario=sc, runs=runs, ref=tight, ref_loose=loose, floor=floor,
                             stiffness=st, seconds_reference=t_ref, seconds_runs=t_runs)
        say(scenario_table(sc, runs, floor, st))
    total = time.perf_counter() - t_start

    cmd = " ".join(["python", "benchmarks/bench_accuracy.py"]
                   + list(argv if argv is not None else sys.argv[1:]))
    md = [f"# RK4 accuracy against Radau, per scenario (control_dt = {CONTROL_DT:g} s)\n",
          f"`{cmd}` — {platform.node()}, {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}, mvm_env git {_git_rev()}, physics sources "
          f"{physics_sources_hash()[:12]}; total {total:.0f} s\n",
          "Errors against Radau at rtol = "
          f"{args.rtol / 10:g} on the control grid; wall, cpu = best of >= {args.repeats} warm "
          f"simulate calls (more for short runs, up to {args.max_repeats} or {args.min_time:g} s), "
          "speed = time(2e-4) / time, timed side by side (interleaved).\n",
          "## Summary\n", summary_table(results, dts), "",
          "Targets for dt=None:\n", targets_table(results), "",
          "Phase-local: each phase after the first rerun alone from the reference state at its "
          "start (no error carried over from the launch); max|dv| [m/s] / max dE/E(t):\n",
          local_table(results, dts), "",
          "## Reference (Radau) and its floor\n",
          f"Floor = max |Radau(rtol {args.rtol:g}) - Radau(rtol {args.rtol / 10:g})| on the "
          "grid (an upper estimate of the reference's error).\n", floor_table(results), "",
          "## Per scenario\n"]
    for res in results.values():
        md += [scenario_table(res["scenario"], res["runs"], res["floor"], res["stiffness"]), ""]
    if stiff_rows:
        md += ["## Stiffness (eigenvalues of the (v, omega_f, omega_b, I) Jacobian)\n",
               stiffness_table(stiff_rows), ""]
    text = "\n".join(md)
    (out / "accuracy.md").write_text(text)
    js = dict(command=sys.argv, control_dt=CONTROL_DT, baseline_dt=BASELINE_DT,
              rtol_check=args.rtol, rtol_reference=args.rtol / 10, repeats=args.repeats,
              mvm_env=str(Path(mvm_env.__file__).parent), git=_git_rev(),
              physics_sources=physics_sources_hash(), host=platform.node(),
              total_seconds=total, scenarios={})
    for name, res in results.items():
        sc = res["scenario"]
        base = next((r for r in res["runs"] if r.dt == BASELINE_DT and r.wall), None)
        js["scenarios"][name] = dict(
            what=sc.what, duration=sc.duration, n_ctrl=sc.n_ctrl, track=sc.track,
            tags=sc.tags, phases=sc.phases, floor=res["floor"],
            reference={k: res["ref"][k] for k in ("rtol", "n_steps", "n_rhs", "n_jev",
                                                  "n_restarts", "seconds")},
            seconds_reference=res["seconds_reference"], seconds_runs=res["seconds_runs"],
            stiffness=res["stiffness"],
            runs=[dict(dt=r.dt, label=label(r.dt), error=r.error, n_steps=r.n_steps,
                       n_steps_source=r.n_steps_source, steps_per_period=r.steps_per_period,
                       wall=r.wall, cpu=r.cpu, best_wall=r.best_wall, best_cpu=r.best_cpu,
                       speed_vs_baseline=(base.best_wall / r.best_wall) if base and r.wall
                       else None,
                       speed_vs_baseline_cpu=(base.best_cpu / r.best_cpu) if base and r.cpu
                       else None,
                       errors=r.errors, phase_local=r.local,
                       meets=(r.errors["dv"] <= V_TOL and r.errors["dE_max"] <= E_TOL)
                       if r.errors else False) for r in res["runs"]])
    (out / "accuracy.json").write_text(json.dumps(_clean(js), indent=1))
    say("\n" + summary_table(results, dts))
    if any(d is None for d in dts):
        say("\n" + targets_table(results))
    if not args.no_local:
        say("\nphase-local max|dv| / max dE/E:\n" + local_table(results, dts))
    say("\n" + floor_table(results))
    if stiff_rows:
        say("\n" + stiffness_table(stiff_rows))
    say(f"\nwrote {out / 'accuracy.md'} and {out / 'accuracy.json'} ({total:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
