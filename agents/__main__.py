"""python -m agents <tool> [args]: the toolkit's command-line tools.

``python -m agents`` (or ``-h``, ``--help``) lists the tools; ``python -m agents <tool> --help``
gives a tool's options. Each tool is ``agents.cli.<tool>.main`` (agents/cli/__init__.py).
"""

import difflib
import importlib
import sys
from pathlib import Path

if not __package__:         # `python agents ...`: put the checkout on the path, not agents/
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.cli import missing_extra, prog, tools  # noqa: E402  (after the path)

USAGE = "usage: python -m agents <tool> [args]    (python -m agents <tool> --help: its options)"


def listing(found: dict) -> str:
    width = max(len(n) for n in found) + 2
    lines = [USAGE, "", "tools:"]
    lines += [f"  {name:{width}s}{desc}" for name, (_, desc) in found.items()]
    lines += ["", "python train.py and python evaluate.py (the checkout's root) are the train and "
              "evaluate tools."]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    found = tools()
    if not argv or argv[0] in ("-h", "--help"):
        print(listing(found))
        return 0
    name, rest = argv[0].replace("_", "-"), argv[1:]
    if name == "help" and rest:                     # python -m agents help <tool>
        name, rest = rest[0].replace("_", "-"), ["--help"]
    if name not in found:
        close = difflib.get_close_matches(name, list(found), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        print(f"{USAGE}\npython -m agents: error: unknown tool {argv[0]!r}{hint} "
              "(python -m agents --help lists the tools)", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(f"agents.cli.{found[name][0]}")
    except ImportError as e:                        # a tool whose imports need an extra
        msg = missing_extra(e)
        if msg is None:
            raise
        print(f"{prog(name)}: error: {msg}", file=sys.stderr)
        return 2
    return module.main(rest)


if __name__ == "__main__":
    raise SystemExit(main())
