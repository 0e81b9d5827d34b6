"""Circuit baselines (agents.drivers.circuit_baselines), their tuning cache and the toolkit on
circuits.

Smoke-sized: one-lap rollouts of the shipped (cached) tunings; training on a 5 s lap.
"""

import numpy as np
import pytest

from agents import baselines as B
from agents import cache
from agents.drivers import tuned as T
from agents.drivers.circuit_baselines import AdaptiveCruise, HillPulseGlide, LaunchCruiseRollDown
from agents.drivers.policy import ObsDecoder
from agents.drivers.rollout import rollout
from mvm_env.tasks import N_OBS_CIRCUIT

CIRCUIT_FAMILIES = ("constant", "adaptive_cruise", "launch_cruise", "pulse_glide")


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    """New tunings go to a temporary folder, never into the shipped agents/data."""
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))


@pytest.mark.parametrize("fmt", ["SilesiaLap", "SilesiaStop"])
@pytest.mark.parametrize("name", CIRCUIT_FAMILIES)
def test_shipped_circuit_baseline_finishes_in_time(fmt, name):
    """Every tuned circuit baseline (from the shipped cache) finishes the nominal car's race
    within the time limit, without a crash, with the stop made in SilesiaStop."""
    pol = B.get_baseline(name, fmt, tune_missing=False)
    r = rollout(pol, {"format": fmt})
    race = {k: v[0] for k, v in r["race"].items()}
    assert race["finished"] and race["dnf_reason"] is None, race
    assert race["time"] <= 190.9 + 1e-9 and race["laps"] == 1
    assert race["stops"] == (1 if fmt == "SilesiaStop" else 0)
    assert 30.0 < race["energy_Wh"] < 45.0
    assert r["return"][0] == pytest.approx(pol.tuned["return"], rel=1e-9)


def test_strong_is_the_best_tuned_circuit_baseline():
    strong = B.get_baseline("strong", "SilesiaStop", tune_missing=False)
    best = max(T.tuned_entry(f, "SilesiaStop", tune_missing=False)["return"]
               for f in CIRCUIT_FAMILIES)
    assert strong.tuned["return"] == best and strong.name in CIRCUIT_FAMILIES


def test_adaptive_cruise_finishes_a_windy_randomised_car():
    """Tuned on the nominal car, it re-plans from the time and distance left: a 4 m/s wind
    field with gusts and randomised cars (mass, grip, rolling resistance, battery) on it."""
    pol = B.get_baseline("adaptive_cruise", "SilesiaStop", tune_missing=False)
    cfg = {"format": "SilesiaStop", "randomize": True,
           "wind_ranges": {"speed": (4.0, 4.0), "from_deg": (0.0, 360.0),
                           "intensity": (0.36, 0.36)}}
    r = rollout(pol, cfg, seeds=[1, 2, 3])
    assert r["race"]["finished"].all(), r["race"]
    assert (r["race"]["stops"] == 1).all() and (r["race"]["time"] <= 190.9 + 1e-9).all()
    # a fixed-speed schedule tuned on the nominal car has no such margin: the same wind
    # changes the energy, so the seeds really drew different conditions
    assert np.ptp(r["race"]["energy_Wh"]) > 0.05


def test_circuit_policies_reset_their_state_per_row():
    dec = ObsDecoder({"format": "SilesiaLap"})
    for pol in (AdaptiveCruise(dec), LaunchCruiseRollDown(dec), HillPulseGlide(dec)):
        a = rollout(pol, {"format": "SilesiaLap", "time_limit": 3.0}, seeds=[0, 1])
        b = rollout(pol, {"format": "SilesiaLap", "time_limit": 3.0}, seeds=[0, 1])
        np.testing.assert_array_equal(a["return"], b["return"])


def test_no_brake_is_a1_zero_so_a_residual_can_brake():
    dec = ObsDecoder({"format": "SilesiaLap"})
    obs = np.zeros((1, N_OBS_CIRCUIT), dtype=np.float32)
    obs[0, 3] = 0.5        # mid-race, at rest, nothing due: drive, no brake
    obs[0, 4] = 0.5
    obs[0, 2] = 0.5
    a = AdaptiveCruise(dec)(obs)
    assert a[0, 1] == 0.0 and a[0, 0] > -1.0


def test_circuit_policy_on_a_straight_format_is_clear():
    with pytest.raises(ValueError, match="'Sprint' is not a circuit format"):
        AdaptiveCruise(ObsDecoder({"format": "Sprint"}))


