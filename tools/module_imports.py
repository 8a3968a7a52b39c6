#!/usr/bin/env python3
"""List which top-level modules of `src/` name which others (`crate::MODULE`), and any circles.

Usage: python3 tools/module_imports.py [--files]

Every `crate::NAME` (or, in the binary's modules, `lidarflow::NAME`) path in a file counts, in `use` lines (braced groups included) and in code,
so a qualified call such as `crate::io::OPS[0]` is an import as much as a `use` is. Doc comments
and line comments are skipped. `--files` prints, for each edge, the files that make it.
"""
import re
import sys
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"


def top_module(path: Path) -> str:
    rel = path.relative_to(SRC)
    name = rel.parts[0]
    return name[:-3] if name.endswith(".rs") else name


def crate_paths(text: str):
    text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
    # `crate::` inside the library; the binary's modules reach the library as `lidarflow::`.
    for m in re.finditer(r"(?:crate|lidarflow)::(\{[^}]*\}|[a-z_]+)", text):
        group = m.group(1)
        if group.startswith("{"):
            # `use crate::{a::X, b}`: the first segment of each item.
            for item in re.findall(r"(?:^|[{,])\s*([a-z_]+)", group):
                yield item
        else:
            yield group


def main() -> int:
    modules = {top_module(p) for p in SRC.rglob("*.rs")} - {"lib", "main"}
    edges = defaultdict(set)
    for path in sorted(SRC.rglob("*.rs")):
        src = top_module(path)
        if src in ("lib", "main"):
            continue
        for dst in crate_paths(path.read_text()):
            if dst in modules and dst != src:
                edges[(src, dst)].add(str(path.relative_to(SRC.parent)))
    graph = defaultdict(set)
    for (a, b) in edges:
        graph[a].add(b)
    for a in sorted(modules):
        print(f"{a:<9} -> {', '.join(sorted(graph[a])) or '(nothing)'}")
        if "--files" in sys.argv:
            for b in sorted(graph[a]):
                print(f"    {b}: {' '.join(sorted(edges[(a, b)]))}")
    # Strongly connected components (Tarjan): any with more than one module is a circle.
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
            comps.append(comp)

    for v in sorted(modules):
        if v not in index:
            visit(v)
    circles = [sorted(c) for c in comps if len(c) > 1]
    if circles:
        for c in circles:
            files = sorted({f for (a, b), fs in edges.items() if a in c and b in c for f in fs})
            print(f"circle: {' <-> '.join(c)} ({len(files)} files)")
        return 1
    print("no circle")
    return 0


if __name__ == "__main__":
    sys.exit(main())
