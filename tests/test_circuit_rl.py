"""circuit_rl: the residual base override, the pooled row over runs, the run finder."""

import math

import numpy as np
import pytest

from mvm_lab.circuit_rl import finished_runs, main, pooled_row, with_base
from mvm_lab.sb3_factory import RESIDUAL


def test_the_base_override_changes_only_the_residual_base():
    hp = with_base("ars", "mvm_env/SilesiaLap-v3", "pulse_glide")
    names = [next(iter(w)) for w in hp["env_wrapper"]]
    assert names == [RESIDUAL, "mvm_lab.paired.PairedConditions"]
    assert hp["env_wrapper"][0][RESIDUAL] == {"base": "pulse_glide", "scale": [0.2, 0.0]}
    ppo = with_base("ppo", "mvm_env/Sprint-v3", "traction")["env_wrapper"]
    assert [next(iter(w)) for w in ppo] == [RESIDUAL]
    assert ppo[0][RESIDUAL]["base"] == "traction"


def test_the_pooled_row_takes_every_run_and_episode():
    eps = []
    for j, (a, b) in enumerate([(40.4, 41.0), (36.36, np.nan), (38.0, 38.38)]):
        eps.append({"J_star_Wh": [40.0, 36.0, 38.0][j],
                    "r0": {"J_Wh": a, "finished": True, "G_c": abs(a / [40, 36, 38][j] - 1),
                           "NS_c": 0.5},
                    "r1": {"J_Wh": b, "finished": not math.isnan(b),
                           "G_c": abs(b / [40, 36, 38][j] - 1), "NS_c": np.nan}})
    row = pooled_row({"episodes": eps}, ["r0", "r1"], "ARS (2 seeds)")
    assert row["episodes"] == 6 and row["finish_rate"] == pytest.approx(5 / 6)
    assert row["G_c"]["n"] == 5 and row["NS_c"]["n"] == 3
    assert row["overspend"]["mean"] == pytest.approx(np.mean([0.01, 0.01, 0.0, 0.025, 0.01]))


def test_no_runs_is_a_clear_error(tmp_path):
    assert finished_runs(tmp_path, "ars", "mvm_env/SilesiaLap-v3") == {}
    with pytest.raises(SystemExit, match="no finished ars runs"):
        main(["--format", "SilesiaLap", "--eval-only", "--out", str(tmp_path)])
