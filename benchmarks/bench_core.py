"""Core speed benchmark: compiled RK4 kernels vs the same code in plain Python vs scipy.

Scenario: full-voltage launch of the default car from exact rest at ``DEFAULT_DT``.
Every compiled kernel is warmed up (compiled or loaded from numba's cache) before timing;
each row is the best of several repeats, the spread is (slowest - best) / best.

    .venv/bin/python benchmarks/bench_core.py            # full run (~1 min of CPU)
    .venv/bin/python benchmarks/bench_core.py --quick    # short run (~15 s of CPU)
    .venv/bin/python benchmarks/bench_core.py --profile  # profile even if the target is met

A substep is one RK4 step of dt for one car (4 evaluations of the right-hand side). Batch rows count
car-substeps (N cars x n steps); "per car" is total / N; "vs single" is the batch rate over the same
N cars advanced by separate rk4_advance calls, timed interleaved with the batch repeats (>= 1: no
slower per car). Rates come from CPU time (a shared machine's other processes count less) and from
wall time; on an idle machine they agree. The plain-Python row runs the same kernels with
NUMBA_DISABLE_JIT=1 in a subprocess. scipy rows integrate the 5 dynamic states (x, v, omega_f,
omega_b, I) through the compiled ``evaluate`` (energy states padded with zeros; they do not feed
back), so they pay Python call overhead per RHS evaluation. If the compiled kernel misses 2 M
substeps/s, a profile says where the time goes (ablations of the rhs, call counts).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections import Counter

import numpy as np
from machine import cpu_model

BATCH_BUDGET = 4_000_000   # car-substeps per batch measurement: big N runs a shorter window
TARGET_RATE = 2e6          # compiled substeps/s on one core
TARGET_VS_PYTHON = 10.0    # compiled / plain Python
N_DYN = 5                  # x, v_s, omega_f, omega_b, I: the dynamic states


def _parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run: 0.2 s simulated, 3 repeats")
    ap.add_argument("--seconds", type=float, help="simulated time per compiled run [s] (2)")
    ap.add_argument("--python-seconds", type=float,
                    help="simulated time of the plain-Python run [s] (0.05)")
    ap.add_argument("--repeats", type=int, help="best of this many repeats (5; 3 in --quick)")
    ap.add_argument("--rtol", type=float, default=1e-6, help="solve_ivp rtol (1e-6)")
    ap.add_argument("--atol", type=float, default=1e-9, help="solve_ivp atol (1e-9)")
    ap.add_argument("--profile", action="store_true",
                    help="always print the profile (printed anyway if the 2 M/s target is missed)")
    ap.add_argument("--pure-child", type=int, metavar="N_STEPS", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.seconds is None:
        a.seconds = 0.2 if a.quick else 2.0
    if a.python_seconds is None:
        a.python_seconds = 0.01 if a.quick else 0.05
    if a.repeats is None:
        a.repeats = 3 if a.quick else 5
    for name in ("seconds", "python_seconds", "rtol", "atol"):
        if not getattr(a, name) > 0:
            ap.error(f"--{name.replace('_', '-')} = {getattr(a, name)}: must be > 0")
    if a.repeats < 1:
        ap.error(f"--repeats = {a.repeats}: must be >= 1")
    return a


def _setup():
    from mvm_env import CarParams
    from mvm_env.physics import DEFAULT_DT, pack
    from mvm_env.physics.layout import P_V_BATT
    p, tab = pack(CarParams())
    return p, tab, float(p[P_V_BATT]), DEFAULT_DT


class Timing:
    """Best-of-repeats timing: wall clock and CPU time of the process or the calling thread.

    On a shared machine wall time includes time-slices given to other processes; CPU time
    (thread_time for one-core kernels, process_time summed over threads otherwise) does not,
    so rates from CPU time are what the core would do alone.
    """

    def __init__(self, wall, cpu):
        self.wall, self.cpu = list(wall), list(cpu)
        self.n = len(self.wall)

    @property
    def best(self):
        return min(self.wall)

    @property
    def best_cpu(self):
        return min(self.cpu)

    def spread(self, cpu=False):
        t = self.cpu if cpu else self.wall
        return (max(t) - min(t)) / min(t)


def _best(fn, repeats, clock=time.thread_time):
    """Timing of ``repeats`` calls; fn(clock) returns (wall, cpu) of its timed part only."""
    res = [fn(clock) for _ in range(repeats)]
    return Timing([r[0] for r in res], [r[1] for r in res])


def _timed(call, clock):
    c0, t0 = clock(), time.perf_counter()
    call()
    return time.perf_counter() - t0, clock() - c0


def _separate_runner(p, tab, V, dt, N, n):
    """once(clock) -> (wall, cpu) of N fresh n-step launches, one rk4_advance call each.

    The reference for a batch row: the same work and about the same duration, so both see
    the same share of a busy machine (short runs get luckier time-slices than long ones).
    """
    from mvm_env.physics import N_STATE, rk4_advance

    def run():
        Y = np.zeros((N, N_STATE))
        for j in range(N):
            rk4_advance(Y[j], V, 0.0, p, tab, dt, n)

    def once(clock=time.thread_time):
        return _timed(run, clock)
    return once


def _time_single(p, tab, V, dt, n, repeats):
    from mvm_env.physics import N_STATE, rk4_advance
    rk4_advance(np.zeros(N_STATE), V, 0.0, p, tab, dt, 1)          # warm-up / cache load
    y = np.zeros(N_STATE)
    rk4_advance(y, V, 0.0, p, tab, dt, n)
    return _best(_separate_runner(p, tab, V, dt, 1, n), repeats), y


def _time_batch(kernel, N, p, tab, V, dt, n, repeats, clock=time.thread_time, between=None):
    """Timing of the batch kernel; between() runs after each repeat (interleaved reference)."""
    from mvm_env.physics import N_STATE
    P = np.ascontiguousarray(np.tile(p, (N, 1)))
    Vs, Ms = np.full(N, V), np.zeros(N)

    def once(clock):
        Y = np.zeros((N, N_STATE))
        res = _timed(lambda: kernel(Y, Vs, Ms, P, tab, dt, n), clock)
        if between is not None:
            between()
        return res
    kernel(np.zeros((N, N_STATE)), Vs, Ms, P, tab, dt, 1)            # warm-up, thread start
    return _best(once, repeats, clock)


def _pure_child(n):
    """Runs under NUMBA_DISABLE_JIT=1: the njit kernels are plain Python functions here."""
    import numba

    from mvm_env.physics import N_STATE, rk4_advance
    assert numba.config.DISABLE_JIT and not hasattr(rk4_advance, "py_func"), "JIT not disabled"
    p, tab, V, dt = _setup()
    reps = int(os.environ.get("BENCH_CORE_REPEATS", "3"))
    times = []
    for _ in range(reps):
        y = np.zeros(N_STATE)
        times.append(_timed(lambda y=y: rk4_advance(y, V, 0.0, p, tab, dt, n), time.thread_time))
    print(json.dumps({"times": times, "y": y.tolist()}))


def _time_pure(n, repeats):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", BENCH_CORE_REPEATS=str(repeats))
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--pure-child", str(n)],
                         env=env, capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    t = res["times"]
    return Timing([w for w, _ in t], [c for _, c in t]), np.array(res["y"])


def _time_scipy(method, p, tab, V, T, rtol, atol, repeats):
    from scipy.integrate import solve_ivp

    from mvm_env.physics import N_STATE, evaluate
    buf = np.zeros(N_STATE)                  # energy states stay 0: they do not feed back

    def f(t, z):
        buf[:N_DYN] = z
        return evaluate(buf, V, 0.0, p, tab)[0][:N_DYN]
    f(0.0, np.zeros(N_DYN))
    sols = []

    def once(clock):
        return _timed(lambda: sols.append(solve_ivp(f, (0.0, T), np.zeros(N_DYN), method=method,
                                                    rtol=rtol, atol=atol)), clock)
    return _best(once, repeats, time.process_time), sols[-1]


def _machine(parallel_ran):
    import numba
    import scipy
    cpu = cpu_model()
    try:
        layer = numba.threading_layer() if parallel_ran else "(not started)"
    except ValueError:
        layer = "?"
    aff = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"nproc {os.cpu_count()} (usable {aff}), CPU {cpu}; numba {numba.__version__}, "
            f"threads {numba.get_num_threads()} (NUMBA_NUM_THREADS "
            f"{numba.config.NUMBA_NUM_THREADS}, layer {layer}); python "
            f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}; "
            f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _fmt(x, digits=3):
    if x >= 1e6:
        return f"{x / 1e6:.{digits}g} M"
    if x >= 1e3:
        return f"{x / 1e3:.{digits}g} k"
    return f"{x:.{digits}g}"


# --- profile: where the compiled substep spends its time ---------------------------------

def _rebuild(disp, repl, memo, jit=True):
    """Recompile a physics kernel from its own source with globals named in repl swapped.

    Walks the numba dispatchers it calls (mvm_env.physics only), so it follows the physics
    code as it changes; memo records which swaps were made. jit=False gives plain Python
    (for counting calls). Only for profiling.
    """
    import types

    from numba import njit
    from numba.core.dispatcher import Dispatcher
    f = disp.py_func
    g = dict(f.__globals__)
    for name in f.__code__.co_names:          # the globals this function actually uses
        val = f.__globals__.get(name)
        if name in repl:
            g[name] = repl[name]
            memo.add(name)
        elif isinstance(val, Dispatcher) and val.py_func.__module__.startswith("mvm_env.physics"):
            g[name] = _rebuild(val, repl, memo, jit)
    new = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__, f.__closure__)
    if not jit:
        return new
    opts = {k: v for k, v in disp.targetoptions.items() if k in ("inline", "boundscheck")}
    return njit(**opts)(new)


def _count_calls(rhs, args):
    """Calls per rhs evaluation of the table lookup, the tyre curve and math functions."""
    import math
    counts = Counter()

    class CountingMath:
        def __getattr__(self, name):
            fn = getattr(math, name)

            def wrapped(*a):
                counts[f"math.{name}"] += 1
                return fn(*a)
            return wrapped if callable(fn) else fn

    def counting(name, fn):
        def wrapped(*a):
            counts[name] += 1
            return fn(*a)
        return wrapped
    from mvm_env.physics import lookup, tyre
    repl = {"math": CountingMath(), "interp": counting("interp", lookup.interp.py_func)}
    tyre_py = _rebuild(tyre.pacejka, {"math": repl["math"]}, set(), jit=False)
    repl["pacejka"] = counting("pacejka", tyre_py)
    _rebuild(rhs, repl, set(), jit=False)(*args)
    return counts


def _ablations():
    """Cheap stand-ins: Pacejka without atan/sin, a lookup that returns the first value."""
    from numba import njit
    inline = njit(inline="always")
    return {"pacejka": inline(lambda s, c1, c2, c3, c4: c1 * c3 * s / (1.0 + abs(c3 * s))),
            "interp": inline(lambda tab, k, q: tab[k, 1, 0])}


def _profile(p, tab, V, dt, n):
    import math

    from numba import njit

    from mvm_env.physics import N_OUT, N_STATE, rk4_advance
    from mvm_env.physics import layout as L
    from mvm_env.physics.derivatives import rhs

    # states along the launch, so branches and table segments are the real ones
    K = 400
    S = np.zeros((K, N_STATE))
    y = np.zeros(N_STATE)
    for k in range(K):
        rk4_advance(y, V, 0.0, p, tab, dt, max(1, n // K))
        S[k] = y

    def make_loop(f):
        @njit
        def loop(S, V, p, tab, reps):
            dy = np.empty(N_STATE)
            o = np.empty(N_OUT)
            acc = 0.0
            for _ in range(reps):
                for k in range(S.shape[0]):
                    f(S[k], V, 0.0, p, tab, dy, o)
                    acc += dy[1]
            return acc
        return loop

    def dependent_loop(fn):
        @njit
        def loop(q, reps):
            acc = 0.0
            for _ in range(reps):
                for k in range(q.shape[0]):
                    acc += fn(q[k] + 1e-30 * acc)       # dependent: latency, not throughput
            return acc
        return loop

    loop_atan, loop_sin = dependent_loop(math.atan), dependent_loop(math.sin)

    def advance(n_steps):
        rk4_advance(np.zeros(N_STATE), V, 0.0, p, tab, dt, n_steps)

    stand_in = _ablations()
    swapped, kern = set(), {}
    b = p[L.P_C3] * np.linspace(-0.2, 0.2, 400)
    jobs = {"substep": (advance, (), 1, 1)}       # name -> (fn, args, calls per rep, reps)
    for key, names in (("rhs", ()), ("no_tyre", ("pacejka",)), ("no_tables", ("interp",)),
                       ("neither", ("pacejka", "interp"))):
        kern[key] = _rebuild(rhs, {k: stand_in[k] for k in names}, swapped)
        jobs[key] = (make_loop(kern[key]), (S, V, p, tab), K, 0)
    jobs["atan"] = (loop_atan, (b,), len(b), 0)
    jobs["sin"] = (loop_sin, (b,), len(b), 0)
    for key, (fn, args, count, _) in jobs.items():           # compile, size to ~0.05 s
        fn(*args, 1)
        reps = n if key == "substep" else max(1, int(0.05 / 1e-7 / count))
        jobs[key] = (fn, args, count, reps)
    t = {key: np.inf for key in jobs}
    for _ in range(7):                                        # interleaved: same load for all
        for key, (fn, args, count, reps) in jobs.items():
            t[key] = min(t[key], _cpu_time(fn, *args, reps) / (reps * count) * 1e9)
    substep_ns, t_atan, t_sin = t["substep"], t["atan"], t["sin"]

    # what the compiled rhs calls (LLVM IR of the uncached compile) and how often it runs
    # each unit (the same source as plain Python with counting stand-ins)
    ir = next(iter(kern["rhs"].inspect_llvm().values()))
    calls = Counter(re.findall(r"call [^@\n]*@([\w.$]+)\(", ir))
    math_ir = {k: v for k, v in calls.items() if re.search(r"atan|sin|cos|exp|log|pow|sqrt", k)}
    n_div = len(re.findall(r"= fdiv", ir))
    counts = _count_calls(rhs, (S[K // 2].copy(), V, 0.0, p, tab, np.empty(N_STATE),
                                np.empty(N_OUT)))
    n_math = sum(v for k, v in counts.items() if k.startswith("math."))
    n_lut = counts["interp"]

    r = t["rhs"]
    tyre, tables, both = r - t["no_tyre"], r - t["no_tables"], r - t["neither"]
    rk = substep_ns - 4 * r
    lines = [
        "", "## Profile: one compiled substep (CPU time; rhs on 400 states along the launch)", "",
        (f"- substep {substep_ns:.0f} ns = 4 rhs x {r:.0f} ns ({4 * r:.0f} ns) + RK4 "
         f"bookkeeping (18-state stage sums, output-vector fills, projection) {rk:.0f} ns"),
        (f"- per rhs: {counts['pacejka']} Pacejka curves with "
         + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()) if k.startswith("math."))
         + f" = {4 * n_math} transcendental calls per substep (LLVM IR: {dict(math_ir)}, "
         f"{n_div} fdiv); {n_lut} table lookups (linear scan + division) per rhs; isolated "
         f"dependent-call latency atan {t_atan:.1f} ns, sin {t_sin:.1f} ns"),
        (f"- ablation (rhs recompiled with a cheap stand-in): Pacejka {tyre:.0f} ns "
         f"({tyre / r:.0%} of rhs), table lookups {tables:.0f} ns ({tables / r:.0%}), both "
         f"{both:.0f} ns; the rest (slips, body loop, wheels, power terms, output stores) "
         f"{t['neither']:.0f} ns. Stand-ins used: {sorted(swapped) or 'none'}"),
        (f"- upper bound with free tyre curve and free tables: "
         f"{1e3 / (substep_ns - 4 * both):.2f} M substeps/s (now {1e3 / substep_ns:.2f} M)"),
    ]
    return "\n".join(lines)


def _cpu_time(fn, *args):
    """CPU time of one call of a one-core kernel (immune to other processes' time-slices)."""
    t0 = time.thread_time()
    fn(*args)
    return time.thread_time() - t0


def main(argv=None):
    a = _parse(argv)
    if a.pure_child is not None:
        _pure_child(a.pure_child)
        return 0
    import numba

    from mvm_env.physics import N_STATE, rk4_advance, rk4_advance_batch, rk4_advance_batch_parallel
    p, tab, V, dt = _setup()
    n = max(1, round(a.seconds / dt))
    T = n * dt
    n_py = max(1, round(a.python_seconds / dt))
    big = min(a.repeats, 3)                          # the N=1024 rows take seconds each
    n_batch = {N: max(1, min(n, BATCH_BUDGET // N)) for N in (1, 64, 1024)}
    threads = numba.get_num_threads()
    print(f"# mvm-env core benchmark{' (--quick)' if a.quick else ''}\n")
    print(f"scenario: default car, full-voltage launch V = {V} V from exact rest, "
          f"dt = {dt:g} s (DEFAULT_DT), {T:g} s simulated = {n} substeps per car "
          f"(N = 1024 batches: the first {n_batch[1024] * dt:g} s, the rate does not depend on "
          f"the phase; plain Python: {n_py * dt:g} s = {n_py} substeps); best of {4 * a.repeats} "
          f"(N = 1), {a.repeats} (N = 64), {big} (N = 1024, plain Python, scipy)", flush=True)
    print(f"machine at start: {_machine(False)}", flush=True)

    rows = []     # (kernel, N, substeps per car, Timing, reference key)
    cheap = 4 * a.repeats                            # short runs: more repeats, better best
    single_t, y_ref = _time_single(p, tab, V, dt, n, cheap)
    rows.append(("rk4_advance (1 core)", 1, n, single_t, None))
    # each batch row is compared with the same cars advanced by separate rk4_advance calls,
    # interleaved with its repeats: same work, same duration, same load from other processes
    batch_t, ref_cpu = {}, {}
    for N in (1, 64, 1024):
        sep, ref = _separate_runner(p, tab, V, dt, N, n_batch[N]), []
        batch_t[N] = _time_batch(rk4_advance_batch, N, p, tab, V, dt, n_batch[N],
                                 {1: cheap, 64: a.repeats}.get(N, big),
                                 between=lambda sep=sep, ref=ref: ref.append(sep()))
        ref_cpu[N] = N * n_batch[N] / min(c for _, c in ref)
        rows.append(("rk4_advance_batch (1 core)", N, n_batch[N], batch_t[N], N))
    ref_cpu["par"] = ref_cpu[1024]
    par_t = _time_batch(rk4_advance_batch_parallel, 1024, p, tab, V, dt, n_batch[1024], big,
                        clock=time.process_time)
    rows.append((f"rk4_advance_batch_parallel ({threads} threads)", 1024, n_batch[1024], par_t,
                 "par"))
    py_t, y_py = _time_pure(n_py, min(a.repeats, 3))
    rows.append(("same code, plain Python (NUMBA_DISABLE_JIT=1)", 1, n_py, py_t, None))
    y_chk = np.zeros(N_STATE)
    rk4_advance(y_chk, V, 0.0, p, tab, dt, n_py)
    py_dev = float(np.max(np.abs(y_py - y_chk) / np.maximum(np.abs(y_chk), 1e-300)))

    single_cpu = n / single_t.best_cpu
    print("\n## Fixed-step RK4 kernels\n")
    print("Rates are car-substeps per second: from CPU time (what one core does, less "
          "affected by other processes) and from wall time (best of the repeats). The "
          "parallel row's CPU time is summed over its threads. 'vs single' divides by the "
          "same cars advanced one rk4_advance call each, timed interleaved with that row's "
          "repeats.\n")
    print("| kernel | cars N | substeps/car | car-substeps/s, CPU time | car-substeps/s, wall "
          "| substeps/s per car, wall | sim s / wall s, total | ns per car-substep (CPU) "
          "| vs single (CPU) | best of | spread CPU / wall |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, N, steps, t, key in rows:
        work = N * steps
        base = ref_cpu.get(key, single_cpu)
        print(f"| {name} | {N} | {steps} | {_fmt(work / t.best_cpu)} | {_fmt(work / t.best)} | "
              f"{_fmt(steps / t.best)} | {_fmt(work * dt / t.best)} | "
              f"{t.best_cpu / work * 1e9:.0f} | {work / t.best_cpu / base:.2f} | {t.n} | "
              f"{t.spread(True):.0%} / {t.spread():.0%} |")

    print(f"\n## scipy solve_ivp on the compiled RHS (5 dynamic states, rtol {a.rtol:g}, "
          f"atol {a.atol:g}, {T:g} s)\n")
    print("| method | steps | RHS evals | Jacobians | LU | CPU [s] | wall [s] | sim s / wall s "
          "| sim s / CPU s | us per RHS eval (CPU) | x(T) - RK4 [m] | v(T) - RK4 [m/s] "
          "| best of |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ivp = {}
    for method in ("RK45", "Radau"):
        t, sol = _time_scipy(method, p, tab, V, T, a.rtol, a.atol, min(a.repeats, 3))
        ivp[method] = t
        dx, dv = sol.y[0, -1] - y_ref[0], sol.y[1, -1] - y_ref[1]
        print(f"| {method}{'' if sol.status == 0 else ' (FAILED: ' + sol.message + ')'} | "
              f"{len(sol.t) - 1} | {sol.nfev} | {sol.njev} | {sol.nlu} | {t.best_cpu:.3f} | "
              f"{t.best:.3f} | {_fmt(T / t.best)} | {_fmt(T / t.best_cpu)} | "
              f"{t.best_cpu / sol.nfev * 1e6:.1f} | "
              f"{dx:+.1e} | {dv:+.1e} | {t.n} |")
    st = single_t
    print(f"| (compiled rk4_advance, for scale) | {n} | {4 * n} | - | - | {st.best_cpu:.3f} | "
          f"{st.best:.3f} | {_fmt(T / st.best)} | {_fmt(T / st.best_cpu)} | "
          f"{st.best_cpu / (4 * n) * 1e6:.2f} | 0 | 0 | "
          f"{st.n} |")

    def ok(c):
        return "met" if c else "MISSED"
    py_cpu = n_py / py_t.best_cpu
    print("\n## Ratios and targets (from CPU time unless said)\n")
    print(f"- compiled single car: {_fmt(single_cpu)} substeps/s (wall {_fmt(n / st.best)}), "
          f"{_fmt(T / st.best_cpu)} simulated s per s -> target >= 2 M/s "
          f"{ok(single_cpu >= TARGET_RATE)}")
    print(f"- compiled / plain Python (same code): {single_cpu / py_cpu:.0f}x "
          f"({_fmt(single_cpu)} vs {_fmt(py_cpu)} substeps/s) -> target >= 10x "
          f"{ok(single_cpu / py_cpu >= TARGET_VS_PYTHON)}; the plain-Python run reproduces the "
          f"compiled state to {py_dev:.1e} (max relative difference after {n_py} substeps)")
    ratios = {N: N * n_batch[N] / t.best_cpu / ref_cpu[N] for N, t in batch_t.items()}
    worst = min(ratios.values())
    per_n = ", ".join(f"N={N} {r:.2f}" for N, r in ratios.items())
    print("- batch per car / separate single-car calls: " + per_n
          + f" -> target 'no slower per car' {ok(worst >= 0.95)} (worst {worst:.2f}; "
          "0.95 allowed for timing noise)")
    print(f"- parallel speed-up at N=1024 (wall, best / best): "
          f"{batch_t[1024].best / par_t.best:.2f}x on {threads} threads "
          f"({_fmt(1024 * n_batch[1024] / par_t.best)} car-substeps/s; needs idle cores: "
          f"compare the load average); per-thread efficiency (CPU) "
          f"{n_batch[1024] * 1024 / par_t.best_cpu / ref_cpu['par']:.2f}")
    print(f"- compiled RK4 vs solve_ivp, simulated s per CPU s: "
          f"RK45 {ivp['RK45'].best_cpu / st.best_cpu:.1f}x, "
          f"Radau {ivp['Radau'].best_cpu / st.best_cpu:.1f}x faster")
    print(f"\nmachine at end: {_machine(True)}")
    if a.profile or single_cpu < TARGET_RATE:
        print(_profile(p, tab, V, dt, n), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
