#!/usr/bin/env python3
"""The library's import graph: module cycles and imports that run from a
lower layer up to a higher one (docs/ARCHITECTURE.md, "The layers").

    python3 tools/imports.py          # prints both; exits 1 if either is found

A module is a file under src/ (`src/cpu/gemm.rs` is `cpu::gemm`, a
folder's `mod.rs` is the folder). An import is any `crate::a::b` path or
`super::` path in the file's code (comments and doc comments aside), cut
to the longest module that exists. `pub use` lines in `src/lib.rs` (the
root's re-exports) do not count. The command line (`src/cli/`,
`src/main.rs`) is a program over the library and is left out.
"""

import re
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"

# Lower layers first; a module may import its own layer and those below.
# A folder may span layers (`runtime/`: the options and the plan trait
# below the backends, the backend and session above them, the streaming
# runtime above perception); the longest prefix names a module's layer.
LAYERS = [
    ["error", "rng", "io"],
    ["config", "ops", "graph"],
    ["runtime::options", "runtime::plan"],
    ["reference"],
    ["cpu", "gpu", "passes"],
    ["runtime::backend", "runtime::session", "runtime", "model"],
    ["media", "data"],
    ["perception"],
    ["runtime::stream", "runtime::pipeline"],
    ["media::overlay", "metrics"],
    ["capi"],
    ["lib"],
]


def modules():
    out = {}
    for f in SRC.rglob("*.rs"):
        rel = f.relative_to(SRC)
        if rel.parts[0] == "cli" or rel.name == "main.rs":
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "mod":
            parts.pop()
        out["::".join(parts) or "lib"] = f
    return out


def code_of(path):
    text = path.read_text()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    lines = []
    for line in text.splitlines():
        line = line.split("//")[0]
        lines.append(line)
    return "\n".join(lines)


def resolve(path, mods):
    parts = path.split("::")
    for n in range(len(parts), 0, -1):
        name = "::".join(parts[:n])
        if name in mods:
            return name
    return None


def imports(name, path, mods):
    code = code_of(path)
    if name == "lib":
        code = "\n".join(l for l in code.splitlines() if not l.strip().startswith("pub use"))
    here = name.split("::") if name != "lib" else []
    # A file that is not a folder's mod.rs: `super` is its folder.
    folder = here if path.name == "mod.rs" else here[:-1]
    found = set()
    for m in re.finditer(r"\bcrate((?:::\w+)+)", code):
        target = resolve(m.group(1)[2:], mods)
        if target and target != name:
            found.add(target)
    # `use super::{a, b::c}` and `super::a::b` paths.
    for m in re.finditer(r"\bsuper::(\{[^}]*\}|\w+(?:::\w+)*)", code):
        body = m.group(1)
        names = re.findall(r"\w+(?:::\w+)*", body) if body.startswith("{") else [body]
        base = folder[:-1] if path.name == "mod.rs" else folder
        for n in names:
            target = resolve("::".join(base + n.split("::")), mods)
            if target and target != name:
                found.add(target)
    return found


def layer_of(name):
    best = None
    for i, layer in enumerate(LAYERS):
        for prefix in layer:
            if name == prefix or name.startswith(prefix + "::"):
                if best is None or len(prefix) > best[1]:
                    best = (i, len(prefix))
    return None if best is None else best[0]


def cycles(graph):
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def main():
    mods = modules()
    graph = {name: imports(name, path, mods) for name, path in mods.items()}
    # A module importing its own submodule (a folder's mod.rs) is not a cycle.
    for name in graph:
        graph[name] = {t for t in graph[name] if not t.startswith(name + "::")}
    bad = 0
    for comp in cycles(graph):
        bad += 1
        print("cycle:", " <-> ".join(comp))
    for name, targets in sorted(graph.items()):
        ln = layer_of(name)
        for t in sorted(targets):
            lt = layer_of(t)
            if ln is not None and lt is not None and lt > ln:
                bad += 1
                print(f"upward: {name} (layer {ln}) imports {t} (layer {lt})")
    edges = sum(len(t) for t in graph.values())
    print(f"{len(graph)} modules, {edges} imports: {bad} problems")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
