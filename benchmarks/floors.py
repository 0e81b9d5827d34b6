"""Check the declared dependency floors: a bare ``pip install mvm-env`` at the floor versions works.

    python benchmarks/floors.py                  # venv in a temp dir, removed afterwards
    python benchmarks/floors.py --dir /tmp/floors --keep
    python benchmarks/floors.py --pin numba==0.59.1     # probe one package below its floor

End to end, with only the standard library and pip:

1. read ``[project] dependencies`` from pyproject.toml; every entry must be ``name>=floor``;
2. create a venv and install exactly ``name==floor`` for each (binary wheels only);
3. build the project's wheel from a copy of the checkout (pip builds in-tree, so building
   from the checkout itself would write ``build/`` and ``*.egg-info`` into it), check that
   its only top-level package is mvm_env (the toolkit agents/ runs from the checkout), and
   install it with ``--no-deps``;
4. ``pip check`` (the floors satisfy the wheel's and each other's requirements);
5. from a directory outside the checkout (so it is not on sys.path), a smoke run: import
   mvm_env (no torch/SB3 imported), gym.make every registered id, reset and 50
   random steps, gym.make_vec(id, num_envs=4), simulate(5.0, 50.9) and its energy audit (also
   on the builtin track, which needs scipy and the package data), gymnasium's check_env on
   each env. Any warning fails the run.

It prints a table (package, floor, installed, pass/fail) and the time of each phase, and exits
non-zero on any failure.

FLOORS records the measured result: the lowest versions for which the smoke run passes (on
CPython 3.11, manylinux x86_64). tests/test_floors.py asserts pyproject.toml declares exactly
these. BELOW records what failed one release below each floor.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

#: Measured floors (benchmarks/floors.py passes with exactly these installed).
FLOORS = {
    "numpy": "1.23.2",
    "scipy": "1.9.2",
    "numba": "0.59",
    "gymnasium": "1.1",
}

#: What goes wrong below each floor (the other packages at their floors; CPython 3.11).
BELOW = {
    "numpy": "1.23.1 and older: no CPython 3.11 wheel",
    "scipy": "1.9.1 and older: no CPython 3.11 wheel",
    "numba": "0.58.1: compiling the physics kernels does not finish (RSS > 3 GB and growing "
             "after 9 min; 0.58.0: 11 GB after 20 min; 0.57.0: 8.5 GB after 28 min), where "
             "0.59.0 compiles and runs the whole smoke test in under 2 min",
    "gymnasium": "1.0.0: ImportError: cannot import name 'AutoresetMode' from "
                 "'gymnasium.vector' (mvm_env/vector.py; added in gymnasium 1.1)",
}

#: The wheel's top-level packages, exactly.
TOP_LEVEL = {"mvm_env"}

#: Not copied when building the wheel (as .gitignore, plus the VCS and the venv).
_IGNORE = (".git", ".venv", "venv", "__pycache__", "*.pyc", "*.egg-info", "build", "dist",
           "runs", "out", "logs", "eval", "videos", ".hypothesis", ".pytest_cache",
           ".ruff_cache", "*.nbi", "*.nbc", "jit_tmp*")

_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*?)\s*(;.*)?$")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_dependencies(pyproject: Path = REPO / "pyproject.toml") -> dict[str, str | None]:
    """``[project] dependencies`` as {canonical name: floor}; floor None if there is no >=."""
    with open(pyproject, "rb") as f:
        deps = tomllib.load(f)["project"]["dependencies"]
    out = {}
    for dep in deps:
        m = _REQ.match(dep)
        if not m:
            raise ValueError(f"cannot parse dependency {dep!r}")
        name, spec = canonical(m.group(1)), m.group(3)
        floors = re.findall(r">=\s*([0-9][^,\s]*)", spec)
        out[name] = floors[0] if len(floors) == 1 else None
    return out


def copy_source(dest: Path, src: Path = REPO) -> Path:
    """A copy of the checkout to build from, without VCS data, venvs, caches or build output."""
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns(*_IGNORE))
    return dest


def build_wheel(python: str | os.PathLike, out_dir: Path, *, isolation: bool = True,
                src: Path = REPO) -> Path:
    """Build the project's wheel with ``python -m pip wheel --no-deps`` from a copy of src."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mvm-src-") as tmp:
        copy = copy_source(Path(tmp) / "src", src)
        cmd = [str(python), "-m", "pip", "wheel", "--no-deps", "--no-cache-dir", "-q",
               "-w", str(out_dir), str(copy)]
        if not isolation:
            cmd.insert(5, "--no-build-isolation")
        _run(cmd)
    wheels = sorted(out_dir.glob("mvm_env-*.whl"))
    if len(wheels) != 1:
        raise RuntimeError(f"expected one mvm_env wheel in {out_dir}, found {wheels}")
    return wheels[0]


def wheel_top_level(wheel: Path) -> set[str]:
    """Top-level names in a wheel (packages and modules), without the .dist-info directory."""
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    top = {n.split("/", 1)[0] for n in names}
    top = {t.removesuffix(".py") for t in top if not t.endswith((".dist-info", ".data"))}
    return top


