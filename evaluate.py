"""Evaluate policies on a race format: one table, plots, CSV and a JSON summary.

The command is ``mvm_lab.evaluate``: ``python evaluate.py``, ``python -m mvm_lab.evaluate``
and the console script ``mvm-evaluate`` are the same.
"""

from mvm_lab.evaluate import main

if __name__ == "__main__":
    raise SystemExit(main())
