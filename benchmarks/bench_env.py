"""Env speed benchmark: single env, vector env, SB3 adapter, env overhead, and a peer env.

    .venv/bin/python benchmarks/bench_env.py            # full run (~1 min of CPU)
    .venv/bin/python benchmarks/bench_env.py --quick    # short run (~10 s of CPU)
    .venv/bin/python benchmarks/bench_env.py --circuit  # SilesiaLap-v3 vs Sprint-v3 only

Scenario: mvm_env/Sprint-v3 (default car, control_dt 0.1 s = 1000 RK4 substeps at
DEFAULT_DT), uniform random actions in the Box from a fixed seed (drawn before timing),
episodes auto-reset (random actions do not finish 200 m in 60 s: each episode is the
600-step DNF). A *car-step* is one control step of one car; "sim s" is simulated time,
car-steps x control_dt, summed over the cars of a vector env.

Rows are timed round-robin (one repeat of every row of a group, then the next round), so
every row sees the same share of the busy machine; each figure is the best of the rounds,
the spread is (slowest - best) / best. Rates come from wall time and from CPU time:
``time.thread_time`` for one-core rows, ``time.process_time`` (all threads) for rows with
the parallel kernel. On a shared machine CPU rates are nearer to what a free core would do
(contention still inflates CPU time: cache and SMT sharing, up to ~25 % seen here).

Targets (verdicts printed at the end):
- single env >= 300x the peer (gym-electric-motor ``Cont-SC-SeriesDc-v0``, its tau per
  step) in simulated seconds per wall second;
- env overhead beyond the kernel <= 10 us per step: MVMRaceEnv.step minus the bare
  ``rk4_advance`` call for the same control period on the same state sequence;
- MVMRaceVectorEnv N = 256, parallel kernel on both cores >= 1.7x the one-core (serial
  kernel) throughput, wall clock. Other jobs on the machine understate this one: the load
  average is printed with it, and (from /proc/<pid>/task/*/schedstat) each thread's CPU and
  run-queue wait: serial CPU / the busiest thread's CPU estimates the speed-up on free cores.

The peer is optional (``pip install gym-electric-motor``, the 'bench' extra); without it the
peer rows say so and the run goes on.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from machine import cpu_model

# the toolkit agents/ is not installed: import it from this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SEED = 0
ENV_ID = "mvm_env/Sprint-v3"
PEER_ID = "Cont-SC-SeriesDc-v0"
TARGET_VS_PEER = 300.0        # single env sim s / wall s over the peer's
TARGET_OVERHEAD_US = 10.0     # env step minus bare kernel call [us]
TARGET_PAR_SPEEDUP = 1.7      # N = 256, parallel kernel on 2 threads vs the serial kernel
KERNEL_LABEL = {"batch": "rk4_advance_batch", "parallel": "rk4_advance_batch_parallel"}


def _parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="short run: 256 car-steps per repeat, 3 rounds")
    ap.add_argument("--car-steps", type=int,
                    help="car-steps per repeat of each env row (2048; 256 in --quick)")
    ap.add_argument("--rounds", type=int, help="round-robin rounds = repeats (5; 3 in --quick)")
    ap.add_argument("--threads", type=int,
                    help="numba threads for the parallel rows (default: NUMBA_NUM_THREADS)")
    ap.add_argument("--circuit", action="store_true",
                    help="only compare the one-lap circuit format (SilesiaLap-v3) with Sprint-v3,"
                         " side by side: single env and N = 16, random actions and a race driver")
    a = ap.parse_args(argv)
    if a.car_steps is None:
        a.car_steps = 256 if a.quick else 2048
    if a.rounds is None:
        a.rounds = 3 if a.quick else 5
    if a.car_steps < 256:
        ap.error(f"--car-steps = {a.car_steps}: must be >= 256 (one step of N = 256)")
    if a.rounds < 1:
        ap.error(f"--rounds = {a.rounds}: must be >= 1")
    if a.threads is not None and a.threads < 2:
        ap.error(f"--threads = {a.threads}: must be >= 2 (the parallel rows compare with 1)")
    return a


# --- timing ----------------------------------------------------------------------------------

class Row:
    """One benchmark row: run() does `work` car-steps, each `sim_dt` simulated seconds."""

    def __init__(self, name, n_envs, kernel, run, work, sim_dt, clock=time.thread_time,
                 prepare=None, group="mvm"):
        self.name, self.n_envs, self.kernel, self.run = name, n_envs, kernel, run
        self.work, self.sim_dt, self.clock, self.prepare = work, sim_dt, clock, prepare
        self.group = group
        self.wall, self.cpu, self.load = [], [], []

    def once(self):
        if self.prepare is not None:
            self.prepare()
        c0, t0 = self.clock(), time.perf_counter()
        self.run()
        self.wall.append(time.perf_counter() - t0)
        self.cpu.append(self.clock() - c0)
        self.load.append(os.getloadavg()[0])

    def rate(self, cpu=False):
        """Best car-steps per second."""
        return self.work / min(self.cpu if cpu else self.wall)

    def sim_rate(self, cpu=False):
        return self.rate(cpu) * self.sim_dt

    def spread(self, cpu=False):
        t = self.cpu if cpu else self.wall
        return (max(t) - min(t)) / min(t)


def _round_robin(rows, rounds):
    for _ in range(rounds):
        for r in rows:
            r.once()


def _fmt(x, digits=3):
    if x != x:
        return "-"
    ax = abs(x)
    if ax >= 1e6:
        return f"{x / 1e6:.{digits}g} M"
    if ax >= 1e4:
        return f"{x / 1e3:.{digits}g} k"
    if ax >= 100:
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


# --- the rows --------------------------------------------------------------------------------

def _actions(shape, seed=SEED):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, shape).astype(np.float32)


def _single_loop(env, acts, stats):
    def run():
        step, reset = env.step, env.reset
        for a in acts:
            _, _, term, trunc, _ = step(a)
            if term or trunc:
                reset()
                stats["episodes"] += 1
    return run


def _single_rows(car_steps, cdt):
    import gymnasium as gym

    from mvm_env.env import MVMRaceEnv
    rows = []
    for name, env in ((f"MVMRaceEnv via gym.make('{ENV_ID}')", gym.make(ENV_ID)),
                      ("MVMRaceEnv (raw class)", MVMRaceEnv(race_format="Sprint"))):
        env.reset(seed=SEED)
        env.action_space.seed(SEED)
        warm = _actions((5, 2), SEED + 1)
        for a in warm:                      # compile / load numba caches, env checker
            env.step(a)
        env.reset(seed=SEED)
        stats = {"episodes": 0}
        row = Row(name, 1, "rk4_advance", _single_loop(env, _actions((car_steps, 2)), stats),
                  car_steps, cdt)
        row.stats = stats
        rows.append(row)
    return rows


def _vector_row(N, car_steps, cdt, parallel, threads):
    import numba

    from mvm_env.vector import MVMRaceVectorEnv
    envs = MVMRaceVectorEnv(N, race_format="Sprint", parallel=parallel)
    envs.reset(seed=SEED)
    n = max(1, car_steps // N)
    acts = _actions((n, N, 2))

    def set_threads():
        numba.set_num_threads(threads)
    set_threads()
    envs.step(acts[0])                      # warm-up (parallel: starts the thread pool)

    def run():
        step = envs.step
        for a in acts:
            step(a)
    kernel = KERNEL_LABEL[envs.kernel] + (f", {threads} thr" if envs.kernel == "parallel" else "")
    return ThreadRow(f"MVMRaceVectorEnv N={N}", N, kernel, run, n * N, cdt,
                     clock=time.process_time if envs.kernel == "parallel" else time.thread_time,
                     prepare=set_threads)


def _sb3_row(N, car_steps, cdt, parallel, threads):
    import numba

    from agents.rl.sb3_vec_env import make_sb3_vec_env
    venv = make_sb3_vec_env(ENV_ID, n_envs=N, seed=SEED, parallel=parallel)
    venv.reset()
    n = max(1, car_steps // N)
    acts = _actions((n, N, 2))

    def set_threads():
        numba.set_num_threads(threads)
    set_threads()
    venv.step(acts[0])
    kernel_name = venv.venv.kernel

    def run():
        step = venv.step
        for a in acts:
            step(a)
    kernel = KERNEL_LABEL[kernel_name] + (f", {threads} thr" if kernel_name == "parallel" else "")
    return Row(f"SB3 adapter N={N} (+VecMonitor)", N, kernel, run, n * N, cdt,
               clock=time.process_time if kernel_name == "parallel" else time.thread_time,
               prepare=set_threads)


def _peer_rows(steps):
    """gym-electric-motor rows, or (None, reason) if it is not installed / not usable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import gym_electric_motor as gem
            import gymnasium as gym
    except Exception as e:     # any import failure means: no peer in this run
        return None, f"gym-electric-motor not importable ({type(e).__name__}: {e})"
    if PEER_ID not in gym.registry:
        return None, f"gym-electric-motor {gem.__version__} has no id {PEER_ID!r}"
    from importlib.metadata import version
    ver = version("gym-electric-motor")
    rows = []
    variants = ((f"gym-electric-motor {ver} gem.make('{PEER_ID}')", {}),
                ("  same, no MotorDashboard callback, no env checker",
                 {"visualization": (), "disable_env_checker": True}))
    for name, kw in variants:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = gem.make(PEER_ID, **kw)
            env.reset(seed=SEED)
            env.action_space.seed(SEED)
            tau = float(env.unwrapped.physical_system.tau)
            acts = np.random.default_rng(SEED).uniform(-1.0, 1.0, (steps, 1))
            for a in acts[:5]:
                env.step(a)
            env.reset(seed=SEED)
        stats = {"episodes": 0}
        run = _single_loop(env, acts, stats)

        def quiet(run=run):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                run()
        row = Row(name, 1, "scipy.integrate.ode dopri5 (ScipyOdeSolver)", quiet, steps, tau,
                  group="peer")
        row.stats, row.tau = stats, tau
        rows.append(row)
    return rows, ver