def wheel_problems(wheel: Path) -> list[str]:
    problems = []
    top = wheel_top_level(wheel)
    if top != TOP_LEVEL:
        problems.append(f"top-level names {sorted(top)}, expected {sorted(TOP_LEVEL)}")
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    junk = [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".nbi", ".nbc"))]
    if junk:
        problems.append(f"{len(junk)} cache files, e.g. {junk[0]}")
    if not any(n.startswith("mvm_env/data/tracks/") for n in names):
        problems.append("no mvm_env/data/tracks/* (package data)")
    return problems


def _release(v: str) -> tuple[int, ...]:
    """'1.1' and '1.1.0' -> (1, 1): the release part, trailing zeros dropped."""
    parts = [int(p) for p in re.match(r"[0-9]+(?:\.[0-9]+)*", v).group().split(".")]
    while len(parts) > 1 and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def _run(cmd, **kw):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run(cmd, check=True, **kw)


SMOKE = r'''
import importlib.metadata as md, json, sys, time, warnings
warnings.simplefilter("always")
caught = []
warnings.showwarning = lambda m, c, f, l, *a, **k: caught.append(f"{c.__name__}: {m} ({f}:{l})")
out = {"python": sys.version.split()[0], "versions": {}, "checks": {}, "warnings": caught}
t0 = time.perf_counter()
def check(name):
    def deco(fn):
        t = time.perf_counter()
        n = len(caught)
        try:
            fn()
            ok = len(caught) == n
            msg = "" if ok else "warned: " + " | ".join(caught[n:])[:600]
        except BaseException as e:
            import traceback
            ok, msg = False, f"{type(e).__name__}: {e}"[:600]
            traceback.print_exc()
        out["checks"][name] = {"ok": ok, "msg": msg, "s": round(time.perf_counter() - t, 2)}
    return deco

for p in PACKAGES:
    out["versions"][p] = md.version(p)

@check("import mvm_env")
def _():
    global mvm_env, gym
    import gymnasium as gym
    import mvm_env
    where = mvm_env.__file__
    assert not where.startswith(REPO), f"mvm_env imported from the checkout: {where}"
    out["mvm_env"] = mvm_env.__file__

@check("import mvm_env imports no torch/SB3")
def _():
    heavy = sorted(m for m in ("torch", "stable_baselines3", "sb3_contrib") if m in sys.modules)
    assert not heavy, f"import mvm_env imported {heavy}"

@check("gym.make + reset + 50 steps")
def _():
    for env_id in mvm_env.ENV_IDS:
        env = gym.make(env_id)
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs), (env_id, obs)
        env.action_space.seed(0)
        for _ in range(50):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs), (env_id, obs)
            if term or trunc:
                obs, info = env.reset()
        env.close()
    env = gym.make("mvm_env:mvm_env/Eco-v3")            # module:id syntax
    env.reset(seed=1)
    env.close()

@check("gym.make_vec(num_envs=4)")
def _():
    for env_id in mvm_env.ENV_IDS:
        envs = gym.make_vec(env_id, num_envs=4)
        assert type(envs).__name__ == "MVMRaceVectorEnv", type(envs)
        obs, info = envs.reset(seed=0)
        assert obs.shape[0] == 4 and envs.observation_space.contains(obs), obs.shape
        envs.action_space.seed(0)
        for _ in range(20):
            obs, r, term, trunc, info = envs.step(envs.action_space.sample())
            assert obs.shape[0] == 4 and r.shape == (4,)
        envs.close()

@check("simulate(5.0, 50.9) + energy audit")
def _():
    tel = mvm_env.simulate(5.0, 50.9)
    audit = tel.energy_audit()
    assert tel.x[-1] > 1.0, tel.x[-1]
    assert audit.residual_rel < 1e-6, audit.table()
    out["simulate"] = {"x_end": float(tel.x[-1]), "residual_rel": audit.residual_rel}

@check("simulate on silesia_ring_2025 (scipy)")
def _():
    tel = mvm_env.simulate(5.0, 50.9, track="silesia_ring_2025")   # package data, gaussian_filter1d
    audit = tel.energy_audit()
    assert tel.x[-1] > 1.0, tel.x[-1]
    assert audit.residual_rel < 1e-6, audit.table()

@check("check_env (no warnings)")
def _():
    from gymnasium.utils.env_checker import check_env
    for env_id in mvm_env.ENV_IDS:
        env = gym.make(env_id)
        check_env(env.unwrapped)
        env.close()

out["s"] = round(time.perf_counter() - t0, 2)
print("SMOKE-RESULT " + json.dumps(out))
'''


