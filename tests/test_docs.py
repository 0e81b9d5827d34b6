"""What README.md and docs/**/*.md name exists.

- Repo paths (``agents/...``, ``mvm_env/...``, ``docs/...``, ``tests/...``, ``benchmarks/...``,
  ``zoo/...``, ``.ci/...``, ``train.py``, ...) exist; ``<placeholder>`` parts and globs match
  something. Outputs that commands create (``out/``, ``logs/``, ``eval/``, ``runs/``, ...) are
  not repo paths and are not checked.
- Dotted names ``agents.x.y``, ``mvm_env.x`` (and the old ``mvm_lab``) resolve to a module
  file or to a name the module defines.
- Each ``python -m agents <tool>`` names a tool of ``agents/__main__.py``; each ``--flag``
  after it on the same command line is an option of that tool's parser. The same for
  ``python -m agents.x.y``, ``python -m mvm_env.<tool>``, ``python train.py`` and
  ``python evaluate.py``. The parser is taken from the tool without running it (its
  ``build_parser()``, else its ``main(["--help"])`` stopped at ``parse_args``; else the
  output of ``--help`` in a subprocess).
- Console scripts named in the docs (``mvm-...``) are in pyproject.toml [project.scripts].
- Links between pages point to an existing file, and ``#anchors`` to a heading of the page
  (GitHub's slugs).

Each test collects every failure as ``file:line: what`` and asserts the list is empty, so its
message is the whole checklist.
"""

from __future__ import annotations

import argparse
import ast
import functools
import glob
import importlib
import importlib.util
import re
import subprocess
import sys
import tomllib
import unicodedata
from pathlib import Path
from unittest import mock

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

#: first folders (and root files) of repo paths
REPO_DIRS = ("agents", "mvm_env", "docs", "tests", "benchmarks", "zoo", ".ci")
REPO_FILES = ("train.py", "evaluate.py", "pyproject.toml", "README.md", "CHANGELOG.md")
PATH_RE = re.compile(r"(?<![\w./<>*~$-])((?:%s)/(?:[\w./*<>-]|\{[^}\s]*\})*|(?:%s)(?![\w.-]))" % (
    "|".join(re.escape(d) for d in REPO_DIRS), "|".join(re.escape(f) for f in REPO_FILES)))
#: env ids look like paths: mvm_env/Sprint-v3, mvm_env/<Format>-v3
ENV_ID_RE = re.compile(r"^mvm_env/[\w<>]+-v\d+$")
MODULE_RE = re.compile(r"(?<![\w./#-])((?:agents|mvm_env|mvm_lab)(?:\.[A-Za-z_]\w*)*)(?![\w-])")
#: what ends a dotted name that is a file, not a module (agents.md, mvm_env.toml)
FILE_SUFFIXES = {"md", "py", "toml", "yml", "yaml", "json", "csv", "png", "txt", "zip", "pkl",
                 "npz", "gif", "mp4", "html", "lock"}
