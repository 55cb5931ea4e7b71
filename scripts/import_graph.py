"""The import graph of ``mincd_bench/``: cycles between modules, imports against the layer order,
the largest file and the longest function. Reads the sources with ``ast``; nothing is imported.

Every ``import`` / ``from ... import`` statement counts, wherever it stands (module level, inside
a function, under ``if``): a function-level import is as much a dependency as a top-level one,
it only runs later. An edge goes from the importing module to the imported one (``from pkg import
name`` goes to ``pkg.name`` when that is a module of the package, else to ``pkg``); imports of
anything outside the package are ignored, and so is ``importlib.import_module`` of a string
(invisible here, which is one more reason not to use it).

Layer order, low to high (a module may import its own layer and the ones below, never above)::

    floor     mincd_bench/__init__, atomic, errors, quiet, processes, rank, file_lock, pixel_scale,
              config
    geometry  pure tensor functions: SE(3), cameras, PnP solvers, Chamfer, Sinkhorn
    data      formats, preparation, the renderer, the typed batch, the DataModule
    models    networks; they read batches (data) and call geometry
    losses    training objectives on model outputs and GT pairs
    metrics   test-time scoring of a model's correspondences
    methods   LightningModules: a model plus its losses and metrics
    bench     runs, records, tables, leaderboard: they execute methods
    commands  the CLI's command groups, each a thin layer over bench/
    cli       the entry point that assembles the commands

Why this order: each layer is what the next one is made of. The floor holds what every part needs
and that needs nothing (an atomic file write, a file lock, the error type, the process's rank,
the config loader and its pixel scaling); geometry is pure maths; data produces what models consume;
losses and metrics judge model outputs (losses while training, metrics while testing, so metrics may
reuse a loss's GT test but not the other way round); a method combines the three; the bench runs
methods and records what they did; the commands and the CLI are the user's door to the bench.

Usage: python scripts/import_graph.py [PACKAGE_DIR]   (default: mincd_bench/ beside this script)
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "",
        "atomic",
        "errors",
        "quiet",
        "processes",
        "rank",
        "file_lock",
        "pixel_scale",
        "config",
        "optim",
    ),
    ("geometry",),
    ("data",),
    ("models",),
    ("losses",),
    ("metrics",),
    ("methods",),
    ("bench",),
    ("commands",),
    ("cli",),
)


@dataclass
class Module:
    name: str  # dotted, e.g. mincd_bench.bench.runner
    path: Path
    tree: ast.Module
    lines: int


@dataclass
class Report:
    modules: dict[str, Module]
    edges: dict[str, set[str]]
    cycles: list[list[str]] = field(default_factory=list)
    upward: list[tuple[str, str]] = field(default_factory=list)
    unlayered: list[str] = field(default_factory=list)
    largest_file: tuple[str, int] = ("", 0)
    longest_function: tuple[str, int] = ("", 0)


def load_modules(package_dir: Path) -> dict[str, Module]:
    """Dotted module name -> :class:`Module` for every ``.py`` under ``package_dir``."""
    package_dir = Path(package_dir)
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = (package_dir.name, *path.relative_to(package_dir).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        text = path.read_text()
        out[".".join(parts)] = Module(
            ".".join(parts), path, ast.parse(text, filename=str(path)), len(text.splitlines())
        )
    return out


def _is_package(module: Module) -> bool:
    return module.path.name == "__init__.py"


def imports_of(module: Module, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``module`` imports (at any depth of its body)."""
    out = set()
    for node in ast.walk(module.tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the module's package, one level up per extra dot
                package = (
                    module.name.split(".") if _is_package(module) else module.name.split(".")[:-1]
                )
                package = package[: len(package) - (node.level - 1)]
                base = ".".join(package + ([base] if base else []))
            targets = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base
                for alias in node.names
            ]
        else:
            continue
        for target in targets:
            while target and target not in known:  # import a.b.c of a module a.b
                target = target.rpartition(".")[0]
            if target and target != module.name:
                out.add(target)
    return out


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one node, each sorted, sorted by
    first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(edges.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return sorted(found)


def layer_of(name: str) -> int | None:
    """Index in :data:`LAYERS` of a dotted module name (its first part below the package), or
    None."""
    parts = name.split(".")
    top = parts[1] if len(parts) > 1 else ""
    return next((i for i, layer in enumerate(LAYERS) if top in layer), None)


def longest_function(modules: dict[str, Module]) -> tuple[str, int]:
    """``("module:Qual.name", lines)`` of the longest function or method (decorators excluded)."""
    best = ("", 0)

    def walk(node: ast.AST, prefix: str, module: str) -> None:
        nonlocal best
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                qual = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    size = child.end_lineno - child.lineno + 1
                    if size > best[1]:
                        best = (f"{module}:{qual}", size)
                walk(child, qual + ".", module)
            else:
                walk(child, prefix, module)

    for name, module in sorted(modules.items()):
        walk(module.tree, "", name)
    return best


def analyse(package_dir: Path) -> Report:
    modules = load_modules(package_dir)
    known = set(modules)
    edges = {name: imports_of(module, known) for name, module in modules.items()}
    report = Report(modules, edges)
    report.cycles = strongly_connected(edges)
    for src, targets in sorted(edges.items()):
        for dst in sorted(targets):
            a, b = layer_of(src), layer_of(dst)
            if a is not None and b is not None and b > a:
                report.upward.append((src, dst))
    report.unlayered = sorted(name for name in modules if layer_of(name) is None)
    largest = max(modules.values(), key=lambda m: (m.lines, m.name))
    report.largest_file = (str(largest.path.relative_to(Path(package_dir).parent)), largest.lines)
    report.longest_function = longest_function(modules)
    return report


def layer_name(name: str) -> str:
    i = layer_of(name)
    return "?" if i is None else ("floor" if i == 0 else LAYERS[i][0])


def render(report: Report) -> list[str]:
    n_edges = sum(len(v) for v in report.edges.values())
    out = [
        f"{len(report.modules)} modules, {n_edges} import edges (function-level imports included)",
        f"cycles (strongly connected components of more than one module): {len(report.cycles)}",
    ]
    for component in report.cycles:
        out.append("  " + " <-> ".join(component))
    pairs = sorted({(layer_name(src), layer_name(dst)) for src, dst in report.upward})
    out.append(
        f"upward imports (against the layer order): {len(report.upward)} module edges, "
        f"{len(pairs)} layer pairs"
        + (f" ({', '.join(f'{a} -> {b}' for a, b in pairs)})" if pairs else "")
    )
    for src, dst in report.upward:
        out.append(f"  {src} ({layer_name(src)}) -> {dst} ({layer_name(dst)})")
    if report.unlayered:
        out.append(f"modules outside every layer: {', '.join(report.unlayered)}")
    out.append(f"largest file: {report.largest_file[0]} ({report.largest_file[1]} lines)")
    out.append(
        f"longest function: {report.longest_function[0]} ({report.longest_function[1]} lines)"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    package_dir = Path(args[0]) if args else ROOT / "mincd_bench"
    for line in render(analyse(package_dir)):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
