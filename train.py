"""Train an SB3 agent on a race format, then evaluate it against the baselines and the optimum.

``python train.py`` is ``python -m agents train`` (agents/cli/train.py); ``--help`` lists the
options. The toolkit's other commands: ``python -m agents --help``.
"""

from agents.cli.train import main

if __name__ == "__main__":
    raise SystemExit(main())
