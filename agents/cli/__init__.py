"""The toolkit's command-line tools: ``python -m agents <tool> [args]``.

``agents/__main__.py`` runs ``agents.cli.<tool>.main(argv)``; each of those modules also runs
as ``python -m agents.cli.<tool>``. A tool's name is its module's with dashes
(``race_plan.py``: ``race-plan``), its one-line description the first line of the module's
docstring, read without importing the module (so listing the tools imports nothing heavy).

Helpers of every tool: ``prog`` (the name in usage lines and errors), ``tool`` (a main that
hits a missing optional dependency ends in one line naming the extra to install) and ``need``
(check such a dependency up front, before minutes of work that would end in it).
"""

from __future__ import annotations

import ast
import functools
import importlib
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: top-level modules of the optional dependencies -> the extra of pyproject.toml with them
EXTRAS = {"torch": "train", "stable_baselines3": "train", "sb3_contrib": "train",
          "yaml": "train", "tqdm": "train", "rich": "train", "tensorboard": "train",
          "matplotlib": "plot", "moviepy": "plot", "pygame": "render", "casadi": "optimal",
          "ray": "sweep", "optuna": "sweep", "rl_zoo3": "zoo", "requests": "zoo"}


def prog(name: str) -> str:
    """How a tool is invoked: ``python -m agents <name>``."""
    return f"python -m agents {name}"


def tools() -> dict:
    """{tool name: (module name, one-line description)} of every module of agents/cli."""
    out = {}
    for path in sorted(HERE.glob("*.py")):
        if path.name.startswith("_"):
            continue
        doc = ast.get_docstring(ast.parse(path.read_text(), str(path))) or ""
        out[path.stem.replace("_", "-")] = (path.stem, doc.strip().split("\n")[0])
    return out


def install_hint(extra: str) -> str:
    return (f'install the "{extra}" extra: pip install -e ".[{extra}]" in the checkout (or '
            "run the command through python3 .ci/venv.py, which installs every extra)")


def missing_extra(exc: BaseException) -> str | None:
    """The message for an ImportError caused by a missing optional dependency (anywhere in
    the exception's chain: libraries re-raise with their own text), else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        name = getattr(exc, "name", None)
        if isinstance(exc, ModuleNotFoundError) and name:
            top = name.split(".")[0]
            if top in EXTRAS:
                return f"no module named {top!r}: {install_hint(EXTRAS[top])}"
        exc = exc.__cause__ or exc.__context__
    return None


def need(*modules: str) -> None:
    """Import each optional dependency now: a missing one raises ModuleNotFoundError, which
    ``tool`` turns into the line naming its extra."""
    for name in modules:
        importlib.import_module(name)


def error_text(exc: BaseException) -> str:
    """One line for a tool's error: the extra to install, or the exception's own text."""
    return missing_extra(exc) or str(exc)


def tool(name: str):
    """Decorator of a tool's main(argv): a missing optional dependency prints one line naming
    the extra (exit 2) instead of a traceback that ends in ``No module named ...``."""

    def wrap(main):
        @functools.wraps(main)
        def run(argv=None):
            try:
                return main(argv)
            except ImportError as e:
                msg = missing_extra(e)
                if msg is None:
                    raise
                print(f"{prog(name)}: error: {msg}", file=sys.stderr)
                return 2

        return run

    return wrap