def smoke(python: Path, workdir: Path, packages, timeout: float | None = None) -> dict:
    """Run SMOKE with the venv's python in workdir; returns its result dict."""
    script = workdir / "smoke.py"
    script.write_text(f"PACKAGES = {sorted(packages)!r}\nREPO = {str(REPO)!r}\n" + SMOKE)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(PYTHONNOUSERSITE="1", PYTHONSAFEPATH="1",
               NUMBA_CACHE_DIR=str(workdir / "numba-cache"))
    try:
        proc = subprocess.run([str(python), str(script)], cwd=workdir, env=env,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"smoke run timed out after {timeout:g} s (numba compile?)") from None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("SMOKE-RESULT ")]
    if not lines:
        raise RuntimeError(f"smoke run crashed (rc {proc.returncode}):\n{proc.stdout}\n"
                           f"{proc.stderr[-4000:]}")
    if proc.stderr.strip():
        print(proc.stderr[-4000:], file=sys.stderr)
    return json.loads(lines[-1].removeprefix("SMOKE-RESULT "))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, default=None,
                    help="work directory (venv, wheel, smoke run); default a temp dir")
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
    ap.add_argument("--python", default=sys.executable,
                    help="interpreter for the venv (default: this one)")
    ap.add_argument("--timeout", type=float, default=1200.0,
                    help="time limit of the smoke run [s] (default 1200)")
    ap.add_argument("--pin", action="append", default=[], metavar="PKG==VER",
                    help="install this version instead of the floor (probe below a floor)")
    args = ap.parse_args(argv)

    times = {}
    t_all = time.perf_counter()
    failures = []

    floors = parse_dependencies()
    for name, floor in floors.items():
        if floor is None:
            failures.append(f"pyproject dependency {name!r} has no single '>=' floor")
    pins = {n: f for n, f in floors.items() if f is not None}
    for p in args.pin:
        name, _, ver = p.partition("==")
        if not ver:
            ap.error(f"--pin {p!r}: expected PKG==VER")
        pins[canonical(name)] = ver

    work = args.dir or Path(tempfile.mkdtemp(prefix="mvm-floors-"))
    work = work.resolve()
    if work.is_relative_to(REPO):
        ap.error("--dir must be outside the checkout (it must not be on sys.path)")
    if args.dir:
        if work.exists():
            shutil.rmtree(work)
        work.mkdir(parents=True)
    venv = work / "venv"
    py = venv / "bin" / "python"
    result = None
    installed = {}
    try:
        t = time.perf_counter()
        _run([args.python, "-m", "venv", str(venv)])
        times["venv"] = time.perf_counter() - t

        t = time.perf_counter()
        _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
              "--only-binary", ":all:", *(f"{n}=={v}" for n, v in pins.items())])
        times["install floors"] = time.perf_counter() - t

        t = time.perf_counter()
        wheel = build_wheel(py, work / "wheel")
        problems = wheel_problems(wheel)
        failures += [f"wheel {wheel.name}: {p}" for p in problems]
        print(f"wheel {wheel.name}: top level {sorted(wheel_top_level(wheel))}")
        _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps",
              str(wheel)])
        listed = subprocess.run([str(py), "-m", "pip", "list", "--format=json",
                                 "--disable-pip-version-check"], capture_output=True, text=True)
        installed = {canonical(d["name"]): d["version"] for d in json.loads(listed.stdout)}
        check = subprocess.run([str(py), "-m", "pip", "check"], capture_output=True, text=True)
        if check.returncode:
            failures.append("pip check: " + check.stdout.strip().replace("\n", "; "))
        times["wheel + pip check"] = time.perf_counter() - t

        t = time.perf_counter()
        run_dir = work / "run"
        run_dir.mkdir()
        result = smoke(py, run_dir, pins, timeout=args.timeout)
        times["smoke"] = time.perf_counter() - t
    except (subprocess.CalledProcessError, RuntimeError) as e:
        failures.append(f"{type(e).__name__}: {e}")
    finally:
        if not args.keep and not args.dir:
            shutil.rmtree(work, ignore_errors=True)
    times["total"] = time.perf_counter() - t_all

    ok_smoke = result is not None and all(c["ok"] for c in result["checks"].values())
    print(f"\n{'package':<12} {'floor':<8} {'installed':<10} result")
    for name in sorted(pins):
        floor = floors.get(name) or "-"
        inst = installed.get(name, "?")
        same = inst != "?" and _release(inst) == _release(pins[name])
        status = "pass" if ok_smoke and same and floor != "-" else "FAIL"
        note = "" if pins[name] == floor else f"  (pinned {pins[name]})"
        print(f"{name:<12} {floor:<8} {inst:<10} {status}{note}")
    if result:
        print(f"\nsmoke run (python {result['python']}, mvm_env from {result.get('mvm_env')}):")
        for name, c in result["checks"].items():
            print(f"  {'ok  ' if c['ok'] else 'FAIL'} {name:<36} {c['s']:6.1f} s  {c['msg']}")
        if not ok_smoke:
            failures.append("smoke run failed")
        elif result["warnings"]:
            failures.append("warnings: " + " | ".join(result["warnings"]))
    print("\ntimes: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
    if args.keep or args.dir:
        print(f"work directory: {work}")
    for f in failures:
        print("FAIL:", f)
    print("RESULT:", "FAIL" if failures else "PASS")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