def test_cache_key_differs_per_track_format_and_car(tmp_path):
    from mvm_env import CarParams
    from mvm_env.track import builtin

    key = T.config_key
    k_lap = key(T.task_config("SilesiaLap", {}))
    assert k_lap != key(T.task_config("SilesiaStop", {}))
    assert k_lap != key(T.task_config("SilesiaRace", {}))
    assert k_lap != key(T.task_config("SilesiaLap", {"track": "straight"}))
    assert k_lap != key(T.task_config("SilesiaLap", {"stop_zone": (100.0, 150.0)}))
    assert k_lap != key(T.task_config("SilesiaLap", {"wind": {"speed": 2.0}}))
    # a Track object is keyed by its content: the same road gives the same key
    t1, t2 = builtin("silesia_ring_2025"), builtin("silesia_ring_2025")
    assert key(T.task_config("SilesiaLap", {"track": t1})) == \
        key(T.task_config("SilesiaLap", {"track": t2}))
    assert key(T.task_config("SilesiaLap", {"track": t1})) != \
        key(T.task_config("SilesiaLap", {"track": builtin("straight")}))
    # a track file: by its bytes
    f = tmp_path / "t.csv"
    f.write_text("s,z\n0,0\n")
    g = tmp_path / "u.csv"
    g.write_text("s,z\n0,1\n")
    assert cache.track_key(str(f)) != cache.track_key(str(g))
    # another car: another parameter hash (the first half of the cache key)
    assert cache.params_hash(CarParams().replace(**{"body.m_driver": 90.0})) != cache.params_hash()
    # the straight formats keep the keys they always had (the shipped cache still matches)
    assert T.tuned_entry("traction", "Sprint", tune_missing=False)["return"] > 1.7


def test_bad_circuit_baseline_name_or_format_is_clear():
    with pytest.raises(ValueError, match="'adaptive_cruse'.*did you mean 'adaptive_cruise'"):
        B.get_baseline("adaptive_cruse", "SilesiaLap")
    with pytest.raises(ValueError, match="adaptive_cruise.*not tuned for Sprint"):
        B.get_baseline("adaptive_cruise", "Sprint")
    with pytest.raises(ValueError, match="traction.*not tuned for SilesiaLap"):
        B.get_baseline("traction", "SilesiaLap")
    with pytest.raises(ValueError, match="'SilesiaLapp'.*did you mean 'SilesiaLap'"):
        B.get_baseline("strong", "SilesiaLapp")
    from agents.cli.baselines import main

    with pytest.raises(SystemExit):
        main(["--format", "Silesia"])


SHORT = {"time_limit": 5.0}      # a 50-step lap (a DNF at the limit: the smoke only runs)


def test_train_and_evaluate_on_silesia_lap(tmp_path, capsys):
    """train.py's machinery on the circuit observation, residual on the strong
    circuit base (tuned on the short lap now, into the temporary cache), then evaluate.py."""
    pytest.importorskip("sb3_contrib")
    from agents.rl import experiment as F
    from agents.cli.evaluate import main as evaluate_main
    from agents.registry import load_sb3_policy

    from agents.experiments.circuit_learning import with_base

    # the file's base, the plan tracker, needs a feasible optimum: a 5 s lap has none
    run = F.train("ars", "SilesiaLap", out=tmp_path / "runs", timesteps=200, config=SHORT,
                  eval_freq=100, save_freq=100,
                  overrides={"n_delta": 2, "n_top": 1,
                             **with_base("ars", "mvm_env/SilesiaLap-v3", "strong")})
    cfg = F.read_config(run)
    assert cfg["env_id"] == "mvm_env/SilesiaLap-v3" and cfg["residual"]["base"] in \
        CIRCUIT_FAMILIES
    model, _, _ = F.load_run(run, which="final")
    assert model.observation_space.shape == (N_OBS_CIRCUIT,)
    pol = load_sb3_policy(run, which="final", fmt="SilesiaLap")
    obs = np.zeros((2, N_OBS_CIRCUIT), dtype=np.float32)
    assert pol(obs).shape == (2, 2)
    with pytest.raises(F.RunError, match="SilesiaLap"):
        load_sb3_policy(run, which="final", fmt="Sprint")
    code = evaluate_main(["--compare", "constant", "adaptive_cruise", str(run), "--format",
                          "SilesiaLap", "--no-plot", "--out", str(tmp_path / "eval")])
    out = capsys.readouterr().out
    assert code == 0 and "adaptive_cruise" in out and run.name in out
    assert (tmp_path / "eval" / "table.md").exists()


def test_cli_format_choices_accept_circuits():
    from agents.experiments import results_matrix as matrix, sweep

    for mod in (matrix, sweep):
        assert {"SilesiaLap", "SilesiaStop", "SilesiaRace"} <= set(mod.ALL_FORMATS)
    assert set(T.CIRCUIT_FORMATS) <= set(T.FORMATS)


def test_a_residual_on_a_circuit_base_can_brake():
    """a1 = 0 from the base: a positive brake correction brakes, a negative one does not."""
    from agents.drivers.policy import ConstantPolicy
    from agents.rl.residual import ResidualPolicy

    dec = ObsDecoder({"format": "SilesiaLap"})
    obs = np.zeros((1, N_OBS_CIRCUIT), dtype=np.float32)
    obs[0, 2:5] = (0.5, 0.5, 0.5)
    for brake, want in ((1.0, 0.02), (-1.0, -0.02)):
        pol = ResidualPolicy(AdaptiveCruise(dec), ConstantPolicy(0.0, brake), [0.2, 0.02])
        a1 = float(pol(obs)[0, 1])
        assert a1 == pytest.approx(want, abs=1e-6)
        assert (max(a1, 0.0) > 0.0) == (brake > 0.0)
