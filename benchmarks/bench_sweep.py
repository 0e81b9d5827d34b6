"""Sweep speed: the same 8 trials serially and on a local Ray of 1 and 2 workers, side by side.

    python benchmarks/bench_sweep.py                 # ~15 min on 2 idle cores; writes the table
    python benchmarks/bench_sweep.py --no-docs       # print only
    python benchmarks/bench_sweep.py --trials 4 --maxiter 3    # a quick look

A trial is one gear ratio of agents.design.gear's sweep (the tuned strong baseline of Sprint for the
car with that i12, ~40 s of one core each: equal work, no randomness), each in its own
process as every sweep trial is. Each executor starts from an empty output folder, so nothing
is cached between them; Ray's wall time includes ray.init. The table goes into docs/agents.md
between the bench_sweep markers, with the load average and the machine's parallel capacity
just before each run (two busy loops at once vs one: 2.00 on two free cores; a shared VM
may give far less): other processes take CPU from the trials, so the CPU-time estimate (the
trials' own CPU seconds packed onto the workers, plus ray.init) is printed beside the
measured speed-up.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.experiments import sweep as S  # noqa: E402

DOC = ROOT / "docs" / "experiments" / "speed.md"
BEGIN, END = "<!-- bench_sweep:begin -->", "<!-- bench_sweep:end -->"


def specs(out, n, budget):
    base = {"kind": "gear", "out": str(out), "layout": "sweep", "car": None, "budget": budget,
            "config": None, "with_optimum": False, "hp": {}}
    # not i12 = 8, the default car: its tunings ship in agents/data (nothing to tune)
    ratios = [round(5.0 + 0.4 * i, 1) for i in range(n)]
    return S.grid_specs(base, ["Sprint"], gears=ratios)


def _spin(n=20_000_000):
    s = 0
    for i in range(n):
        s += i


def parallel_capacity() -> float:
    """How many cores' worth two busy processes get at once (2.0 on two free cores): the
    ceiling of any 2-worker speed-up at this moment. One loop alone, then two at once."""
    from multiprocessing import Process

    def timed_procs(k):
        t0 = time.perf_counter()
        procs = [Process(target=_spin) for _ in range(k)]
        for q in procs:
            q.start()
        for q in procs:
            q.join()
        return time.perf_counter() - t0

    one = min(timed_procs(1) for _ in range(2))
    return 2.0 * one / timed_procs(2)


def makespan(cpu, workers) -> float:
    """Longest-first packing of the trials' CPU seconds onto the workers."""
    loads = [0.0] * workers
    for c in sorted(cpu, reverse=True):
        loads[loads.index(min(loads))] += c
    return max(loads)


def timed(label, workers, fn) -> dict:
    cap = parallel_capacity()
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    rows, init = fn()
    wall = time.perf_counter() - t0
    bad = [r for r in rows if r.get("status") != "ok"]
    if bad:
        raise SystemExit(f"{label}: {len(bad)} trials failed: {bad[0].get('status')}")
    cpu = [r["cpu_s"] for r in rows]
    print(f"{label}: {wall:.1f} s wall, {sum(cpu):.1f} s trial CPU, load {load0:.1f} -> "
          f"{os.getloadavg()[0]:.1f}, parallel capacity {cap:.2f}; trial CPU s "
          f"{[round(c, 1) for c in cpu]}, wall s {[round(r['wall_s'], 1) for r in rows]}",
          flush=True)
    return {"label": label, "workers": workers, "wall": wall, "cpu": cpu, "init": init,
            "load": (load0, os.getloadavg()[0]), "capacity": cap,
            "scores": [r["score"] for r in rows]}


def serial(out, n, budget):
    return S.run_serial(specs(out, n, budget)), 0.0


def on_ray(out, n, budget, workers):
    import ray

    t0 = time.perf_counter()
    S.init_ray(workers=workers)
    init = time.perf_counter() - t0
    try:
        return S.run_ray(specs(out, n, budget), out=out, workers=workers), init
    finally:
        ray.shutdown()


def table(results, n, budget) -> str:
    base = results[0]
    lines = ["| executor | workers | wall s | speed-up vs serial | trial CPU s | ray.init s | "
             "CPU-time estimate of the speed-up | load avg (1 min) start -> end | parallel "
             "capacity |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        w = r["workers"] or 1
        # the run's own trials: their CPU seconds in one process vs packed onto w workers
        est = sum(r["cpu"]) / (makespan(r["cpu"], w) + r["init"])
        lines.append(f"| {r['label']} | {r['workers'] or '-'} | {r['wall']:.1f} | "
                     f"{base['wall'] / r['wall']:.2f}x | {sum(r['cpu']):.1f} | {r['init']:.1f} | "
                     f"{est:.2f}x | {r['load'][0]:.1f} -> {r['load'][1]:.1f} | "
                     f"{r['capacity']:.2f} |")
    same = all(r["scores"] == base["scores"] for r in results)
    lines.append("")
    lines.append(f"{n} trials (gear ratios of Sprint, tuning budget {budget}), "
                 f"{os.cpu_count()} CPUs, {time.strftime('%Y-%m-%d')}; scores identical on "
                 f"every executor: {'yes' if same else 'NO'}. CPU-time estimate: a run's trial "
                 "CPU seconds summed over the same seconds packed longest-first onto its "
                 "workers plus ray.init: its speed-up on an otherwise idle machine. "
                 "Parallel capacity, measured just before each run: two busy Python loops "
                 "at once vs one alone, 2.00 = two free cores; the ceiling of a 2-worker "
                 "speed-up at that moment.")
    return "\n".join(lines)


def write_doc(text, command) -> bool:
    """Replace the block between the markers in docs/agents.md (only that block)."""
    doc = DOC.read_text()
    if BEGIN not in doc or END not in doc:
        print(f"{DOC}: no {BEGIN} ... {END} block; not written", file=sys.stderr)
        return False
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(f"{head}{BEGIN}\n```bash\n{command}\n```\n\n{text}\n{END}{tail}")
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--maxiter", type=int, default=18)
    ap.add_argument("--out", default=None, help="scratch folder (default: a temp folder)")
    ap.add_argument("--no-docs", action="store_true", help="do not write docs/agents.md")
    a = ap.parse_args(argv)
    budget = {"popsize": a.popsize, "maxiter": a.maxiter, "grid": [17, 9], "refine": True}
    with tempfile.TemporaryDirectory(dir=a.out) as tmp:
        tmp = Path(tmp)
        # untimed: fills numba's on-disk cache, else the first executor's first trial compiles
        S.run_serial(specs(tmp / "warm", 1, dict(budget, popsize=2, maxiter=1)))
        results = [timed("serial (no Ray)", None, lambda: serial(tmp / "serial", a.trials,
                                                                 budget))]
        for w in (1, 2):
            results.append(timed(f"Ray, {w} worker{'s' * (w > 1)}", w,
                                 lambda w=w: on_ray(tmp / f"ray{w}", a.trials, budget, w)))
    text = table(results, a.trials, budget)
    print("\n" + text)
    if not a.no_docs:
        cmd = "python benchmarks/bench_sweep.py" + "".join(
            f" {x}" for x in (argv if argv is not None else sys.argv[1:]))
        if write_doc(text, cmd):
            print(f"\nwritten to {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