# --- env overhead beyond the kernel ----------------------------------------------------------

class Overhead:
    """MVMRaceEnv.step vs the bare rk4_advance call on the same states, timed step by step.

    The env's states are exactly a chain of rk4_advance calls with the applied V, M (the
    Sprint format never cuts the supply), so a kernel chain from rest with the env's
    recorded V, M is the same computation minus the env (the end states are checked equal).
    Each env step is paired with its kernel twin (order alternating), both timed on the
    thread's CPU clock. Every round replays the same steps from the same reset, so each step
    has one sample per round: its best (the least disturbed by other jobs, which slow both
    calls by a few per cent, i.e. by ~10 us at 1000 substeps) is taken, then the median
    over the steps.
    """

    def __init__(self, name, make_env, config, steps):
        from mvm_env.physics import rk4_period
        self.name, self.steps, self.kernel = name, steps, rk4_period
        # mvm_env.make sets max_episode_steps, but the env cannot see that and warns at reset
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*TimeLimit truncates the race.*")
            self.env = make_env(config)
            self.env.reset(seed=SEED)
        s = self.env.unwrapped._setup
        self.p, self.tab, self.dt, self.n_sub = s.p.copy(), s.tab, s.control_dt, s.n_fixed
        self.acts = _actions((steps, 2), SEED + 2)
        self.V, self.M = np.empty(steps), np.empty(steps)
        for k, a in enumerate(self.acts):          # record V, M; warms everything up
            _, _, term, trunc, info = self.env.step(a)
            if term or trunc:
                raise RuntimeError(f"overhead probe {name}: episode ended at step {k}")
            self.V[k], self.M[k] = info["V"], info["M_brake"]
        self.d_env, self.d_ker, self.same = [], [], True

    def once(self):
        env, kern, acts, V, M = self.env, self.kernel, self.acts, self.V, self.M
        p, tab, dt, n = self.p, self.tab, self.dt, self.n_sub
        env.reset(seed=SEED)
        y = np.zeros_like(env.unwrapped._cars.Y[0])
        de, dk = np.empty(self.steps), np.empty(self.steps)
        clock, step = time.thread_time, env.step
        for k in range(self.steps):
            if k & 1:
                c2 = clock()
                kern(y, V[k], M[k], p, tab, dt, n)
                c3 = clock()
                c0 = clock()
                step(acts[k])
                c1 = clock()
            else:
                c0 = clock()
                step(acts[k])
                c1 = clock()
                c2 = clock()
                kern(y, V[k], M[k], p, tab, dt, n)
                c3 = clock()
            de[k], dk[k] = c1 - c0, c3 - c2
        self.same &= bool(np.array_equal(y, env.unwrapped._cars.Y[0]))
        self.d_env.append(de)
        self.d_ker.append(dk)

    def result(self):
        """Per-step best over the rounds -> medians over the steps [us]:

        (env step, kernel call, overhead, its 95% interval (order statistics
        n/2 -+ 0.98 sqrt(n)), median of all paired differences without the per-step best).
        """
        de, dk = np.array(self.d_env) * 1e6, np.array(self.d_ker) * 1e6   # (rounds, steps)
        d = np.sort(de.min(axis=0) - dk.min(axis=0))
        n = len(d)
        lo = max(0, int(np.floor(n / 2 - 0.98 * np.sqrt(n))))
        hi = min(n - 1, int(np.ceil(n / 2 + 0.98 * np.sqrt(n))))
        return (float(np.median(de.min(axis=0))), float(np.median(dk.min(axis=0))),
                float(np.median(d)), float(d[lo]), float(d[hi]), float(np.median(de - dk)))


