"""Never silent: fuzz cases and reproducers of the integrator and env.

Each of these once ended in a segfault, a silently wrong result or an unclear
exception; each must end in a clear error (ParameterError, ValueError or PhysicsError naming
the car, the field or the config key) or in a correct result (finite, the energy audit
closed, fuzz.AUDIT_TOL). Cases run in worker processes of the fuzz harness
(benchmarks/fuzz.py), so a segfault fails its test instead of killing pytest.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
import fuzz  # noqa: E402  (benchmarks/fuzz.py)

OK = ("ok", "clear_error")
ROOT = Path(__file__).parent.parent


def _report(results, specs):
    by_id = {s["id"]: s for s in specs}
    bad = [r for r in results.values() if r["cls"] not in OK]
    lines = [f"{len(bad)} of {len(results)} cases neither ok nor a clear error:"]
    for r in sorted(bad, key=lambda r: r["id"])[:15]:
        lines.append(f"- {r['id']}: {r['cls']} ({r.get('sub')}): {str(r.get('msg'))[:300]}")
        lines.append(textwrap.indent(fuzz.snippet(by_id[r["id"]], 0), "    "))
    return "\n".join(lines)


def _pool(specs, timeout=60.0):
    for s in specs:
        s.setdefault("seed", 0)
    res = fuzz.run_pool(specs, workers=2, timeout=timeout)
    assert set(res) == {s["id"] for s in specs}
    return res


# --- the fast fuzz -----------------------------------------------------------------------------

def test_fuzzed_cars_end_in_a_clear_error_or_an_audited_result():
    """300 fuzzed cars through simulate() (2-5 s of launch, cruise, coast, brake)."""
    specs = [s for s in (fuzz.car_case(0, i) for i in range(400)) if s["kind"] == "sim"][:300]
    res = _pool(specs)
    assert all(r["cls"] in OK for r in res.values()), _report(res, specs)


def test_fuzzed_configs_end_in_a_clear_error_or_a_correct_result():
    """simulate() arguments and env configs (dt, control_dt, physics_dt, y0, durations ...);
    cases that ask for >= 1e7 RK4 steps may take their time and are left out."""
    specs = [s for s in (fuzz.car_case(0, i) for i in range(1200))
             if s["kind"] in ("sim_cfg", "env_cfg")
             and not (fuzz.rk4_steps_requested(s) or 0) >= 1e7][:120]
    res = _pool(specs)
    assert all(r["cls"] in OK for r in res.values()), _report(res, specs)


def test_env_steps_with_random_cars_and_nan_actions():
    """20,000 car-steps: randomised and fuzzed valid cars, single and vector envs."""
    specs = [fuzz.env_case(0, j, steps=2000) for j in range(10)]
    res = _pool(specs, timeout=120.0)
    assert all(r["cls"] in OK for r in res.values()), _report(res, specs)
    # a case that ends in a clear error (an invalid fuzzed car) stops early
    assert sum(r.get("steps", 0) + r.get("nan_actions", 0) for r in res.values()) >= 16000
    assert all(r.get("counts", {}).get("silent_wrong: nan_action_accepted", 0) == 0
               for r in res.values())


# --- reproducers of past failures -----------------------------------------------------------------

def _run_py(code, timeout=300):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT)] + sys.path))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(ROOT))


ENV_LOOP = """
import json, math, numpy as np, gymnasium as gym, mvm_env
from mvm_env import ParameterError, PhysicsError
gym.logger.min_level = 50
out = {"steps": 0, "errors": [], "nonfinite": 0, "other": []}
"""


def test_vector_env_physics_dt_0_01_full_throttle_does_not_crash():
    """Issue: make(Sprint, physics_dt=0.01) x 4 envs, 600 steps of [1, -1]: SIGSEGV (rc 139)."""
    code = ENV_LOOP + """
env = gym.make_vec("mvm_env/Sprint-v3", num_envs=4, config={"physics_dt": 0.01})
env.reset(seed=0)
a = np.tile([1.0, -1.0], (4, 1)).astype(np.float32)
for k in range(600):
    try:
        obs, r, te, tr, info = env.step(a)
    except (PhysicsError, ValueError) as e:
        out["errors"].append(str(e)); env.reset(seed=k)
        continue
    out["steps"] += 1
    out["nonfinite"] += int(not (np.isfinite(obs).all() and np.isfinite(r).all()))