#: console-script-like names; the distribution's own name is not one
SCRIPT_RE = re.compile(r"(?<![\w./~-])(mvm-[a-z][\w-]*)")
COMMAND_RE = re.compile(r"\bpython3?\s+(?:(?P<m>-m)\s+)?(?P<target>[\w./<>-]+)")
#: where a command's arguments end
COMMAND_END_RE = re.compile(r"\s#|[;|&`]|\bpython3?\s")
FLAG_RE = re.compile(r"(?<![\w-])(--[A-Za-z0-9][\w-]*)")
LINK_RE = re.compile(r"!?\[(?:[^\]\n]|\n(?!\s*\n))*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE_RE = re.compile(r"^\s*(```|~~~)")
HEADING_RE = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
ANCHOR_TAG_RE = re.compile(r"<a\s+(?:name|id)=\"([^\"]+)\"", re.I)


# ---- reading the pages


class Page:
    """A page's text, its fenced code (logical lines, continuations joined), its inline code
    spans, and its prose with the code blanked out (line numbers kept)."""

    def __init__(self, path: Path, rel: str | None = None):
        self.path = path
        self.rel = rel or path.relative_to(ROOT).as_posix()
        self.text = path.read_text()
        self.code = []            # (line, text): logical lines of fenced blocks, spans
        lines = self.text.split("\n")
        prose = []
        fence = None
        pending = None            # (line, text) of a fenced line ending in a backslash
        for i, line in enumerate(lines, 1):
            m = FENCE_RE.match(line)
            if fence is None and m:
                fence = m.group(1)
                prose.append("")
                continue
            if fence is not None:
                if line.strip().startswith(fence):
                    fence = None
                    if pending:
                        self.code.append(pending)
                        pending = None
                    prose.append("")
                    continue
                if pending:
                    pending = (pending[0], pending[1] + " " + line.strip())
                else:
                    pending = (i, line)
                if not pending[1].rstrip().endswith("\\"):
                    self.code.append(pending)
                    pending = None
                else:
                    pending = (pending[0], pending[1].rstrip()[:-1])
                prose.append("")
                continue
            prose.append(line)
        prose_text = "\n".join(prose)
        self.spans = []           # (line, text) of inline code
        blanked = list(prose_text)
        for m in re.finditer(r"(`+)(.+?)\1", prose_text, re.S):
            if "\n\n" in m.group(2):
                continue
            line = prose_text.count("\n", 0, m.start()) + 1
            self.spans.append((line, m.group(2).replace("\n", " ").strip()))
            for k in range(m.start(), m.end()):
                if blanked[k] != "\n":
                    blanked[k] = " "
        self.code += self.spans
        self.prose = "".join(blanked)     # without code: where links are

    def line_of(self, offset: int, text: str | None = None) -> int:
        return (self.prose if text is None else text).count("\n", 0, offset) + 1

    def where(self, line: int) -> str:
        return f"{self.rel}:{line}"


@functools.cache
def pages() -> list:
    return [Page(p) for p in PAGES]


def everything(page: Page):
    """(line, text) of each fenced line, inline span and prose line: where names are."""
    yield from page.code
    for i, line in enumerate(page.prose.split("\n"), 1):
        yield i, line


# ---- paths


def path_exists(token: str, base: Path) -> bool:
    pattern = re.sub(r"<[^>]*>|\{[^}]*\}", "*", token)
    for root in (ROOT, base):
        if any(c in pattern for c in "*?["):
            if glob.glob(str(root / pattern)):
                return True
        elif (root / pattern).exists():
            return True
    return False


def path_failures() -> list:
    out = []
    for page in pages():
        seen = set()
        for line, text in everything(page):
            for m in PATH_RE.finditer(text):
                token = m.group(1).rstrip(".,:;")
                if not token or ENV_ID_RE.match(token) or (line, token) in seen:
                    continue
                seen.add((line, token))
                if not path_exists(token, page.path.parent):
                    out.append(f"{page.where(line)}: no such path {token}")
    return out


def test_paths_exist():
    failures = path_failures()
    assert not failures, "\n".join(failures)


# ---- modules


def module_file(parts) -> Path | None:
    base = ROOT.joinpath(*parts)
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


@functools.cache
def module_tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def defined_names(body) -> dict:
    """{name: node} of what a module or class body defines at its top level."""
    out = {}
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        out[n.id] = node
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                out[(a.asname or a.name).split(".")[0]] = node
        elif isinstance(node, (ast.If, ast.Try)):
            inner = node.body + node.orelse + getattr(node, "finalbody", [])
            for h in getattr(node, "handlers", []):
                inner += h.body
            out.update(defined_names(inner))
    return out


def resolves(dotted: str) -> bool:
    """A module file, or a name its module defines (a class's attribute one level down)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        f = module_file(parts[:i])
        if f is None:
            continue
        rest = parts[i:]
        if not rest:
            return True
        names = defined_names(module_tree(f).body)
        node = names.get(rest[0])
        if node is None:
            return "__getattr__" in names and imports_to(".".join(parts[:i]), rest)
        if len(rest) > 1 and isinstance(node, ast.ClassDef):
            return rest[1] in defined_names(node.body) or imports_to(".".join(parts[:i]), rest)
        return True
    return False


def imports_to(module: str, rest) -> bool:
    try:
        obj = importlib.import_module(module)
        for name in rest:
            obj = getattr(obj, name)
    except Exception:
        return False
    return True


def module_failures() -> list:
    out = []
    for page in pages():
        seen = set()
        for line, text in everything(page):
            for m in MODULE_RE.finditer(text):
                name = m.group(1)
                if name.rsplit(".", 1)[-1] in FILE_SUFFIXES and "." in name:
                    continue
                if text[m.end():m.end() + 1] == "/" or (line, name) in seen:
                    continue        # a folder (agents/...): the path check's
                seen.add((line, name))
                if not resolves(name):
                    out.append(f"{page.where(line)}: no module or name {name}")
    return out


def test_modules_resolve():
    failures = module_failures()
    assert not failures, "\n".join(failures)


# ---- commands and their flags


class Parsed(BaseException):
    """Raised in place of parse_args: carries the parser a tool's main built."""

    def __init__(self, parser):
        super().__init__()
        self.parser = parser


def captured_parser(main):
    """The ArgumentParser main(["--help"]) builds, taken at its parse_args (not run)."""

    def stop(self, *args, **kwargs):
        raise Parsed(self)

    with mock.patch.object(argparse.ArgumentParser, "parse_args", stop), \
            mock.patch.object(argparse.ArgumentParser, "parse_known_args", stop):
        try:
            main(["--help"])
        except Parsed as p:
            return p.parser
        except (Exception, SystemExit):
            return None
    return None


def options_of(help_text: str) -> set:
    """The --options of an argparse help text (its option lines, not the help sentences)."""
    out = set()
    for line in help_text.splitlines():
        if re.match(r"^\s{1,8}-", line):
            out |= set(FLAG_RE.findall(re.split(r"\s{2,}", line.strip())[0]))
    return out | {"--help"}


@functools.cache
def help_by_subprocess(cmd: tuple) -> set | None:
    try:
        r = subprocess.run([sys.executable, *cmd, "--help"], cwd=ROOT, capture_output=True,
                           text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return None
    return options_of(r.stdout) if r.returncode == 0 else None


def flags_of_module(mod, cmd: tuple) -> set | None:
    """The options of a tool module: its build_parser(), else its main's parser, else the
    --help of ``python cmd`` in a subprocess (only for a module that uses argparse: another
    would run its work)."""
    build = getattr(mod, "build_parser", None)
    parser = build() if callable(build) else None
    if parser is None and callable(getattr(mod, "main", None)):
        parser = captured_parser(mod.main)
    if isinstance(parser, argparse.ArgumentParser):
        return options_of(parser.format_help())
    source = Path(getattr(mod, "__file__", "") or "")
    if source.is_file() and "argparse" in source.read_text():
        return help_by_subprocess(cmd)
    return None


@functools.cache
def agents_tools() -> dict:
    """{tool: its module name} of ``python -m agents``."""
    cli = importlib.import_module("agents.cli")
    return {name: entry[0] for name, entry in cli.tools().items()}


@functools.cache
def tool_flags(tool: str, with_flags: bool = True):
    """(options, None) of ``python -m agents <tool>``, or (None, why not); without with_flags
    only whether the tool exists and imports ((None, None) if so)."""
    if not (ROOT / "agents" / "__main__.py").is_file():
        return None, "agents/__main__.py does not exist"
    known = agents_tools()
    if tool not in known:
        return None, f"python -m agents has no tool {tool!r}"
    try:
        mod = importlib.import_module(f"agents.cli.{known[tool]}")
    except ImportError as e:
        return None, f"agents.cli.{known[tool]} does not import: {e}"
    if not with_flags:
        return None, None
    flags = flags_of_module(mod, ("-m", "agents", tool))
    return (flags, None) if flags is not None else (None, f"{tool!r}: no argparse parser found")


def runs_as_script(path: Path) -> bool:
    if path.name == "__init__.py":
        return (path.parent / "__main__.py").is_file()
    return "__main__" in path.read_text()


@functools.cache
def module_flags(module: str, with_flags: bool = True):
    """(options, None) of ``python -m module`` (agents.x.y, mvm_env.x), or (None, why not);
    as tool_flags without with_flags."""
    if module.startswith("agents.cli.") and module.count(".") == 2:
        return tool_flags(module.rsplit(".", 1)[1].replace("_", "-"), with_flags)
    f = module_file(module.split("."))
    if f is None:
        return None, f"no module {module}"
    if not runs_as_script(f):
        return None, f"{module} does not run as a script (python -m {module})"
    if not with_flags:
        return None, None
    name = module + ".__main__" if f.name == "__init__.py" else module
    try:
        mod = importlib.import_module(name) if f.name != "__init__.py" or \
            module_file(name.split(".")) else None
    except ImportError as e:
        return None, f"{name} does not import: {e}"
    if mod is None:
        return None, f"{module} has no __main__"
    flags = flags_of_module(mod, ("-m", module))
    return (flags, None) if flags is not None else (None, f"{module}: no argparse parser found")


@functools.cache
def script_flags(script: str, with_flags: bool = True):
    """(options, None) of ``python <script>`` at the repo's root (train.py, evaluate.py), or
    (None, why not); as tool_flags without with_flags."""
    path = ROOT / script
    if not path.is_file():
        return None, f"no script {script}"
    if not with_flags:
        return None, None
    spec = importlib.util.spec_from_file_location(f"doc_script_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    except ImportError as e:
        return None, f"{script} does not import: {e}"
    flags = flags_of_module(mod, (script,))
    return (flags, None) if flags is not None else (None, f"{script}: no argparse parser found")


def commands(text: str):
    """(target, used -m, argument text) of each ``python ...`` command in a code text."""
    for m in COMMAND_RE.finditer(text):
        if placeholder(m.group("target")):
            continue
        rest = text[m.end():]
        end = COMMAND_END_RE.search(rest)
        yield m.group("target"), bool(m.group("m")), rest[:end.start()] if end else rest


def placeholder(token: str) -> bool:
    return "<" in token or token in ("...", "…")


def command_failures() -> list:
    out = []
    for page in pages():
        for line, text in page.code:
            for target, dash_m, args in commands(text):
                where = page.where(line)
                words = args.split()
                if target == "agents":                       # python -m agents <tool>
                    if not words or placeholder(words[0]):
                        continue
                    tool = words[0]
                    if tool.startswith("-"):
                        bad = [f for f in FLAG_RE.findall(args) if f not in ("--help",)]
                        out += [f"{where}: python -m agents has no option {f}" for f in bad]
                        continue
                    if tool == "help":
                        tool = words[1] if len(words) > 1 else None
                        if tool is None or placeholder(tool):
                            continue
                        words = [tool]
                    args = " ".join(words[1:])
                    wanted = FLAG_RE.findall(args)
                    flags, why = tool_flags(tool, bool(wanted))
                    label = f"python -m agents {tool}"
                elif dash_m and target.split(".")[0] in ("agents", "mvm_env", "mvm_lab"):
                    wanted = FLAG_RE.findall(args)
                    flags, why = module_flags(target, bool(wanted))
                    label = f"python -m {target}"
                elif not dash_m and target in ("train.py", "evaluate.py"):
                    wanted = FLAG_RE.findall(args)
                    flags, why = script_flags(target, bool(wanted))
                    label = f"python {target}"
                else:
                    continue                                 # another program's, or a path
                if why:
                    out.append(f"{where}: {why}")
                    continue
                if flags is None:
                    continue                                 # no flags to check
                for f in wanted:
                    if f not in flags:
                        out.append(f"{where}: {label} has no option {f}")
    return out


def test_commands_and_flags_exist():
    failures = command_failures()
    assert not failures, "\n".join(failures)


# ---- console scripts


def script_failures() -> list:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    scripts = set(project.get("scripts", {}))
    out = []
    for page in pages():
        seen = set()
        for line, text in everything(page):
            for m in SCRIPT_RE.finditer(text):
                name = m.group(1).rstrip("-")
                if name == project["name"] or name in scripts or (line, name) in seen:
                    continue
                seen.add((line, name))
                out.append(f"{page.where(line)}: no console script {name} in pyproject.toml")
    return out


def test_console_scripts_exist():
    failures = script_failures()
    assert not failures, "\n".join(failures)


# ---- links and anchors


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: the text without markup, lowercased, every character
    but letters, digits, marks, '_', '-' and spaces dropped, spaces to '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").replace("*", "")
    keep = [c for c in text.lower()
            if c in " -_" or unicodedata.category(c)[0] in "LMN"]
    return "".join(keep).replace(" ", "-")


@functools.cache
def anchors(path: Path) -> frozenset:
    out = set()
    count = {}
    fence = None
    for line in path.read_text().split("\n"):
        m = FENCE_RE.match(line)
        if fence is None and m:
            fence = m.group(1)
            continue
        if fence is not None:
            if line.strip().startswith(fence):
                fence = None
            continue
        out |= set(ANCHOR_TAG_RE.findall(line))
        h = HEADING_RE.match(line)
        if h:
            s = slug(h.group(2))
            n = count.get(s, 0)
            count[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return frozenset(out)


def link_failures() -> list:
    out = []
    for page in pages():
        for m in LINK_RE.finditer(page.prose):
            target = m.group(1)
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):       # http:, https:, mailto:
                continue
            where = page.where(page.line_of(m.start()))
            path, _, anchor = target.partition("#")
            dest = (page.path.parent / path).resolve() if path else page.path
            if not dest.exists():
                out.append(f"{where}: link to a missing page {target}")
                continue
            if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                out.append(f"{where}: no heading #{anchor} in {path or page.rel} "
                           f"(link {target})")
    return out


def test_links_and_anchors_exist():
    failures = link_failures()
    assert not failures, "\n".join(failures)


# ---- the checker itself


def test_slug_follows_github():
    assert slug("13. The integrator: a step per control period") == \
        "13-the-integrator-a-step-per-control-period"
    assert slug("18. The paper's figures 17–21") == "18-the-papers-figures-1721"
    assert slug("Reference optimum (`mvm_lab.optimal`)") == "reference-optimum-mvm_laboptimal"
    assert slug("What was tried, and why the learners struggle here") == \
        "what-was-tried-and-why-the-learners-struggle-here"


def test_checker_finds_what_is_missing(tmp_path, monkeypatch):
    """A page naming a console script, a missing path, module, tool, flag and anchor fails."""
    page = tmp_path / "bad.md"
    page.write_text(
        "# Title\n\nRun `mvm-train`, see `agents/no_such_file.py` and `agents.no_such_mod`.\n\n"
        "```bash\npython -m agents no-such-tool --x\npython train.py --no-such-flag\n"
        "python -m agents.no_such_mod --y\n```\n\n[a](bad.md#nowhere) [b](missing.md)\n")
    bad = Page(page, rel="bad.md")
    monkeypatch.setattr(sys.modules[__name__], "pages", lambda: [bad])
    assert any("bad.md:3: no console script mvm-train" in f for f in script_failures())
    assert any("agents/no_such_file.py" in f for f in path_failures())
    assert any("agents.no_such_mod" in f for f in module_failures())
    found = command_failures()
    assert any("no-such-tool" in f for f in found)
    assert any("python train.py has no option --no-such-flag" in f for f in found)
    assert any("bad.md:8: no module agents.no_such_mod" in f for f in found)
    links = link_failures()
    assert any("#nowhere" in f for f in links) and any("missing.md" in f for f in links)
