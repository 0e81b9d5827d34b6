"""circuit_rl: the residual base override, the pooled row over runs, the run finder."""

import math

import numpy as np
import pytest

from agents.cli.circuit_learning import main
from agents.experiments.circuit_learning import finished_runs, pooled_row, with_base
from agents.rl.experiment import RESIDUAL


def test_the_base_override_changes_only_the_residual_base():
    hp = with_base("ars", "mvm_env/SilesiaLap-v3", "pulse_glide")
    names = [next(iter(w)) for w in hp["env_wrapper"]]
    assert names == [RESIDUAL, "agents.rl.control_variate.PairedConditions"]
    assert hp["env_wrapper"][0][RESIDUAL] == {"base": "pulse_glide", "scale": [0.2, 0.0]}
    ppo = with_base("ppo", "mvm_env/Sprint-v3", "traction")["env_wrapper"]
    assert [next(iter(w)) for w in ppo] == [RESIDUAL]
    assert ppo[0][RESIDUAL]["base"] == "traction"


def test_the_pooled_row_takes_every_run_and_episode():
    eps = []
    for j, (a, b) in enumerate([(40.4, 41.0), (36.36, np.nan), (38.0, 38.38)]):
        Js = [40.0, 36.0, 38.0][j]
        eps.append({"J_star_Wh": Js, "J_star_Wh_by_reference": {"steady": Js, "gusts": Js + 1},
                    "adaptive_cruise": {"J_Wh": 1.05 * Js, "finished": True},
                    "r0": {"J_Wh": a, "finished": True},
                    "r1": {"J_Wh": b, "finished": not math.isnan(b)}})
    res = {"episodes": eps, "min_headroom": 0.02, "reference": "steady"}
    row = pooled_row(res, ["r0", "r1"], "ARS (2 seeds)")
    assert row["episodes"] == 6 and row["finish_rate"] == pytest.approx(5 / 6)
    assert row["G_c"]["n"] == 5 and row["NS_c"]["n"] == 5
    assert row["overspend"]["mean"] == pytest.approx(np.mean([0.01, 0.01, 0.0, 0.025, 0.01]))
    # r0 on the first episode: (42 - 40.4) / (42 - 40)
    assert row["NS_c"]["mean"] == pytest.approx(np.mean([0.8, 0.8, 1.0, 0.5, 0.8]))
    g = pooled_row(res, ["r0", "r1"], "ARS (2 seeds)", "gusts")
    assert g["overspend"]["mean"] == pytest.approx(np.mean(
        [(40.4 - 41) / 41, (36.36 - 37) / 37, (38 - 39) / 39, (41 - 41) / 41,
         (38.38 - 39) / 39]))
    assert g["G_c"]["mean"] == pytest.approx(np.mean(
        [0.6 / 41, 0.64 / 37, 1 / 39, 0.0, 0.62 / 39]))


def test_no_runs_is_a_clear_error(tmp_path):
    assert finished_runs(tmp_path, "ars", "mvm_env/SilesiaLap-v3") == {}
    with pytest.raises(SystemExit, match="no finished ars runs"):
        main(["--format", "SilesiaLap", "--eval-only", "--out", str(tmp_path)])
