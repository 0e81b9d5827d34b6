"""The layers call only down.

- No import circle among the project's modules (imports inside functions included).
- The toolkit's packages (``agents.<package>``) keep the order of ``LAYERS``: each imports only
  the ones before it, so there is no circle at package level either.
- The runtime ``mvm_env`` never imports the toolkit ``agents``.
- No private name (``_name``) is used outside the module that defines it.
- docs/design.md shows the same order.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mvm_env", "agents")
#: the toolkit's packages, lowest first: each may import only those before it
LAYERS = ("cache", "drivers", "optimal", "plan_drivers", "baselines", "rl", "registry",
          "evaluation", "design", "experiments", "cli", "__main__")


def _module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported(path, name):
    """(module, imported name or None) for each import of the module ``name`` (file ``path``),
    anywhere in its body."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out += [(mod, a.name) for a in node.names]
    return out


def _files():
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def graph():
    files = _files()
    edges = {}
    for name, path in files.items():
        deps = set()
        for mod, what in _imported(path, name):
            if what and f"{mod}.{what}" in files:       # `from pkg import module`
                mod = f"{mod}.{what}"
            while mod and mod not in files:     # `from .physics import rk4_step` -> physics
                mod = mod.rpartition(".")[0]
            # a package's own __init__ re-exporting its modules is not a dependency of theirs
            if mod and mod != name and not name.startswith(mod + "."):
                deps.add(mod)
        edges[name] = deps
    return edges


def cycles(edges):
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def chain(edges, comp):
    """One circle through the nodes of ``comp``, as a list that ends where it starts."""
    start = comp[0]
    path, seen = [start], {start}
    while True:
        nxt = sorted(w for w in edges[path[-1]] if w in comp)
        back = [w for w in nxt if w in seen]
        if back:
            return path[path.index(back[0]):] + [back[0]]
        path.append(nxt[0])
        seen.add(nxt[0])


def package_graph(edges):
    """agents.<package> -> the agents packages it imports (modules of agents/ count as packages)."""
    def pkg(m):
        return m.split(".")[1] if m.startswith("agents.") else None

    out = {}
    for m, deps in edges.items():
        p = pkg(m)
        if p is None:
            continue
        out.setdefault(p, set()).update(q for q in map(pkg, deps) if q and q != p)
    return out


def test_no_import_circle():
    edges = graph()
    assert [chain(edges, c) for c in cycles(edges)] == []


def test_no_package_circle_in_the_toolkit():
    edges = package_graph(graph())
    assert [" -> ".join(chain(edges, c)) for c in cycles(edges)] == []


def test_the_toolkit_keeps_its_layer_order():
    edges = package_graph(graph())
    assert set(edges) <= set(LAYERS), f"packages missing from LAYERS: {set(edges) - set(LAYERS)}"
    up = sorted(f"agents.{p} -> agents.{q}" for p, deps in edges.items() for q in deps
                if LAYERS.index(q) >= LAYERS.index(p))
    assert up == []


def test_the_runtime_never_imports_the_toolkit():
    edges = graph()
    up = {m: sorted(d for d in deps if d.split(".")[0] == "agents")
          for m, deps in edges.items() if m.startswith("mvm_env")}
    assert {m: d for m, d in up.items() if d} == {}


def _private_uses(path, name, files):
    """Private names of other project modules that the module uses: imported by name, or
    read as an attribute of an imported module."""
    tree = ast.parse(path.read_text(), str(path))
    aliases, out = {}, []
    for mod, what in _imported(path, name):
        target = f"{mod}.{what}" if what and f"{mod}.{what}" in files else mod
        if what and target == mod and mod in files and mod != name and what.startswith("_") \
                and not what.startswith("__"):
            out.append(f"{name} imports {mod}.{what}")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and not node.level:
            for a in node.names:
                if f"{node.module}.{a.name}" in files:
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in files:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__") and aliases[node.value.id] != name):
            out.append(f"{name} reads {aliases[node.value.id]}.{node.attr}")
    return out


def test_no_private_name_crosses_a_module():
    files = _files()
    found = sorted({u for name, path in files.items() for u in _private_uses(path, name, files)})
    assert found == []


def test_the_design_page_shows_the_layer_order():
    text = (ROOT / "docs" / "design.md").read_text()
    shown = re.findall(r"^\s*(\w+)/?\s+L(\d+)\b", text, flags=re.M)
    order = [n for n, _ in sorted(shown, key=lambda s: int(s[1]))]
    assert order == [p for p in LAYERS if p != "__main__"]


def test_the_checks_see_a_circle_and_a_private_use(tmp_path):
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(edges) == [["a", "b", "c"]]
    assert chain(edges, ["a", "b", "c"]) == ["a", "b", "c", "a"]
    f = tmp_path / "m.py"
    f.write_text("from agents.drivers.policy import _x\nimport agents.cache as C\nC._y\n")
    files = {"agents.drivers.policy": f, "agents.cache": f, "m": f}
    assert _private_uses(f, "m", files) == ["m imports agents.drivers.policy._x",
                                            "m reads agents.cache._y"]
