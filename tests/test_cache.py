"""The caches' folders (agents.cache): new entries in the user cache directory, reads there and
then in the shipped agents/data (never written); the tuning bounds follow the car."""

import json

import pytest

from agents import cache
from agents.drivers import circuit_baselines as CB
from agents.drivers import straight_baselines as SB
from agents.drivers import tuned as T
from agents.drivers.policy import ObsDecoder
from agents.optimal import episode as E
from agents.optimal import straight_cache as SC
from mvm_env import CarParams

SHORT = {"format": "Sprint", "distance": 20.0}      # a 20 m sprint: ~4 s, 40 control steps
LAP = {"format": "SilesiaLap", "time_limit": 5.0}   # 50 steps of a lap (a DNF: smoke only)
#: another car: a smaller battery (below the families' start voltages) and another gear
SMALL = CarParams().replace(V_batt=24.0, i12=6.0)


@pytest.fixture
def user(tmp_path, monkeypatch):
    """An empty user cache directory of this test."""
    monkeypatch.setenv("MVM_CACHE_DIR", str(tmp_path / "user"))
    return tmp_path / "user"


def test_user_dir_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_CACHE_DIR", str(tmp_path / "a"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.user_dir() == tmp_path / "a"
    monkeypatch.delenv("MVM_CACHE_DIR")
    assert cache.user_dir() == tmp_path / "xdg" / "mvm-env"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.user_dir() == tmp_path / "home" / ".cache" / "mvm-env"


def test_reads_look_in_the_write_folder_then_the_shipped_data(user, tmp_path, monkeypatch):
    assert cache.read_dirs("plans") == [user / "plans", cache.SHIPPED / "plans"]
    monkeypatch.setenv(cache.EPISODE_ENV, str(tmp_path / "ep"))
    assert cache.write_dir("episodes", cache.EPISODE_ENV) == tmp_path / "ep"
    assert cache.write_dir("", cache.BASELINE_ENV, cache_dir=tmp_path / "x") == tmp_path / "x"
    monkeypatch.setenv("MVM_CACHE_DIR", str(cache.SHIPPED))     # a maintainer's refresh
    assert cache.read_dirs() == [cache.SHIPPED]
    name = "SilesiaLap/" + next((cache.SHIPPED / "episodes" / "SilesiaLap").glob("*.json")).name
    assert cache.find(name, "episodes", cache.EPISODE_ENV) == cache.SHIPPED / "episodes" / name
    assert cache.find("SilesiaLap/none.json", "episodes") is None


def test_a_new_tuning_goes_to_the_user_dir_and_the_shipped_file_is_unchanged(user):
    shipped = cache.SHIPPED / "baselines_Sprint.json"
    before = shipped.read_bytes()
    # a read finds the shipped entry (nothing in the user's file)
    e = T.tuned_entry("traction", "Sprint", tune_missing=False)
    (ent,) = [v for v in json.loads(before)["entries"].values() if "traction" in v]
    assert e == ent["traction"]
    # a new tuning is written to the user's file, merged with what is there
    new = T.tuned_entry("constant", "Sprint", config=SHORT, budget="smoke")
    other = T.tuned_entry("constant", "Sprint", CarParams().replace(i12=6.0), SHORT,
                          budget="smoke")
    data = json.loads((user / "baselines_Sprint.json").read_text())
    assert len(data["entries"]) == 2
    assert T.tuned_entry("constant", "Sprint", config=SHORT, tune_missing=False) == new
    assert other["params"]["u"] <= 1.0
    assert shipped.read_bytes() == before
    assert sorted(p.name for p in user.iterdir()) == ["baselines_Sprint.json"]


def test_the_baseline_override_is_the_write_folder(user, tmp_path, monkeypatch):
    monkeypatch.setenv(cache.BASELINE_ENV, str(tmp_path / "trial"))
    T.tuned_entry("constant", "Sprint", config=SHORT, budget="smoke")
    assert (tmp_path / "trial" / "baselines_Sprint.json").is_file() and not user.exists()
    # the shipped entries stay readable under the override
    assert T.tuned_entry("traction", "Sprint", tune_missing=False)["params"]


def test_optima_read_the_shipped_one_and_save_to_the_user_dir(user):
    shipped = cache.SHIPPED / "optimal_Sprint.json"
    before = shipped.read_bytes()
    assert SC.cache_path("Sprint") == shipped
    res = SC.load_optimum("Sprint")
    # another car's optimum in the user's cache: the default car's still reads from the shipped
    other = dict(res, params_hash=cache.params_hash(CarParams().replace(i12=6.0)))
    assert SC.save_optimum(other) == user / "optimal_Sprint.json"
    assert SC.cache_path("Sprint") == user / "optimal_Sprint.json"
    assert SC.load_optimum("Sprint")["params_hash"] == res["params_hash"]
    assert SC.load_optimum("Sprint", CarParams().replace(i12=6.0)) == other
    with pytest.raises(ValueError, match="cached for car parameters"):
        SC.load_optimum("Sprint", CarParams().replace(i12=5.0))
    assert shipped.read_bytes() == before


def test_episode_entries_read_the_shipped_ones(user):
    path = next((cache.SHIPPED / "episodes" / "SilesiaLap").glob("*.json"))
    assert E.cached_path("SilesiaLap", path.stem) == path
    assert E.cache_dir("SilesiaLap") == user / "episodes" / "SilesiaLap"
    assert E.cached_path("SilesiaLap", "none") == user / "episodes" / "SilesiaLap" / "none.json"


def test_tests_write_no_cache_into_the_shipped_data():
    assert cache.user_dir().resolve() != cache.SHIPPED      # tests/conftest.py


# --- the car's own limits ---------------------------------------------------------------------
def test_default_car_bounds_are_unchanged():
    dec = ObsDecoder({"format": "Sprint"})
    assert SB.family("traction", "Sprint", dec)[1][0] == (5.0, 50.9)
    dec = ObsDecoder({"format": "SilesiaLap"})
    assert dict(zip(CB.family("adaptive_cruise", dec)[3],
                    CB.family("adaptive_cruise", dec)[1]))["V0"] == (5.0, 50.9)
    assert CB.family("launch_cruise", dec)[1][0] == (8.0, 50.9)


def test_bounds_follow_the_car_and_a_tuning_respects_them(tmp_path):
    V = SMALL.battery.V_batt
    for fmt in ("Sprint", "Eco"):
        _, bounds, _, names = SB.family("traction", fmt, ObsDecoder({"format": fmt,
                                                                    "car": SMALL}))
        assert dict(zip(names, bounds))["V0"] == (5.0, V)
    dec = ObsDecoder({"format": "SilesiaLap", "car": SMALL})
    for fam, key in (("adaptive_cruise", "V0"), ("launch_cruise", "V_launch")):
        _, bounds, _, names = CB.family(fam, dec)
        assert dict(zip(names, bounds))[key][1] == V
    # tuned at the smallest budget: the starts (26 V, 25 V) above this battery are moved inside
    e = T.tuned_entry("traction", "Sprint", SMALL, SHORT, cache_dir=tmp_path, budget="smoke")
    assert 5.0 <= e["params"]["V0"] <= V
    e = T.tuned_entry("launch_cruise", "SilesiaLap", SMALL, LAP, cache_dir=tmp_path,
                      budget="smoke")
    assert 8.0 <= e["params"]["V_launch"] <= V
    assert T.tuned_entry("launch_cruise", "SilesiaLap", SMALL, LAP, cache_dir=tmp_path,
                         tune_missing=False) == e
