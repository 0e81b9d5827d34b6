"""agents.experiments.sweep: the grid, the search space, trial folders; on Ray the same scores as
the serial path, and a trial killed mid-way continues from its checkpoint.

The Ray tests train PPO for a few hundred steps (smoke size, ~10-20 s a trial) and share one
local Ray of 2 CPUs; ray is imported only there.
"""

import json
import math
from pathlib import Path

import pytest

from agents.experiments import sweep as S
from agents.experiments import sweep_trial as T

SMOKE_HP = {"n_steps": 64, "batch_size": 64, "n_epochs": 2}


def smoke_specs(out, seeds, timesteps=256, **kw):
    base = S.rl_base(out, timesteps=timesteps, n_envs=2, hp=SMOKE_HP, **kw)
    return S.grid_specs(base, ["Sprint"], ["ppo"], seeds)


def test_grid_is_the_product_in_a_fixed_order_with_unique_folders(tmp_path):
    base = S.rl_base(tmp_path, hp={"gamma": 0.99})
    specs = S.grid_specs(base, ["Sprint", "Eco"], ["ppo", "ars"], [0, 1], [5, None],
                         S.parse_hp_grid(["learning_rate=1e-4,3e-4"]))
    assert len(specs) == 2 * 2 * 2 * 2 * 2
    assert [(s["format"], s["algo"], s["seed"]) for s in specs[:5:4]] == [
        ("Sprint", "ppo", 0), ("Sprint", "ppo", 1)]
    assert specs[0]["hp"] == {"gamma": 0.99, "learning_rate": 1e-4}
    assert specs[0]["gear"] == 5.0 and specs[2]["gear"] is None
    keys = {T.trial_key(s) for s in specs}
    assert len(keys) == len(specs)
    assert T.trial_key(specs[0]).startswith("Sprint_ppo_seed0_i12=5_gamma=0.99_learning_rate=")
    # the matrix layout keeps the results matrix's run folders; a sweep's live in its trial folder
    m = S.grid_specs(S.rl_base(tmp_path, layout="matrix"), ["Eco"], ["sac"], [2])[0]
    assert T.run_root(m) == tmp_path / "seed2"
    assert T.run_root(specs[0]) == tmp_path / "trials" / T.trial_key(specs[0])


def test_hp_and_search_arguments():
    assert S.parse_hp_grid(["n_steps=64,128", "residual=None"]) == {
        "n_steps": [64, 128], "residual": [None]}
    search = S.parse_search(["learning_rate=loguniform:1e-5:1e-2", "n_epochs=int:3:20",
                             "gamma=choice:0.99,0.999"])
    space = S.optuna_space(search)
    assert space["hp/learning_rate"].log and space["hp/learning_rate"].high == 1e-2
    assert (space["hp/n_epochs"].low, space["hp/n_epochs"].high) == (3, 20)
    assert list(space["hp/gamma"].choices) == [0.99, 0.999]
    assert S._unflatten({"hp/gamma": 0.99}) == {"hp": {"gamma": 0.99}}
    for bad in (["lr=normal:0:1"], ["lr=uniform:2:1"], ["lr"]):
        with pytest.raises(ValueError):
            S.parse_search(bad)


def test_a_trial_folder_of_other_settings_is_not_reused(tmp_path):
    spec = smoke_specs(tmp_path, [0])[0]
    T._prepare(spec)
    T._prepare(dict(spec, crash_once="/x"))          # not part of what a trial computes
    with pytest.raises(T.TrialError, match="timesteps"):
        T._prepare(dict(spec, timesteps=512))
    (T.trial_dir(spec) / "result.json").write_text(json.dumps({"score": 1.5}))
    assert T.run_trial(spec)["score"] == 1.5       # a finished trial is only read back


def test_summary_files(tmp_path):
    rows = [{"format": "Sprint", "algo": "ppo", "seed": 0, "gear": None, "hp": {"a": 1},
             "score": 1.25, "status": "ok", "key": "k"},
            S._error_row(smoke_specs(tmp_path, [1])[0], "boom")]
    paths = S.write_summary(rows, tmp_path)
    text = paths["csv"].read_text()
    assert "a=1" in text and "error: boom" in text
    assert math.isnan(json.loads(paths["json"].read_text())[1]["score"])
    assert "| Sprint | ppo | 0 |" in S.summary_table(rows)