def _overhead_probes(config, steps, label):
    import mvm_env
    from mvm_env.env import MVMRaceEnv
    return [Overhead(f"MVMRaceEnv.step (raw class), {label}", lambda c: MVMRaceEnv(config=c),
                     config, steps),
            Overhead(f"MVMRaceEnv via mvm_env.make (gym wrappers), {label}",
                     lambda c: mvm_env.make(ENV_ID, config=c), config, steps)]


# --- per-thread CPU (Linux schedstat) ---------------------------------------------------------

def _thread_times():
    """{tid: (ns on CPU, ns waiting in the run queue)} for this process's threads, or {}."""
    out = {}
    base = f"/proc/{os.getpid()}/task"
    try:
        tids = os.listdir(base)
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"{base}/{tid}/schedstat") as fh:
                run, wait = fh.read().split()[:2]
            out[tid] = (int(run), int(wait))
        except (OSError, ValueError):
            pass
    return out


class ThreadRow(Row):
    """A Row that also records the busiest thread's CPU time and the run-queue wait per repeat.

    On free cores a parallel region takes as long as its busiest thread's CPU time (spin
    waits at the barrier included), so serial CPU / busiest thread CPU estimates the
    speed-up that the cores would give without other jobs.
    """

    def once(self):
        before = _thread_times()
        super().once()
        after = _thread_times()
        runs = [after[t][0] - before[t][0] for t in after if t in before]
        waits = [after[t][1] - before[t][1] for t in after if t in before]
        self.busiest = getattr(self, "busiest", []) + [max(runs, default=0) * 1e-9]
        self.active = max(getattr(self, "active", 0),
                          sum(r > 0.1 * max(runs, default=0) for r in runs))
        self.wait = getattr(self, "wait", []) + [sum(waits) * 1e-9]


