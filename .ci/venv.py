#!/usr/bin/env python3
"""Run a command inside the project's virtual environment, creating or updating it first.

    python3 .ci/venv.py python train.py      # the main job
    python3 .ci/venv.py pytest -n 2          # the tests

Needs only Python >= 3.11. Creates .venv in the checkout, installs torch==2.13.0 first, then the
project with its extras. Where pip's index or cache holds the CPU build of torch 2.13.0 (as on
the project's CI machines) that is what it takes; elsewhere a plain request pulls a CUDA build,
so install a CPU torch into .venv from PyTorch's CPU index first (an installed torch 2.13.0 is
kept). Re-installs only when pyproject.toml changes, or when the venv was
last installed from another checkout (a moved or shared .venv: its editable install would
import the other checkout's code).
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / "python"
STAMP = VENV / ".mvm-installed"
EXTRAS = "train,plot,render,dev,optimal"


def run(*cmd):
    print("+", " ".join(map(str, cmd)), flush=True)
    subprocess.run(cmd, check=True)


def ensure_venv():
    if sys.version_info < (3, 11):
        sys.exit(f"mvm-env needs Python >= 3.11, this is {sys.version.split()[0]}")
    if not PY.exists():
        run(sys.executable, "-m", "venv", str(VENV))
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + EXTRAS.encode()
                          + str(ROOT).encode()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == want:
        return
    pip = [str(PY), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    run(*pip, "--upgrade", "pip")
    run(*pip, "torch==2.13.0")
    run(*pip, "-e", f"{ROOT}[{EXTRAS}]")
    STAMP.write_text(want)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    ensure_venv()
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
               VIRTUAL_ENV=str(VENV))
    cmd = sys.argv[1:]
    os.chdir(ROOT)
    os.execvpe(cmd[0], cmd, env)


if __name__ == "__main__":
    main()
