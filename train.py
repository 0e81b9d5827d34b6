"""Train an SB3 agent on a race format, then evaluate it against the baselines and the optimum.

The command is ``mvm_lab.train``: ``python train.py``, ``python -m mvm_lab.train`` and the console
script ``mvm-train`` are the same.
"""

from mvm_lab.train import main

if __name__ == "__main__":
    raise SystemExit(main())