# --- report ----------------------------------------------------------------------------------

def _machine():
    import gymnasium
    import numba
    cpu = cpu_model()
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = "(not started)"
    return (f"nproc {os.cpu_count()}, CPU {cpu}; python {platform.python_version()}, numpy "
            f"{np.__version__}, numba {numba.__version__} (NUMBA_NUM_THREADS "
            f"{numba.config.NUMBA_NUM_THREADS}, layer {layer}), gymnasium {gymnasium.__version__}")


def _load():
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _table(rows):
    head = ("| env | N | kernel | car-steps/s, wall | car-steps/s, CPU | env calls/s, wall | "
            "sim s / wall s | sim s / CPU s | us per car-step, CPU | rounds | "
            "spread wall / CPU |")
    out = [head, "|" + "---|" * 3 + "---:|" * 8]
    for r in rows:
        out.append(
            f"| {r.name} | {r.n_envs} | {r.kernel} | {_fmt(r.rate())} | {_fmt(r.rate(True))} | "
            f"{_fmt(r.rate() / r.n_envs)} | {_fmt(r.sim_rate())} | {_fmt(r.sim_rate(True))} | "
            f"{1e6 / r.rate(True):.1f} | {len(r.wall)} | "
            f"{100 * r.spread():.0f}% / {100 * r.spread(True):.0f}% |")
    return "\n".join(out)


def _holder(v_set=8.0):
    """A driver holding v_set [m/s]: full voltage below it, 0 V above (obs[0] is v / 20)."""
    lo, hi = np.array([1.0, -1.0], np.float32), np.array([-1.0, -1.0], np.float32)
    return lambda obs: lo if obs[0] * 20.0 < v_set else hi


