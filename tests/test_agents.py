"""Policies, baselines, tuning, evaluation and the gear sweep (smoke-sized: short races)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import baselines as B
from agents import cache
from agents.drivers import straight_baselines as SB
from agents.drivers import tuned as T
from agents.evaluation.scores import bootstrap_ci, iqm, normalized_score
from agents.drivers.rollout import rollout
from agents.drivers.policy import (ConstantPolicy, FunctionPolicy, ObsDecoder, Policy,
                                   SchedulePolicy, volts_to_action)
from mvm_env import simulate
from mvm_env.env import OBS_NAMES
from mvm_env.physics import DEFAULT_DT

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    """New tunings go to a temporary folder, never into the shipped agents/data."""
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))
SHORT = {"format": "Sprint", "distance": 20.0}      # a 20 m sprint: ~4 s, 40 control steps


def test_policy_shapes_single_and_batch():
    dec = ObsDecoder({"format": "Eco"})
    pols = [ConstantPolicy(0.3), SB.TractionPolicy(dec), SB.PulseGlidePolicy(dec),
            SchedulePolicy([50.9, 0.0], [0.0, 100.0], 0.1, dec),
            FunctionPolicy(lambda o: np.ones((len(o), 2)) * 3.0)]
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, (5, len(OBS_NAMES))).astype(np.float32)
    for p in pols:
        assert isinstance(p, Policy)
        p.reset()
        a1, a5 = p(obs[0]), p(obs)
        assert a1.shape == (2,) and a5.shape == (5, 2), p.name
        assert np.all(np.abs(a5) <= 1.0), p.name
        np.testing.assert_allclose(a5[0], a1, err_msg=p.name)
    with pytest.raises(ValueError, match="shape"):
        pols[0](np.zeros((2, 2, 13)))


def test_full_voltage_matches_simulate_and_idle_is_a_dnf():
    r = rollout(ConstantPolicy(1.0), SHORT, seeds=[0])
    tel = simulate(6.0, 50.9, control_dt=0.1, record_dt=DEFAULT_DT)
    assert r["race"]["finished"][0]
    assert r["race"]["time"][0] == pytest.approx(tel.time_to(20.0), abs=2e-4)
    idle = rollout(ConstantPolicy(-1.0), {"format": "Sprint", "time_limit": 2.0}, seeds=[0])
    assert not idle["race"]["finished"][0] and idle["race"]["distance"][0] == 0.0
    assert idle["return"][0] == pytest.approx(-2.0)      # no progress, -w_t, -w_dnf


def test_schedule_policy_replays_by_time():
    dec = ObsDecoder(SHORT)
    V = np.r_[np.full(10, 50.9), np.zeros(90)]
    r_sched = rollout(SchedulePolicy(V, np.zeros(100), 0.1, dec), SHORT, seeds=[0])
    tel = simulate(10.0, V, control_dt=0.1)
    assert r_sched["race"]["time"][0] == pytest.approx(tel.time_to(20.0), abs=0.02)
    with pytest.raises(ValueError, match="control_dt"):
        SchedulePolicy(V, np.zeros(100), 0.05, dec)


def test_per_row_parameters_act_per_row():
    dec = ObsDecoder(SHORT)
    pol = SB.TractionPolicy(dec, V0=np.array([5.0, 50.9]), k=np.array([0.0, 0.0]))
    a = pol(np.zeros((2, len(OBS_NAMES)), dtype=np.float32))
    np.testing.assert_allclose(a[:, 0], volts_to_action([5.0, 50.9], 50.9), atol=1e-6)


def test_shipped_traction_baseline_beats_full_voltage_on_sprint():
    full = rollout(B.get_baseline("full", "Sprint"), {"format": "Sprint"}, seeds=[0])
    tc = B.get_baseline("traction", "Sprint", tune_missing=False)
    r = rollout(tc, {"format": "Sprint"}, seeds=[0])
    assert r["race"]["time"][0] < full["race"]["time"][0] - 0.03
    assert r["return"][0] == pytest.approx(tc.tuned["return"], abs=1e-6)  # cache == replay


def test_tuning_caches_by_car_hash(tmp_path):
    e1 = T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path, budget="smoke")
    assert e1["params"]["u"] == pytest.approx(1.0)     # a sprint wants full voltage
    data = json.loads((tmp_path / "baselines_Sprint.json").read_text())
    (key, ent), = data["entries"].items()
    h = cache.params_hash()
    assert key.startswith(h[:16]) and ent["_meta"]["params_hash"] == h
    # a second call reads the cache (no tuning: a missing entry would raise here)
    e2 = T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path,
                       tune_missing=False)
    assert e2 == e1
    from mvm_env import CarParams
    with pytest.raises(KeyError, match="no tuned"):
        T.tuned_entry("constant", "Sprint", CarParams().replace(i12=5.0), SHORT,
                      cache_dir=tmp_path, tune_missing=False)


def test_retune_keeps_the_better_of_cached_and_new(tmp_path):
    e1 = T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path, budget="smoke")
    path = tmp_path / "baselines_Sprint.json"
    data = json.loads(path.read_text())
    (key, ent), = data["entries"].items()
    ent["constant"] = dict(e1, params={"u": 0.0}, **{"return": e1["return"] + 1.0})
    path.write_text(json.dumps(data))
    kept = T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path,
                         budget="smoke", retune=True)
    assert kept["params"]["u"] == 0.0          # the cached one scores "higher": kept
    ent["constant"] = dict(e1, params={"u": 0.0}, **{"return": e1["return"] - 1.0})
    path.write_text(json.dumps(data))
    new = T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path,
                        budget="smoke", retune=True)
    assert new["params"]["u"] == pytest.approx(1.0) and new["return"] == e1["return"]
    assert T.tuned_entry("constant", "Sprint", config=SHORT, cache_dir=tmp_path,
                         tune_missing=False) == new       # and written back


def test_de_tuner_improves_on_its_start(tmp_path):
    from agents.drivers.tuning import de_tune

    dec = ObsDecoder(SHORT)
    cfg = {"format": "Sprint", "distance": 20.0}
    make = lambda X: SB.TractionPolicy(dec, V0=X[:, 0], k=X[:, 1])   # noqa: E731
    start = rollout(make(np.array([[10.0, 2.0]])), cfg, seeds=[0])["return"][0]
    r = de_tune(make, [(5.0, 50.9), (0.0, 30.0)], cfg, x0=[10.0, 2.0], popsize=3, maxiter=2)
    assert r["score"] > start


def test_baseline_errors_name_the_value(tmp_path):
    with pytest.raises(ValueError, match="'tracton'.*did you mean 'traction'"):
        B.get_baseline("tracton", "Sprint")
    with pytest.raises(ValueError, match="'Sprnt'.*did you mean 'Sprint'"):
        B.get_baseline("full", "Sprnt")
    with pytest.raises(ValueError, match="pulse_glide.*not tuned for Sprint"):
        B.get_baseline("pulse_glide", "Sprint")
    (tmp_path / "baselines_Sprint.json").write_text("{not json")
    with pytest.raises(ValueError, match="baselines_Sprint.json: corrupt"):
        B.get_baseline("constant", "Sprint", cache_dir=tmp_path)


def test_iqm_bootstrap_and_normalized_score():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])
    assert iqm(x) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))   # the outlier is trimmed
    lo, hi = bootstrap_ci(x, n_boot=500)
    assert lo <= iqm(x) <= hi and lo < hi
    assert bootstrap_ci([1.5]) == (1.5, 1.5)
    assert normalized_score(1.0, 0.0, 2.0) == pytest.approx(0.5)
    assert np.isnan(normalized_score(1.0, 2.0, 2.0))


def _evaluate_cli(*argv):
    """evaluate.py's main() in this process: (exit code, stdout, stderr)."""
    import contextlib
    import importlib
    import io

    sys.path.insert(0, str(ROOT))
    try:
        mod = importlib.import_module("evaluate")
    finally:
        sys.path.remove(str(ROOT))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = mod.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_evaluate_cli_on_a_baseline_writes_table_and_files(tmp_path):
    out = tmp_path / "ev"
    code, stdout, stderr = _evaluate_cli("--compare", "full", "traction", "--format", "Sprint",
                                         "--out", str(out))
    assert code == 0, stderr
    assert "| traction" in stdout and "J/J*" in stdout and "NS" in stdout
    for f in ("table.md", "episodes.csv", "summary.json", "traces_time.png",
              "traces_distance.png"):
        assert (out / f).stat().st_size > 0, f
    s = json.loads((out / "summary.json").read_text())
    rows = {r["policy"]: r for r in s["rows"]}
    assert rows["traction"]["time"] < rows["full"]["time"]
    assert rows["full"]["return"] == pytest.approx(s["reference"]["J_const"])


