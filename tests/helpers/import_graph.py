"""The layers of missionplan and sitl, and the import graph read from the sources (issue 15).

:data:`LAYERS` is the architecture written down: each layer, bottom to top, with the module
prefixes it owns and the layers it may import. A module belongs to the layer of its longest
matching prefix. :func:`import_graph` reads every ``import`` statement of the two packages with
``ast`` (function-level imports included, nothing executed), so the layer test checks the code
as written, and ``tools/architecture_graph.py`` draws the same graph into ``docs/architecture.md``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("missionplan", "sitl")


@dataclass(frozen=True)
class Layer:
    """One floor of the house: the module prefixes it owns and the layers below it that it may use."""

    name: str
    prefixes: tuple[str, ...]
    uses: tuple[str, ...]
    owns: str


LAYERS: tuple[Layer, ...] = (
    Layer("core", ("missionplan.core", "missionplan"), (),
          "scenario (TOML contract), plan (JSON contract), errors, atomic file writes"),
    Layer("mavlink", ("sitl.mavlink", "sitl"), ("core",),
          "MAVLink protocol table and autopilot profiles, mission items, links and transports, signing"),
    Layer("world", ("missionplan.world",), ("core",),
          "the grid: probability, detection, no-fly cells, footprints, line of sight; separation; geodesy"),
    Layer("objective", ("missionplan.objective",), ("core", "world"),
          "the payoff model (looks, increments, Eq. 4-10), ideal paths, certified bounds, flown payoff"),
    Layer("planning", ("missionplan.planning",), ("core", "world", "objective"),
          "the Planner registry and validation (engine, stages, improvers and methods are sub-layers)"),
    Layer("planning.engine", ("missionplan.planning.engine",), ("core", "world", "objective", "planning"),
          "the concurrent receding-horizon fleet, reachability tables, numba kernels"),
    Layer("planning.stages", ("missionplan.planning.stages",),
          ("core", "world", "objective", "planning", "planning.engine"),
          "GMM decomposition, prioritisation and allocation (Eq. 18-32)"),
    Layer("planning.improve", ("missionplan.planning.improve",),
          ("core", "world", "objective", "planning", "planning.engine"),
          "whole-path label DP and window DP improvers"),
    Layer("planning.methods", ("missionplan.planning.methods",),
          ("core", "world", "objective", "planning", "planning.engine", "planning.stages", "planning.improve"),
          "gmm-rhc, best and the paper's baselines, one module each"),
    Layer("planning.make", ("missionplan.planning.make",),
          ("core", "world", "objective", "planning", "planning.methods"),
          "make_plan: run a registered method, check it, score it"),
    Layer("study", ("missionplan.study",), ("core", "world", "objective", "planning", "planning.make",
                                             "planning.engine"),
          "the paper's comparison study, figures, the scenario generator"),
    Layer("export", ("missionplan.export",), ("core", "world", "mavlink"),
          "plan -> mission set: mission building, timing, fences, ground-station file formats"),
    Layer("geo", ("missionplan.geo",), ("core", "world", "export"),
          "importers for real searches: areas, priors, buildings, no-fly zones, launch points -> scenarios"),
    Layer("vehicle", ("sitl.vehicle",), ("core", "mavlink"),
          "the simulated autopilot"),
    Layer("gcs", ("sitl.gcs",), ("core", "mavlink", "world", "objective", "export"),
          "the ground-station client: transfer, upload, commands, fleet start, monitor, time keeping, report"),
    Layer("launch", ("sitl.launch",), ("core", "mavlink", "export"),
          "the ArduPilot SITL launcher and the lossy relay"),
    Layer("flight", ("missionplan.flight",),
          ("core", "mavlink", "world", "objective", "planning", "planning.make", "export", "vehicle", "gcs",
           "launch"),
          "fly a mission set: upload, start, keep time, re-plan in flight; the demo"),
    Layer("cli", ("missionplan.cli", "missionplan.__main__"),
          tuple(n for n in ("core", "mavlink", "world", "objective", "planning", "planning.make", "study",
                            "export", "geo", "vehicle", "gcs", "launch", "flight")),
          "the command line: one module per subcommand, exit codes"),
)

BY_NAME = {layer.name: layer for layer in LAYERS}


def layer_of(module: str) -> Layer:
    """The layer owning ``module`` (longest matching prefix)."""
    best, best_len = None, -1
    for layer in LAYERS:
        for p in layer.prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = layer, len(p)
    if best is None:
        raise KeyError(module)
    return best


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """{dotted module name: source file} of every module of :data:`PACKAGES`."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(root: Path = ROOT) -> dict[str, set[tuple[str, int]]]:
    """{module: {(imported module, line)}} over the project's own modules only."""
    files = module_files(root)
    known = set(files)
    graph: dict[str, set[tuple[str, int]]] = {}
    for mod, path in files.items():
        edges: set[tuple[str, int]] = set()
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, mod, path.name == "__init__.py")
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in known:   # "import a.b.c" of a package: the deepest project module
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    edges.add((t, node.lineno))
        graph[mod] = edges
    return graph


