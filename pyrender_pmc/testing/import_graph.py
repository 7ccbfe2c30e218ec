"""The package's static import graph and its cycles (issue 17: no import circles).

Every ``import pyrender_pmc...`` / ``from ... import`` in every module — module level or inside a function,
since a function-local import only hides a circle — is an edge; a cycle is a strongly connected component
of more than one module. ``python -m pyrender_pmc.testing.import_graph`` prints the cycles (none: exit 0)
and, with ``--edges``, the whole graph.
"""
from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]


def modules(package: Path = PACKAGE) -> dict:
    """{dotted module name: file} of every module of the package."""
    out = {}
    for f in sorted(package.rglob("*.py")):
        parts = f.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _imported(name: str, f: Path, known: dict) -> set:
    is_pkg = f.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    deps = set()
    for node in ast.walk(ast.parse(f.read_text(), str(f))):
        if isinstance(node, ast.Import):
            deps.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                mod = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:   # "from pkg import module" imports the module
                deps.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod)
    return {d for d in deps if d in known and d != name}


def graph(package: Path = PACKAGE) -> dict:
    known = modules(package)
    return {name: _imported(name, f, known) for name, f in known.items()}


def cycles(g: dict) -> list:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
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

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(g) + 100))
    try:
        for v in sorted(g):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return sorted(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edges", action="store_true", help="print every module's imports of the package")
    a = ap.parse_args(argv)
    g = graph()
    if a.edges:
        for name in sorted(g):
            print(f"{name}: {', '.join(sorted(g[name])) or '-'}")
    found = cycles(g)
    for c in found:
        print("cycle: " + " <-> ".join(c))
    if not found:
        print(f"no import cycle among {len(g)} modules")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
