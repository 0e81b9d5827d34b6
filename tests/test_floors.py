"""The declared dependency floors and the wheel (fast; the floor venv is benchmarks/floors.py).

benchmarks/floors.py installs exactly the ``>=`` floors of pyproject's ``[project] dependencies``
into a fresh venv with the bare wheel and runs a smoke test; its FLOORS dict records the floors
measured to pass. Here: pyproject declares exactly those, they are at least what the code is
known to need (NEEDS), the runtime package imports nothing at module level beyond the stdlib and
the declared dependencies, and the wheel holds only the mvm_env package (the toolkit
agents/ runs from the checkout).
"""

import ast
import importlib.util
import subprocess
import sys
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

_spec = importlib.util.spec_from_file_location("mvm_floors", REPO / "benchmarks" / "floors.py")
floors = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(floors)

#: What the code is known to need, and why (a lower bound on the measured FLOORS).
NEEDS = {
    "gymnasium": ("1.1", "mvm_env/vector.py: from gymnasium.vector import AutoresetMode"),
    "numba": ("0.59", "numba 0.57-0.58 do not finish compiling the physics kernels"),
    "numpy": ("1.23.2", "first numpy with CPython 3.11 wheels (requires-python >= 3.11)"),
    "scipy": ("1.9.2", "first scipy with CPython 3.11 wheels"),
}

#: Import name of each declared distribution.
IMPORT_NAME = {"numpy": "numpy", "scipy": "scipy", "numba": "numba", "gymnasium": "gymnasium"}


def version_tuple(v: str) -> tuple[int, ...]:
    parts = []
    for p in v.split("."):
        if not p.isdigit():
            raise ValueError(f"not a plain release version: {v!r}")
        parts.append(int(p))
    while len(parts) > 1 and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def test_every_dependency_has_a_floor():
    deps = floors.parse_dependencies()
    assert deps, "no [project] dependencies"
    missing = [name for name, floor in deps.items() if floor is None]
    assert not missing, f"dependencies without a single '>=' floor: {missing}"


def test_floors_are_the_measured_ones():
    """pyproject's floors are exactly what benchmarks/floors.py measured to pass."""
    assert floors.parse_dependencies() == floors.FLOORS
    assert set(floors.BELOW) == set(floors.FLOORS)


@pytest.mark.parametrize("name", sorted(NEEDS))
def test_floor_covers_what_the_code_needs(name):
    need, why = NEEDS[name]
    floor = floors.parse_dependencies().get(name)
    assert floor is not None, f"{name} is not a declared dependency ({why})"
    assert version_tuple(floor) >= version_tuple(need), f"{name}>={floor}, needs {need}: {why}"


def test_autoresetmode_import_is_covered():
    """If vector.py imports AutoresetMode (gymnasium 1.1+), the gymnasium floor is >= 1.1."""
    src = (REPO / "mvm_env" / "vector.py").read_text()
    if "AutoresetMode" in src:
        assert version_tuple(floors.parse_dependencies()["gymnasium"]) >= (1, 1)


def test_version_tuple():
    assert version_tuple("1.1") == version_tuple("1.1.0") < version_tuple("1.1.1")
    assert version_tuple("0.60") > version_tuple("0.57")
    with pytest.raises(ValueError):
        version_tuple("1.0rc1")


def _module_level_imports(path: Path) -> set[str]:
    """Root names imported at module level (not inside functions or classes)."""
    tree = ast.parse(path.read_text(), str(path))
    roots = set()
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                roots.add(node.module.split(".")[0])
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            for field in ("body", "orelse", "finalbody", "handlers"):
                todo.extend(getattr(node, field, []))
        elif isinstance(node, ast.ExceptHandler):
            todo.extend(node.body)
    return roots


def test_runtime_imports_only_declared_dependencies():
    """mvm_env (and ``import agents``) import only the stdlib and the declared dependencies at
    module level, so ``pip install mvm-env`` without extras imports; optional packages
    (matplotlib, pygame, torch, ...) are imported inside the functions that need them."""
    allowed = set(sys.stdlib_module_names) | {"mvm_env", "agents"}
    allowed |= {IMPORT_NAME[name] for name in floors.parse_dependencies()}
    files = sorted((REPO / "mvm_env").rglob("*.py")) + [REPO / "agents" / "__init__.py"]
    bad = {}
    for f in files:
        extra = _module_level_imports(f) - allowed
        if extra:
            bad[str(f.relative_to(REPO))] = sorted(extra)
    assert not bad, f"module-level imports beyond the stdlib and the dependencies: {bad}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The project's wheel, built with this interpreter's setuptools (no build isolation)."""
    try:
        import setuptools
    except ImportError:
        pytest.skip("setuptools is not installed in this environment")
    if version_tuple(".".join(setuptools.__version__.split(".")[:2])) < (77,):
        pytest.skip(f"setuptools {setuptools.__version__} < 77 (pyproject's build requirement)")
    if subprocess.run([sys.executable, "-m", "pip", "--version"], capture_output=True).returncode:
        pytest.skip("pip is not installed in this environment")
    out = tmp_path_factory.mktemp("wheel")
    return floors.build_wheel(sys.executable, out, isolation=False)


def test_wheel_top_level_packages(wheel):
    assert floors.wheel_top_level(wheel) == {"mvm_env"}
    assert floors.wheel_problems(wheel) == []


def test_wheel_requires_exactly_the_dependencies(wheel):
    """The wheel's unconditional Requires-Dist are pyproject's dependencies (no extras leak in)."""
    with zipfile.ZipFile(wheel) as z:
        meta_name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        meta = Parser().parsestr(z.read(meta_name).decode())
    base = [r for r in meta.get_all("Requires-Dist", []) if "extra ==" not in r]
    got = {}
    for r in base:
        name, _, spec = r.partition(">=")
        got[floors.canonical(name.strip())] = spec.strip()
    assert got == floors.FLOORS