def test_matrix_and_gear_sweep_run_through_the_sweep(tmp_path, monkeypatch):
    import functools

    from agents.design import gear

    seen = []

    def fake_run(specs, search=None, samples=0, **kw):
        seen.append((specs, kw))
        return [{"key": T.trial_key(s), "status": "ok", "score": 1.0 + i,
                 "row": {"i12": s["gear"], "return": 1.0 + i, "controller": "traction",
                         "time": 17.0, "distance": 200.0, "energy_Wh": 20.0,
                         "finished": True}} for i, s in enumerate(specs)]

    monkeypatch.setattr(S, "run", fake_run)
    assert S.matrix_trials(tmp_path, ["ppo", "ars"], ["Eco"], [0, 1], serial=True,
                           workers=2)[0]["status"] == "ok"
    specs, kw = seen[-1]
    assert kw["serial"] and kw["workers"] == 2 and len(specs) == 4
    assert {T.run_root(s) for s in specs} == {tmp_path / "seed0", tmp_path / "seed1"}
    res = gear.gear_sweep("Sprint", ratios=[4, 6], out_dir=tmp_path / "g", plot=False,
                          trials=functools.partial(S.gear_trials, serial=True))
    specs, kw = seen[-1]
    assert [s["kind"] for s in specs] == ["gear", "gear"] and kw["serial"]
    assert res["best_i12"] == 6.0 and (tmp_path / "g" / "gear_sweep.md").exists()


def test_the_watcher_reports_a_checkpoint_even_when_they_come_as_fast_as_its_polls(
        tmp_path, monkeypatch):
    """The newest checkpoint counts once its size held for a poll; an older one at once (the
    callback writes a checkpoint whole before the next). Waiting for the newest alone never
    reported anything while a fast machine wrote one per poll, so the worker died only after
    its training had finished and the resume test saw a run resumed from 0."""
    from agents.rl.experiment import env_folder_name

    spec = smoke_specs(tmp_path, [0])[0]
    run = T.run_root(spec) / "ppo" / f"{env_folder_name(T._env_id('Sprint'))}_1"
    run.mkdir(parents=True)
    monkeypatch.setattr(T, "_normalized", lambda run: False)     # no VecNormalize to wait for
    seen = {}

    def write(steps):
        (run / f"rl_model_{steps}_steps.zip").write_bytes(b"x" * steps)

    assert T._complete_checkpoint(spec, seen) is None                 # none yet
    write(512)
    assert T._complete_checkpoint(spec, seen) is None                 # newest, unseen
    assert T._complete_checkpoint(spec, seen) == (512, run)           # held for a poll
    for steps in (1024, 1536, 2048):                                   # one per poll
        write(steps)
        assert T._complete_checkpoint(spec, seen) == (steps - 512, run)


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("optuna")
    S.init_ray(workers=2)
    yield ray
    ray.shutdown()


def test_ray_gives_the_serial_scores(tmp_path, local_ray):
    """Bitwise: a trial is the same process with the same environment on either path."""
    serial = S.run_serial(smoke_specs(tmp_path / "serial", [0, 1]))
    ray = S.run_ray(smoke_specs(tmp_path / "ray", [0, 1]), out=tmp_path / "ray", workers=2)
    assert [r["status"] for r in serial + ray] == ["ok"] * 4
    assert [r["score"] for r in ray] == [r["score"] for r in serial]
    assert serial[0]["score"] != serial[1]["score"]     # the seeds differ: a mix-up would show
    for r in ray:
        run = Path(r["run_dir"])
        assert run.parent.name == "ppo" and run.name == "mvm_env-Sprint-v3_1"
        assert (run / "mvm_env-Sprint-v3" / "config.yml").exists() and r["steps"] == 256
        assert run.is_relative_to(tmp_path / "ray" / "trials")


def test_a_killed_trial_resumes_from_its_checkpoint(tmp_path, local_ray):
    marker = tmp_path / "crashed"
    # ~10-25 s of training in 16 checkpoints: the worker dies at the first one it reports,
    # well before the end (the watcher reports one as soon as a newer one has begun; before
    # it did, a fast run that wrote a checkpoint per poll reported its first at the end)
    spec = smoke_specs(tmp_path, [0], timesteps=8192, save_freq=512)[0]
    spec["crash_once"] = str(marker)
    (row,) = S.run_ray([spec], out=tmp_path, workers=2)
    assert marker.exists(), "the worker was not killed"
    assert row["status"] == "ok" and row["steps"] == 8192
    assert 512 <= row["resumed_from"] < 8192             # not from zero
    log = (T.trial_dir(spec) / "trial.log").read_text()
    assert log.count("--- ") == 2 and f"resume from step {row['resumed_from']}" in log
