"""The second packaged circuit (lusail_international): it loads, closes and drives.

Smoke size: one env check and one untuned baseline lap (a few seconds each); the measured
numbers of the full check are in docs/experiments/second_track.md.
"""

from __future__ import annotations

import math
import warnings
from importlib.resources import files

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env.track import BUILTIN_TRACKS, builtin, get_track, load_track

NAME = "lusail_international"
SEM_HEADER = "Distance from Lap Line (m),Elevation (m),UTMX,UTMY,LongX,LatY"
FILE = files("mvm_env").joinpath("data", "tracks", f"{NAME}.csv")


def test_builtin_and_path_load_the_same_lap():
    assert NAME in BUILTIN_TRACKS
    t = builtin(NAME)
    assert get_track(NAME) is t
    p = load_track(str(FILE))
    assert p.length == t.length and np.array_equal(p.kappa, t.kappa)
    assert "bacinger/f1-circuits" in t.source and "MIT License" in t.source


def test_file_has_the_team_layout():
    head = FILE.read_text(encoding="utf-8").splitlines()
    assert head[0] == SEM_HEADER
    assert len(head) - 1 == 5394                 # one point per metre, 0 .. 5393 m
    first = [float(c) for c in head[1].split(",")]
    assert first[0] == 0.0 and 540000 < first[2] < 550000       # UTM 39N easting


def test_length_closure_and_corners():
    t = builtin(NAME)
    assert t.closed
    assert abs(t.length - 5380.0) / 5380.0 < 0.005       # the published 5380 m, within 0.5 %
    assert t.heading_change == pytest.approx(-2.0 * math.pi, abs=1e-9)   # clockwise, one turn
    gap = math.hypot(t.east[-1] - t.east[0], t.north[-1] - t.north[0])
    assert gap < 5.0
    assert 20.0 < t.min_radius < 40.0
    assert t.z[0] == t.z[-1] and not np.any(t.grade)    # flat: the source has no elevation


def test_the_build_script_reproduces_the_file():
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "build_lusail_track.py"
    if not script.exists():
        pytest.skip("benchmarks/ not in this checkout")
    spec = importlib.util.spec_from_file_location("build_lusail_track", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.build() == FILE.read_text(encoding="utf-8")


def test_env_on_the_track_steps_and_passes_the_checker():
    from gymnasium.utils.env_checker import check_env

    cfg = {"track": NAME, "laps": 1, "stop_zone": (200.0, 250.0)}
    env = gym.make("mvm_env/SilesiaStop-v3", config=cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(10):
        obs, r, term, trunc, info = env.step(np.array([0.5, -1.0], dtype=np.float32))
        assert np.isfinite(r) and not term
    assert obs[1] > 0.0                 # it moved
    env.close()


def test_a_baseline_finishes_a_lap():
    from agents.drivers.tuned import task_config
    from agents.drivers.circuit_baselines import build
    from agents.drivers.policy import ObsDecoder
    from agents.drivers.rollout import rollout

    cfg = {"format": "SilesiaLap", "track": NAME, "laps": 1}
    pol = build("launch_cruise", {}, ObsDecoder(task_config("SilesiaLap", cfg)))
    out = rollout(pol, cfg, seeds=[0], parallel=False)
    race = out["race"]
    assert race["finished"][0] and race["laps"][0] == 1
    limit = math.floor(builtin(NAME).length / (11 * builtin("silesia_ring_2025").length / 2100)
                       / 0.1) * 0.1
    assert race["time"][0] <= limit + 1e-9
    assert 100.0 < race["energy_Wh"][0] < 200.0
