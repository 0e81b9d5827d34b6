"""The tables of docs/env.md are the code's: the race formats and the observation, each once."""

import inspect
import re
from pathlib import Path

import pytest

import mvm_env
from mvm_env.env import MVMRaceEnv
from mvm_env.tasks import (
    CIRCUIT_OBS_HIGH,
    CIRCUIT_OBS_LOW,
    CIRCUIT_OBS_NAMES,
    CIRCUIT_OBS_UNITS,
    FORMATS,
    format_table,
    observation_table,
)

DOCS = Path(__file__).resolve().parents[1] / "docs"
ENV_MD = DOCS / "env.md"


def _rows(table):
    """The body rows of a Markdown table, as lists of stripped cells."""
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in table.splitlines()[2:]]


def _pages_with(header):
    return {p.relative_to(DOCS).as_posix(): p.read_text().count(header)
            for p in DOCS.rglob("*.md") if header in p.read_text()}


def test_the_format_table_is_the_formats_and_lives_once():
    table = format_table()
    assert table in ENV_MD.read_text()
    rows = _rows(table)
    assert [r[0] for r in rows] == [f"{name}-v3" for name in FORMATS]
    assert all(f"mvm_env/{r[0]}" in mvm_env.ENV_IDS for r in rows)
    assert _pages_with(table.splitlines()[0]) == {"env.md": 1}


def test_the_format_table_gives_the_env_limits():
    limits = {r[0]: float(r[2].split()[0]) for r in _rows(format_table())}
    for env_id, fmt in mvm_env.ENV_IDS.items():
        env = mvm_env.make(env_id)
        assert env.unwrapped.task.time_limit == pytest.approx(limits[env_id.split("/")[1]]), fmt
        env.close()


def test_the_observation_table_is_the_observation_and_lives_once():
    table = observation_table()
    assert table in ENV_MD.read_text()
    rows = _rows(table)
    assert tuple(r[1] for r in rows) == CIRCUIT_OBS_NAMES
    assert [float(r[3]) for r in rows] == [float(x) for x in CIRCUIT_OBS_LOW]
    assert [float(r[4]) for r in rows] == [float(x) for x in CIRCUIT_OBS_HIGH]
    assert tuple(r[6] for r in rows) == CIRCUIT_OBS_UNITS
    assert _pages_with(table.splitlines()[0]) == {"env.md": 1}


# a row of the env docstring's tables: | Num | name: meaning | Min | Max | Scale | Unit |
_DOC_ROW = re.compile(r"^\| (\d+)(?:-(\d+))? \| (\w+)[^|]* \| (-?[\d.]+) \| (-?[\d.]+) \| [^|]* \|"
                      r" ([^|]+) \|$")


def test_the_env_docstring_lists_the_observation_as_defined():
    seen = []
    for line in inspect.cleandoc(MVMRaceEnv.__doc__).splitlines():
        m = _DOC_ROW.match(line.strip())
        if not m:
            continue
        first, last = int(m[1]), int(m[2] or m[1])
        for i in range(first, last + 1):
            name = CIRCUIT_OBS_NAMES[i]
            # a range row names its entries by their common prefix (grade_Dm, kappa_Dm)
            assert name == m[3] if first == last else name.startswith(m[3].split("_")[0] + "_")
            assert float(m[4]) == CIRCUIT_OBS_LOW[i] and float(m[5]) == CIRCUIT_OBS_HIGH[i], name
            assert m[6].strip() == CIRCUIT_OBS_UNITS[i], name
            seen.append(i)
    assert seen == list(range(len(CIRCUIT_OBS_NAMES)))