def _circuit_rows(car_steps, cdt):
    """SilesiaLap-v3 and Sprint-v3 side by side: the same env classes, the same actions."""
    from mvm_env.env import MVMRaceEnv
    from mvm_env.vector import MVMRaceVectorEnv
    rows = []
    for fmt in ("Sprint", "SilesiaLap"):
        for driver in ("random actions", "8 m/s holder"):
            env = MVMRaceEnv(race_format=fmt)
            obs, _ = env.reset(seed=SEED)
            for a in _actions((5, 2), SEED + 1):          # compile / load numba caches
                env.step(a)
            env.reset(seed=SEED)
            stats = {"episodes": 0}
            if driver == "random actions":
                run = _single_loop(env, _actions((car_steps, 2)), stats)
            else:
                pol, state = _holder(), {"obs": obs}

                def run(env=env, pol=pol, stats=stats, state=state):
                    o = state["obs"]
                    for _ in range(car_steps):
                        o, _, term, trunc, _ = env.step(pol(o))
                        if term or trunc:
                            o, _ = env.reset()
                            stats["episodes"] += 1
                    state["obs"] = o
            row = Row(f"MVMRaceEnv {fmt}, {driver}", 1, "rk4_period", run, car_steps, cdt)
            row.stats = stats
            rows.append(row)
        envs = MVMRaceVectorEnv(16, race_format=fmt, parallel=False)
        envs.reset(seed=SEED)
        n = max(1, car_steps // 16)
        acts = _actions((n, 16, 2))
        envs.step(acts[0])

        def vrun(envs=envs, acts=acts):
            for a in acts:
                envs.step(a)
        rows.append(Row(f"MVMRaceVectorEnv {fmt} N=16, random actions", 16, "rk4_period_batch",
                        vrun, n * 16, cdt))
    return rows


def _circuit_main(a):
    cdt = 0.1
    print(f"# bench_env --circuit: SilesiaLap-v3 vs Sprint-v3, control_dt {cdt} s, step chosen "
          f"per control period, {a.car_steps} car-steps per repeat, {a.rounds} rounds "
          f"round-robin, best round; load average at start: {_load()}\n", flush=True)
    rows = _circuit_rows(a.car_steps, cdt)
    _round_robin(rows, a.rounds)
    print(f"{_machine()}\n")
    print(_table(rows))
    by = {r.name: r for r in rows}
    print()
    for driver in ("random actions", "8 m/s holder"):
        s_, c_ = by[f"MVMRaceEnv Sprint, {driver}"], by[f"MVMRaceEnv SilesiaLap, {driver}"]
        print(f"- {driver}: SilesiaLap / Sprint = {c_.rate(True) / s_.rate(True):.2f} (CPU), "
              f"{c_.rate() / s_.rate():.2f} (wall); episodes ended: Sprint "
              f"{s_.stats['episodes']}, SilesiaLap {c_.stats['episodes']}")
    v_s, v_c = by["MVMRaceVectorEnv Sprint N=16, random actions"], \
        by["MVMRaceVectorEnv SilesiaLap N=16, random actions"]
    print(f"- vector N = 16: SilesiaLap / Sprint = {v_c.rate(True) / v_s.rate(True):.2f} (CPU)")
    print(f"\nload average at end: {_load()}")


def main(argv=None):
    a = _parse(argv)
    if a.circuit:
        return _circuit_main(a)
    import numba

    from mvm_env.physics import DEFAULT_DT
    threads = a.threads or numba.config.NUMBA_NUM_THREADS
    if threads < 2:
        raise SystemExit(f"NUMBA_NUM_THREADS = {threads}: the parallel rows need >= 2 threads")
    cdt = 0.1
    R = a.rounds
    print(f"# bench_env: {ENV_ID}, control_dt {cdt} s = {round(cdt / DEFAULT_DT)} substeps of "
          f"{DEFAULT_DT} s, random actions (seed {SEED}), {a.car_steps} car-steps per repeat, "
          f"{R} rounds{' (--quick)' if a.quick else ''}")
    print(f"load average at start: {_load()}\n", flush=True)

    numba.set_num_threads(1)
    # 1. single env vs the peer, interleaved
    single = _single_rows(a.car_steps, cdt)
    peer, peer_info = _peer_rows(a.car_steps * 2)
    group1 = single + (peer or [])
    _round_robin(group1, R)
    print(f"[1/4] single env and peer done (load {_load()})", flush=True)

    # 2. vector env and SB3 adapter at N = 1, 16 (one core, serial kernel)
    group2 = [_vector_row(1, a.car_steps, cdt, False, 1),
              _vector_row(16, a.car_steps, cdt, False, 1),
              _sb3_row(16, a.car_steps, cdt, False, 1)]
    _round_robin(group2, R)
    print(f"[2/4] N = 1, 16 done (load {_load()})", flush=True)

    # 3. N = 256: serial kernel on one core vs the parallel kernel, in interleaved pairs
    ser = _vector_row(256, a.car_steps, cdt, False, 1)
    par = _vector_row(256, a.car_steps, cdt, True, threads)
    par1 = _vector_row(256, a.car_steps, cdt, True, 1)
    par1.kernel = "rk4_advance_batch_parallel, 1 thr"
    group3 = [ser, par, par1, _sb3_row(256, a.car_steps, cdt, False, 1),
              _sb3_row(256, a.car_steps, cdt, True, threads)]
    _round_robin(group3, R)
    numba.set_num_threads(1)
    print(f"[3/4] N = 256 done (load {_load()})", flush=True)

    # 4. env overhead beyond the kernel: a 0.1 ms control step (a fixed step of DEFAULT_DT
    # from rest fails the energy audit when brake and drive fight, so the kernel chooses its
    # step: one or a few substeps) and the default config
    probes = (_overhead_probes({"control_dt": 1e-4}, 1000 if a.quick else 4000,
                               "control_dt = 1e-4 s (a few substeps)")
              + _overhead_probes({"control_dt": cdt}, 50 if a.quick else 200,
                                 f"default config ({round(cdt / DEFAULT_DT)} substeps)"))
    R4 = R if a.quick else max(R, 7)
    _round_robin(probes, R4)
    print(f"[4/4] overhead probes done (load {_load()})\n", flush=True)

    # --- throughput ------------------------------------------------------------------------
    print(f"## Throughput\n\n{_machine()}\n")
    print(_table(group1 + group2 + group3))
    print()
    if peer is None:
        print(f"peer: MISSING - {peer_info}; install with `.venv/bin/pip install "
              "gym-electric-motor` (the 'bench' extra)")
    else:
        for r in peer:
            print(f"- peer '{r.name.strip()}': tau = {r.tau:g} s simulated per step; "
                  f"{r.stats['episodes']} episodes ended in {R * r.work} random-action steps")
    for r in single:
        print(f"- {r.name}: {r.stats['episodes']} episodes ended (auto-reset) in "
              f"{R * r.work} steps")

    # --- overhead --------------------------------------------------------------------------
    print(f"\n## Env overhead beyond the kernel\n\nEach env step is paired with the bare "
          f"rk4_advance call for the same control period on the same state (thread CPU time); "
          f"per step the best of {R4} rounds, then the median over the steps, with its 95% "
          "interval; the last column skips the per-step best (more exposed to other jobs).\n")
    print("| probe | substeps/step | steps x rounds | env step [us] | bare kernel call [us] | "
          "overhead [us] | 95% interval [us] | all pairs, median [us] | end states equal |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    over = {}
    for o in probes:
        e, k, d, lo, hi, d_all = o.result()
        over[o.name] = (d, lo, hi)
        print(f"| {o.name} | {o.n_sub} | {o.steps} x {R4} | {e:.2f} | {k:.2f} | {d:.2f} | "
              f"{lo:.2f} .. {hi:.2f} | {d_all:.2f} | {'yes' if o.same else 'NO'} |")

    # --- targets ---------------------------------------------------------------------------
    print("\n## Targets\n")
    print("| target | measured | verdict |")
    print("|---|---|---|")
    g = single[0]
    if peer is None:
        print(f"| single env >= {TARGET_VS_PEER:.0f}x the peer, sim s / wall s | peer missing | "
              "NOT MEASURED |")
    else:
        for r in peer:
            rw, rc = g.sim_rate() / r.sim_rate(), g.sim_rate(True) / r.sim_rate(True)
            print(f"| single env (gym.make) >= {TARGET_VS_PEER:.0f}x {r.name.strip()}, "
                  f"sim s / wall s | {rw:.0f}x wall ({_fmt(g.sim_rate())} vs {r.sim_rate():.3g}"
                  f" sim s / s); {rc:.0f}x CPU ({_fmt(g.sim_rate(True))} vs "
                  f"{r.sim_rate(True):.3g}) | {'PASS' if rw >= TARGET_VS_PEER else 'FAIL'} |")
    o_raw, o_made = over[probes[0].name][0], over[probes[1].name][0]
    o_def, d_lo, d_hi = over[probes[2].name]
    o_def_made = over[probes[3].name][0]
    ok = max(o_raw, o_def) <= TARGET_OVERHEAD_US
    print(f"| env overhead beyond the kernel <= {TARGET_OVERHEAD_US:.0f} us per step "
          f"(MVMRaceEnv.step, thread CPU) | {o_def:.1f} us at the default config (95%: "
          f"{d_lo:.1f} .. {d_hi:.1f}), {o_raw:.2f} us at control_dt 1e-4 s; through gym's wrappers "
          f"{o_def_made:.1f} / {o_made:.2f} us | {'PASS' if ok else 'FAIL'} |")
    ratios = [s_ / p_ for s_, p_ in zip(ser.wall, par.wall)]
    best = min(ser.wall) / min(par.wall)
    # per round: serial CPU / busiest thread's CPU of the parallel repeat next to it
    ests = [c / b for c, b in zip(ser.cpu, par.busiest) if b > 0] or [float("nan")]
    est = statistics.median(ests)
    measured_ok = best >= TARGET_PAR_SPEEDUP
    verdict = "PASS" if measured_ok else (
        f"FAIL as measured (machine-limited; est. {est:.2f}x on free cores)"
        if est >= TARGET_PAR_SPEEDUP else "FAIL")
    print(f"| MVMRaceVectorEnv N = 256, parallel kernel on {threads} threads >= "
          f"{TARGET_PAR_SPEEDUP}x its one-core throughput, wall | best {best:.2f}x; per round "
          f"{min(ratios):.2f}-{max(ratios):.2f}x (median {statistics.median(ratios):.2f}x, "
          f"{len(ratios)} rounds); load average {min(par.load):.1f}-{max(par.load):.1f} | "
          f"{verdict} |")

    used = [c / w for c, w in zip(par.cpu, par.wall)]
    waited = [wt / w / threads for wt, w in zip(par.wait, par.wall)]
    print(f"\nParallel row in detail ({threads} threads, {par.active} busy): it got "
          f"{min(used):.2f}-{max(used):.2f} cores' worth of CPU over its wall time (the serial "
          f"row {min(c / w for c, w in zip(ser.cpu, ser.wall)):.2f}); its threads spent "
          f"{100 * min(waited):.0f}-{100 * max(waited):.0f}% of the wall time waiting in the run "
          f"queue. Serial CPU / parallel process CPU = {min(ser.cpu) / min(par.cpu):.2f} "
          f"(1.00: the threads add no work); serial CPU / busiest thread's CPU = {est:.2f}x "
          f"(median of the rounds, range {min(ests):.2f}-{max(ests):.2f}x; ideal {threads:.2f}x),"
          f" the speed-up to expect on {threads} free cores.")
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled") as fh:
            autogroup = fh.read().strip() == "1"
    except OSError:
        autogroup = False
    if autogroup:
        print("Linux autogroup scheduling is on (/proc/sys/kernel/sched_autogroup_enabled): "
              "busy CPUs are shared between login groups, not threads, so while other groups "
              "keep both cores busy this run gets about the same CPU with 2 threads as "
              "with 1 (compare the cores' worth above): the wall-clock speed-up cannot show "
              "here, whatever the code does.")
    if peer is not None:
        need = TARGET_VS_PEER * peer[0].sim_rate(True)           # sim s per CPU s
        us_need, us_now = 1e6 * cdt / need, 1e6 / g.rate(True)
        print(f"\nFor {TARGET_VS_PEER:.0f}x the peer (CPU basis) a 0.1 s control step may take "
              f"{us_need:.0f} us of CPU; it takes {us_now:.0f} us, of which the kernel "
              f"(1000 substeps) is {100 * (1 - o_raw / us_now):.0f}%: it needs "
              f"{us_now / us_need:.2f}x fewer or faster substeps "
              f"(physics_dt >= {DEFAULT_DT * us_now / us_need:.2g} s at today's kernel).")
    print(f"\nload average at end: {_load()}")


if __name__ == "__main__":
    main()