print(json.dumps(out))
"""
    p = _run_py(code)
    assert p.returncode == 0, f"rc {p.returncode}: {p.stderr[-2000:]}"
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["nonfinite"] == 0
    for msg in out["errors"]:
        assert "car " in msg and "physics_dt" in msg or "step" in msg, msg   # says the cause


@pytest.mark.parametrize("physics_dt", [0.002, 0.005, 0.01, 0.02, 0.05])
def test_large_physics_dt_is_never_silent_nan(physics_dt):
    """Issue: physics_dt from 0.002 to 0.05 gives NaN observations and rewards, no error."""
    specs = []
    for j, fmt in enumerate(fuzz.FORMATS):
        s = fuzz.env_case(0, j, steps=600)
        s["id"] = f"pdt{physics_dt}-{fmt}-{j}"
        s["env"] = dict(s["env"], format=fmt, vec=0, config={"physics_dt": physics_dt,
                                                              "randomize": True})
        specs.append(s)
    res = _pool(specs, timeout=120.0)
    assert all(r["cls"] in OK for r in res.values()), _report(res, specs)


def test_control_dt_equal_physics_dt_1s_cannot_win_the_sprint():
    """Issue: control_dt = physics_dt = 1.0 finishes the Sprint in 1.2e-6 s on 3.7e6 Wh."""
    code = ENV_LOOP + """
env = gym.make("mvm_env/Sprint-v3", config={"control_dt": 1.0, "physics_dt": 1.0})
env.reset(seed=0)
ret = 0.0
try:
    for k in range(100):
        obs, r, te, tr, info = env.step(np.array([1.0, -1.0], np.float32))
        ret += r
        if te or tr:
            out["race"] = info.get("race"); break
except (PhysicsError, ValueError) as e:
    out["errors"].append(str(e))
out["ret"] = ret
print(json.dumps(out, default=str))
"""
    p = _run_py(code)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    if not out["errors"]:
        race = out["race"]
        assert race["time"] > 5.0 and race["energy_Wh"] < 100.0, race
        assert out["ret"] < 1.9


def test_physics_dt_1e_300_is_a_value_error():
    """Issue: physics_dt = 1e-300 raises a numba TypingError."""
    code = ENV_LOOP + """
try:
    env = gym.make("mvm_env/Sprint-v3", config={"physics_dt": 1e-300})
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0], np.float32))
    out["other"].append("accepted")
except ValueError as e:
    out["errors"].append(str(e))
except Exception as e:
    out["other"].append(f"{type(e).__name__}: {e}"[:500])
print(json.dumps(out))
"""
    p = _run_py(code)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert not out["other"] and "physics_dt" in out["errors"][0], out


def test_physics_dt_1e_9_is_refused_or_fast():
    """Issue: physics_dt = 1e-9 takes over 40 s for one step (1e8 RK4 steps)."""
    code = ENV_LOOP + """
import time
try:
    env = gym.make("mvm_env/Sprint-v3", config={"physics_dt": 1e-9})
    env.reset(seed=0)
    t0 = time.perf_counter()
    env.step(np.array([1.0, -1.0], np.float32))
    out["step_s"] = time.perf_counter() - t0
except ValueError as e:
    out["errors"].append(str(e))
