"""agents.experiments.results_matrix: which runs it trains, resumes or restarts, and what it
reads back."""

from agents.experiments import results_matrix as X


def test_commands_train_resume_or_restart(tmp_path):
    run = X.run_folder(tmp_path, 1, "ppo", "Eco")
    cmd = X._command(tmp_path, 1, "ppo", "Eco", ["--timesteps", "10"])
    assert "--resume" not in cmd and cmd[-2:] == ["--timesteps", "10"]
    assert cmd[cmd.index("--out") + 1] == str(tmp_path / "seed1")
    run.mkdir(parents=True)                  # died before its first checkpoint: restart
    assert "--resume" not in X._command(tmp_path, 1, "ppo", "Eco", [])
    assert not run.exists()
    run.mkdir(parents=True)                  # checkpoints sit in the run folder (Zoo layout)
    (run / "rl_model_64_steps.zip").write_bytes(b"PK")
    assert "--resume" in X._command(tmp_path, 1, "ppo", "Eco", [])
    assert not X._finished(run, "Eco")
    (run / "mvm_env-Eco-v3.zip").write_bytes(b"PK")
    assert X._finished(run, "Eco")


def test_train_stats_sum_the_wall_time_of_resumed_runs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "train_time.txt").write_text("1000 30.0\n2000 30.0\n")   # resumed once
    (b / "train_time.txt").write_text("2000 90.0\n")
    assert X._train_stats([a, b], "Sprint") == (2000, 75.0)


def test_the_tables_find_runs_in_the_zoo_layout(tmp_path):
    """config.yml sits in <run>/<env name>/, so the tables must not look for it in <run>."""
    done, half = X.run_folder(tmp_path, 0, "ars", "Eco"), X.run_folder(tmp_path, 1, "ars", "Eco")
    for r in (done, half):
        (r / "mvm_env-Eco-v3").mkdir(parents=True)
        (r / "mvm_env-Eco-v3" / "config.yml").write_text("{}\n")
    (done / "mvm_env-Eco-v3.zip").write_bytes(b"PK")
    (half / "rl_model_64_steps.zip").write_bytes(b"PK")       # unfinished: not in the tables
    (half / "best_model.zip").write_bytes(b"PK")
    assert X.trained_runs(tmp_path, "ars", "Eco", [0, 1, 2]) == [done]
