"""The command-line tools: python -m agents lists and dispatches them, every tool answers
--help, a missing optional dependency names its extra, and the race plan's defaults stay out
of docs/."""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agents.__main__ import main as agents_main
from agents.cli import EXTRAS, error_text, missing_extra, tools

ROOT = Path(__file__).resolve().parents[1]
#: the tools of the command table (docs): each must exist under this name
NAMES = {"baselines", "optimal", "circuit-optimum", "episode-optimum", "freewheel",
         "plan-tracker", "heldout", "gear", "race-plan", "step-size-study", "paper", "matrix",
         "sweep", "sweep-trial", "circuit-learning", "train", "evaluate"}


def _run(*args, code=None, env=None, cwd=ROOT, timeout=300):
    """(returncode, stdout, stderr) of the interpreter with ``args`` (``-c code`` if given)."""
    cmd = [sys.executable, *(["-c", code] if code else []), *args]
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def test_every_tool_is_a_module_with_a_main_and_a_description():
    found = tools()
    assert NAMES <= set(found)
    for name, (module, desc) in found.items():
        assert module.replace("_", "-") == name and desc and len(desc) <= 90, (name, desc)
        tree = ast.parse((ROOT / "agents" / "cli" / f"{module}.py").read_text())
        assert "main" in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}, name
        assert any(isinstance(n, ast.If) and "__main__" in ast.unparse(n.test)
                   for n in tree.body), f"{name}: not runnable as python -m agents.cli.{module}"


def test_the_listing_and_an_unknown_tool(capsys):
    assert agents_main([]) == 0
    out = capsys.readouterr().out
    assert all(f"  {name} " in out for name in NAMES)
    assert agents_main(["--help"]) == 0 and "race-plan" in capsys.readouterr().out
    assert agents_main(["trian", "--algo", "ppo"]) == 2
    err = capsys.readouterr().err
    assert "unknown tool 'trian'; did you mean 'train'?" in err
    assert agents_main(["help", "nothing-like-it"]) == 2


def test_every_tool_answers_help():
    """One process for all of them (each --help imports its tool's modules)."""
    code = """
import contextlib, io, json, sys
from agents.__main__ import main
from agents.cli import tools
bad = {}
for name in tools():
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            main([name, "--help"])
        bad[name] = "no SystemExit"
    except SystemExit as e:
        if e.code not in (0, None) or "usage: python -m agents " + name not in out.getvalue():
            bad[name] = f"exit {e.code}: {out.getvalue()[:200]}"
print(json.dumps(bad))
"""
    rc, out, err = _run(code=code)
    assert rc == 0, err
    assert json.loads(out.strip().splitlines()[-1]) == {}


def test_python_m_agents_and_the_root_scripts_run_from_the_checkout(tmp_path):
    rc, out, err = _run("-m", "agents", "--help")
    assert rc == 0 and "tools:" in out and "train" in out, err
    rc, out, err = _run("agents", "-h")                 # the folder as a script
    assert rc == 0 and "tools:" in out, err
    rc, out, err = _run("-m", "agents", "sweep_trial", "--help")   # underscores work too
    assert rc == 0 and "spec.json" in out, err
    for script in ("train.py", "evaluate.py"):
        rc, out, err = _run(str(ROOT / script), "--help", cwd=tmp_path)
        assert rc == 0 and "python -m agents" in out, err


def test_a_missing_extra_is_named():
    assert '".[train]"' in missing_extra(ModuleNotFoundError("x", name="torch"))
    assert missing_extra(ModuleNotFoundError("x", name="numpy_not_an_extra")) is None
    try:                             # a library's own ImportError, raised from the missing one
        try:
            import casadi_missing_for_the_test  # noqa: F401
        except ImportError as e:
            e.name = "casadi"
            raise ImportError("needs CasADi") from e
    except ImportError as e:
        assert 'install the "optimal" extra' in missing_extra(e)
    assert error_text(ValueError("plain")) == "plain"
    assert {"torch", "matplotlib", "casadi", "ray", "optuna", "rl_zoo3"} <= set(EXTRAS)


@pytest.mark.parametrize("module, argv, extra", [
    ("torch", ["train", "--no-eval", "--out", "out"], "train"),
    ("ray", ["sweep", "--timesteps", "10", "--out", "out"], "sweep"),
    ("casadi", ["circuit-optimum", "--race", "lap", "--no-replay"], "optimal"),
    ("matplotlib", ["step-size-study", "--out", "out"], "plot"),
])
def test_a_command_without_its_extra_says_which_to_install(tmp_path, module, argv, extra):
    code = (f"import sys; sys.modules[{module!r}] = None\n"
            f"from agents.__main__ import main; sys.exit(main({argv!r}))")
    rc, out, err = _run(code=code, cwd=tmp_path, timeout=120)
    assert rc == 2, (out, err)
    assert f'install the "{extra}" extra: pip install -e ".[{extra}]"' in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_race_plan_writes_to_out_not_docs_and_pins_the_threads(tmp_path):
    """Its defaults are the user's folder; the shipped pages need --out/--figures. The thread
    pools are pinned before numpy loads (the dispatcher imports nothing heavy)."""
    code = """
import json, os, sys
import agents.__main__, agents.cli.race_plan as R
assert "numpy" not in sys.modules, "the dispatcher or the tool's module imported numpy"
assert R.pin_threads()
assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ["NUMBA_NUM_THREADS"] == "1"
from agents.design.race_plan import stages
assert not R.pin_threads()                 # numpy is loaded: too late, and nothing is set
seen = []
R.need = lambda *m: None
stages.run = lambda chosen, quick, out, figs, log: seen.append([quick, out, figs]) or {
    "wall_seconds": {"total": 0.0}}
for argv in ([], ["--quick"], ["--out", "docs/race_plan", "--figures", "docs/figures"]):
    R.main(argv)
print(json.dumps(seen))
"""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    rc, out, err = _run(code=code, env=env, cwd=tmp_path)
    assert rc == 0, err
    assert json.loads(out.strip().splitlines()[-1]) == [
        [False, "out/race_plan", "out/race_plan"],
        [True, "out/race_plan_quick", "out/race_plan_quick"],
        [False, "docs/race_plan", "docs/figures"]]