print(json.dumps(out))
"""
    p = _run_py(code, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["errors"] and "physics_dt" in out["errors"][0] or out.get("step_s", 1e9) < 10.0


def test_make_vec_sets_max_episode_steps_from_the_config():
    """Issue: make_vec(Eco, control_dt=0.05) keeps 1450 steps against 2880 race steps."""
    import gymnasium as gym

    import mvm_env  # noqa: F401
    env = gym.make_vec("mvm_env/Eco-v3", num_envs=2, config={"control_dt": 0.05})
    assert env.unwrapped.max_episode_steps >= 2880


# --- the fuzz run's failures (benchmarks/fuzz.py --cars 10000 --env-steps 1e6 --seed 0) ---------
# two cases of every failure group but the requests for >= 1e7 RK4 steps (slow by request);
# "class | subclass | what" as that run found them on HEAD before the kernel work

FUZZ_FAILURES = [
    ("car-107", "silent_wrong | audit | front_wheels.J_f"),
    ("car-1502", "silent_wrong | audit | front_wheels.J_f"),
    ("car-864", "silent_wrong | audit | several changes"),
    ("car-886", "silent_wrong | audit | several changes"),
    ("car-98", "silent_wrong | audit | body.m_car"),
    ("car-2158", "silent_wrong | audit | body.m_car"),
    ("car-1531", "other_exception | ValueError: cannot convert float NaN to integer (control_dt)"),
    ("car-2246", "other_exception | ValueError: cannot convert float NaN to integer (record_dt)"),
    ("car-773", "silent_wrong | nonfinite | sim.y0"),
    ("car-1389", "silent_wrong | nonfinite | sim.y0"),
    ("car-1604", "other_exception | OverflowError: int too big to convert (simulate dt=1e-300)"),
    ("car-2240", "other_exception | OverflowError: int too big to convert (physics_dt=1e-300)"),
    ("car-1", "silent_wrong | audit | sim.dt"),
    ("car-288", "silent_wrong | audit | sim.dt"),
    ("car-1622", "other_exception | OverflowError: cannot convert float infinity (record_dt)"),
    ("car-2101", "other_exception | OverflowError: cannot convert float infinity (record_dt)"),
    ("env-46", "silent_wrong | env audit | physics_dt 0.0037"),
    ("env-47", "silent_wrong | env audit | physics_dt 0.0037"),
    ("car-214", "silent_wrong | audit | tyre.v_eps"),
    ("car-243", "silent_wrong | audit | tyre.v_eps"),
    ("car-1775", "silent_wrong | audit | motor.R_s"),
    ("car-2062", "silent_wrong | audit | motor.R_s"),
    ("car-1857", "other_exception | OverflowError: Python int too large (record_dt=1e300)"),
    ("car-2080", "other_exception | OverflowError: Python int too large (record_dt=1e300)"),
    ("car-1349", "silent_wrong | audit | tyre.c3"),
    ("car-1445", "silent_wrong | audit | tyre.c3"),
    ("car-242", "silent_wrong | audit | tyre.R"),
    ("car-368", "silent_wrong | audit | tyre.R"),
    ("car-775", "unclear_error | ValueError: Maximum allowed dimension exceeded (duration)"),
    ("car-927", "unclear_error | ValueError: Maximum allowed dimension exceeded (duration)"),
    ("car-1938", "silent_wrong | env audit | default car, default physics_dt"),
    ("car-4171", "silent_wrong | env audit | default car, physics_dt 0.002"),
    ("car-22", "silent_wrong | audit | motor.R_r"),
    ("car-599", "silent_wrong | audit | motor.R_r"),
    ("car-1246", "silent_wrong | audit | sim.y0"),
    ("car-2449", "silent_wrong | audit | sim.y0"),
    ("car-1165", "silent_wrong | audit | battery.V_batt"),
    ("car-2750", "silent_wrong | audit | battery.V_batt"),
    ("car-3682", "silent_wrong | audit | brakes.M_brake_max"),
    ("car-5879", "silent_wrong | audit | brakes.M_brake_max"),
    ("car-1320", "silent_wrong | audit | tyre.v_eps, tyre.c3"),
    ("car-3035", "silent_wrong | audit | tyre.v_eps, tyre.c3"),
    ("car-1871", "silent_wrong | audit | front_wheels.m_f, tyre.v_eps"),
    ("car-1907", "silent_wrong | audit | tyre.c3, motor.R_s"),
    ("car-2381", "silent_wrong | audit | tyre.R, tyre.v_eps"),
    ("car-3400", "silent_wrong | audit | body.g, battery.R_batt"),
    ("car-3757", "silent_wrong | audit | tyre.v_eps, motor.R_r"),
    ("car-4081", "silent_wrong | audit | front_wheels.m_f"),
    ("car-4554", "silent_wrong | audit | battery.V_batt, tyre.c2"),
    ("car-5425", "silent_wrong | audit | tyre.c1"),
    ("car-7083", "silent_wrong | audit | tyre.R, body.m_car"),
    ("car-7450", "silent_wrong | audit | brakes.M_brake_max, powertrain.i12"),
    ("car-7574", "segfault | simulate y0[omega_b] = inf: the M_res table search runs off"),
    ("car-8989", "silent_wrong | audit | tyre.c3, front_wheels.J_f"),
]


@pytest.fixture(scope="module")
def fuzz_failures():
    specs = [fuzz.spec_for(0, case_id) for case_id, _ in FUZZ_FAILURES]
    return _pool(specs, timeout=120.0), {s["id"]: s for s in specs}


@pytest.mark.parametrize("case_id, found", FUZZ_FAILURES, ids=[c for c, _ in FUZZ_FAILURES])
def test_fuzz_failures_are_fixed(fuzz_failures, case_id, found):
    res, specs = fuzz_failures
    r = res[case_id]
    assert r["cls"] in OK, f"{found}: now {r['cls']}: {r.get('msg')}\n" + fuzz.snippet(
        specs[case_id], 0)


def test_segfault_case_in_a_warm_worker():
    """The segfault needs a worker that has run other cases (it reads past the table's end,
    so it depends on the heap): every y0 case of the seed-0 run, in sequence."""
    specs = [s for s in (fuzz.car_case(0, i) for i in range(10000))
             if s["kind"] == "sim_cfg" and s["sim"].get("y0") is not None]
    res = fuzz.run_pool([dict(s, seed=0) for s in specs], workers=1, timeout=60.0)
    assert all(r["cls"] in OK for r in res.values()), _report(res, specs)


# --- cars inside the allowed ranges that the fixed 2e-4 s step integrates wrongly --------------
# (from benchmarks/fuzz.py --cars 10000 --seed 0 on the validated ranges; each alone)

SEGS_LAUNCH_BRAKE = [(15, 1.0, 0.0), (10, 0.3, 0.0), (10, 0.0, 0.0), (10, 0.0, 0.6), (5, 0.0, 1.0)]


@pytest.mark.parametrize("changes", [
    {"motor.R_s": 17.69},                                   # once: x = 8.3 m, 195 E_batt
    {"motor.R_r": 11.35},
    {"motor.R_r": 24.99, "battery.V_batt": 16.69},
    {"body.m_car": 1959.0, "rear_wheels.m_b": 44.8},
    {"front_wheels.J_f": 0.001125, "model.body": "paper", "model.battery": "paper"},
    {"tyre.R": 0.495, "model.body": "paper", "model.battery": "paper"},
    {"tyre.v_eps": 0.01067},
    {"tyre.c3": 53.28, "motor.R_r": 0.202},
    {"battery.V_batt": 12.01},
    {"tyre.c3": 37.5, "tyre.v_eps": 0.124, "body.g": 24.59},
])
def test_valid_stiff_cars_are_integrated_correctly_or_refused(changes):
    spec = {"id": "stiff", "kind": "sim", "changes": changes, "sim": {
        "duration": 5.0, "control_dt": 0.1, "dt": None, "record_dt": None, "y0": None,
        "track": None, "segments": SEGS_LAUNCH_BRAKE, "schedule": "segments"}}
    fuzz.build_car(changes)                                  # a valid car
    r = fuzz.run_case(spec)
    assert r["cls"] in OK, r


def test_explicit_large_dt_is_audited():
    """simulate(dt=1e-3): an audit drift beyond its tolerance must raise PhysicsError."""
    spec = {"id": "dt", "kind": "sim", "changes": {}, "sim": {
        "duration": 5.0, "control_dt": 0.1, "dt": 1e-3, "record_dt": None, "y0": None,
        "track": None, "segments": SEGS_LAUNCH_BRAKE, "schedule": "segments"}}
    assert fuzz.run_case(spec)["cls"] in OK


@pytest.mark.parametrize("kw", [
    {"duration": 1e300}, {"dt": 1e-300}, {"y0": (2, 1e300)}, {"y0": (4, float("inf"))},
    {"y0": (1, float("nan"))}, {"y0": (10, -1e300)},
])
def test_simulate_arguments_give_clear_errors(kw):
    sim = {"duration": 1.0, "control_dt": 0.1, "dt": None, "record_dt": None, "y0": None,
           "track": None, "segments": [(10, 0.8, 0.0)], "schedule": "segments"}
    sim.update({k: (list(v) if k == "y0" else v) for k, v in kw.items()})
    if "duration" in kw:
        sim["segments"] = None
    spec = {"id": "args", "kind": "sim_cfg", "changes": {}, "sim": sim, "timeout": 30.0}
    res = _pool([spec])
    assert res["args"]["cls"] in OK, res["args"]


def test_default_car_in_the_env_closes_its_audit():
    """The default car at the default physics_dt, EnergyBudget with a 1 s time limit and
    control_dt 0.2 (car-1938: residual 2.6e-6 of E_batt after random 'wide' actions)."""
    r = fuzz.run_case(dict(fuzz.spec_for(0, "car-1938"), seed=0))
    assert r["cls"] in OK, r


def test_tables_end_the_search():
    """A state at +inf must not walk the table search past its end (lookup._segment)."""
    code = ENV_LOOP + """
from mvm_env import simulate
from mvm_env.physics import N_STATE
y0 = np.zeros(N_STATE); y0[4] = math.inf
try:
    simulate(0.5, 50.9, y0=y0, control_dt=0.1)
    out["other"].append("accepted")
except (PhysicsError, ValueError) as e:
    out["errors"].append(str(e))
print(json.dumps(out))
"""
    p = _run_py(code)
    assert p.returncode == 0, f"rc {p.returncode}: {p.stderr[-2000:]}"
    assert json.loads(p.stdout.strip().splitlines()[-1])["errors"]