def _own_package(module: str, target: str) -> bool:
    """``target`` is a submodule of the package ``module`` (an ``__init__`` re-exporting its own names)."""
    return target.startswith(module + ".")


def layer_violations(graph: dict[str, set[tuple[str, int]]]) -> list[str]:
    """One line per import that reaches a layer its layer may not use."""
    bad = []
    for mod, edges in sorted(graph.items()):
        src = layer_of(mod)
        for target, line in sorted(edges):
            dst = layer_of(target)
            if dst.name != src.name and dst.name not in src.uses:
                bad.append(f"{mod}:{line} imports {target}: layer {src.name!r} may not use {dst.name!r}")
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        work = [(v, iter(sorted(graph.get(v, ()))))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def module_cycles(graph: dict[str, set[tuple[str, int]]]) -> list[list[str]]:
    """Import cycles between modules (a package's ``__init__`` importing its own submodules excluded)."""
    simple = {m: {t for t, _ in e if not _own_package(m, t)} for m, e in graph.items()}
    return cycles(simple)


def package_graph(graph: dict[str, set[tuple[str, int]]]) -> dict[str, set[str]]:
    """{package: {package it imports}} (a module's package is its parent; a package is its own)."""
    files = module_files()

    def pkg(m: str) -> str:
        return m if files.get(m, Path()).name == "__init__.py" else m.rpartition(".")[0] or m

    out: dict[str, set[str]] = {}
    for m, edges in graph.items():
        a = pkg(m)
        out.setdefault(a, set())
        for t, _ in edges:
            b = pkg(t)
            if b != a and not _own_package(a, b) and not _own_package(b, a):
                out[a].add(b)
    return out


def layer_edges(graph: dict[str, set[tuple[str, int]]]) -> dict[str, dict[str, int]]:
    """{layer: {layer it imports: number of importing statements}}, for the diagram."""
    out: dict[str, dict[str, int]] = {layer.name: {} for layer in LAYERS}
    for mod, edges in graph.items():
        a = layer_of(mod).name
        for t, _ in edges:
            b = layer_of(t).name
            if a != b:
                out[a][b] = out[a].get(b, 0) + 1
    return out


def mermaid(graph: dict[str, set[tuple[str, int]]]) -> str:
    """The layer graph as a Mermaid flowchart (top layer first; an arrow reads "imports")."""
    edges = layer_edges(graph)
    ident = {layer.name: layer.name.replace(".", "_") for layer in LAYERS}
    lines = ["flowchart TD"]
    for layer in reversed(LAYERS):
        label = layer.name + ": " + ", ".join(p for p in layer.prefixes if p not in PACKAGES)
        lines.append(f'    {ident[layer.name]}["{label}"]')
    for layer in reversed(LAYERS):
        for dst, n in sorted(edges[layer.name].items(), key=lambda kv: [x.name for x in LAYERS].index(kv[0])):
            lines.append(f"    {ident[layer.name]} -->|{n}| {ident[dst]}")
    return "\n".join(lines) + "\n"