def _fake_run(tmp_path, env_id="mvm_env/TimeTrial-v3"):
    """A run folder in the RL Zoo layout with its config but no model."""
    name = env_id.replace("/", "-")
    run = tmp_path / "ppo" / f"{name}_1"
    (run / name).mkdir(parents=True)
    (run / name / "config.yml").write_text("policy: MlpPolicy\nnormalize: true\n")
    (run / name / "args.yml").write_text(f"algo: ppo\nenv: {env_id}\nseed: 0\n")
    return run


def test_evaluate_bad_inputs_are_clear(tmp_path):
    def err(argv):
        code, stdout, stderr = _evaluate_cli(*argv)
        assert code == 2, stdout
        return stderr

    assert "nope/run: not a run folder" in err(["nope/run", "--format", "Sprint",
                                                "--no-plot"])
    assert "did you mean 'traction'" in err(["tracton", "--no-plot"])
    run = _fake_run(tmp_path)
    msg = err([str(run), "--format", "Sprint", "--no-plot"])
    assert "mvm_env-TimeTrial-v3.zip: model file not found" in msg
    (run / "best_model.zip").write_bytes(b"garbage")
    assert "best_model.zip: corrupt model file" in err([str(run), "--no-plot"])


def test_gear_sweep_short_sprint(tmp_path):
    from agents.design.gear import gear_sweep, parse_ratios

    assert parse_ratios("3:4:0.5") == [3.0, 3.5, 4.0]
    with pytest.raises(ValueError, match="lo:hi:step"):
        parse_ratios("4:3:1")
    res = gear_sweep("Sprint", ratios=[4.0, 12.0], out_dir=tmp_path, config={"distance": 10.0},
                     budget=T.BUDGETS["smoke"])
    assert res["best_i12"] == max(res["rows"], key=lambda r: r["return"])["i12"]
    assert (tmp_path / "gear_sweep.png").exists() and (tmp_path / "gear_sweep.json").exists()
    assert "| 12 |" in res["table"]
