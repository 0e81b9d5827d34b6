"""Evaluate policies on a race format: one table, plots, CSV and a JSON summary.

``python evaluate.py`` is ``python -m agents evaluate`` (agents/cli/evaluate.py); ``--help``
lists the options. The toolkit's other commands: ``python -m agents --help``.
"""

from agents.cli.evaluate import main

if __name__ == "__main__":
    raise SystemExit(main())
