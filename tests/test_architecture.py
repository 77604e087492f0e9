"""The architecture as tests: no import cycle, no upward import, no private name borrowed.

Every module under ``fgslam/`` (and ``factors/``, installed as ``fgslam.factors``) is parsed with
``ast``; nothing is imported. Imports at module level, inside functions and under
``if TYPE_CHECKING:`` all count: a type-only import still says which layer knows which.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Where each top-level package's files live (pyproject's package-dir).
PACKAGE_DIRS = {"fgslam": ROOT / "fgslam", "fgslam.factors": ROOT / "factors"}

#: The layers, lowest first (docs/architecture.md, shared DESIGN.md). A module may import from its
#: own layer and from the layers before it, never from a later one. Prefixes are module names; a
#: module belongs to the layer of its longest matching prefix.
#:
#: Where this list departs from the design sketch, the code is the reason:
#: - ``caveats`` (the run-warnings record) is in the base layer: any layer may record into it.
#: - ``screening`` (the run's checks of its data and result) is the pipeline's, below ``run``.
#: - ``records`` (``association``, ``estimate``, ``bounds``) are plain data on ``types``: what the
#:   front end, the backend, the filters and evaluation hand each other (issue 18, item 3).
#: - ``eval`` and ``filters`` sit above the graph in the list, but must not import it (FORBIDDEN).
#: - ``results`` (``extents``, ``results``, ``summary``) write a solve's files and read the
#:   graph's values: above the pipeline, below the plots that draw them.
#: - ``run`` and ``compare`` are the library's jobs: they solve, evaluate and write figures, so
#:   they sit above ``viz``; ``reproduce`` runs them; ``cli`` calls everything.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    (
        "base",
        (
            "fgslam",
            "fgslam.constants",
            "fgslam.errors",
            "fgslam.values",
            "fgslam.caveats",
            "fgslam.extras",
            "fgslam.timing",
            "fgslam.jit",
        ),
    ),
    ("types", ("fgslam.types",)),
    ("records", ("fgslam.association", "fgslam.estimate", "fgslam.bounds")),
    ("geometry", ("fgslam.geometry",)),
    ("scenario+sim", ("fgslam.scenario", "fgslam.scenarios", "fgslam.sim")),
    ("io", ("fgslam.io",)),
    ("factors", ("fgslam.factors",)),
    ("classic", ("fgslam.classic",)),
    ("snapshot", ("fgslam.snapshot",)),
    ("graph", ("fgslam.graph",)),
    ("frontend", ("fgslam.frontend",)),
    ("filters", ("fgslam.filters",)),
    ("pipeline", ("fgslam.pipeline", "fgslam.screening")),
    ("eval", ("fgslam.eval",)),
    ("results", ("fgslam.extents", "fgslam.results", "fgslam.summary")),
    ("viz", ("fgslam.viz",)),
    (
        "run",
        (
            "fgslam.run",
            "fgslam.compare",
            "fgslam.snapshot_run",
            "fgslam.sweep",
            "fgslam.sweep_table",
        ),
    ),
    ("reproduce", ("fgslam.reproduce",)),
    ("cli", ("fgslam.cli", "fgslam.__main__")),
]

#: Imports forbidden although the layer order allows them (issue 18): the filters and evaluation
#: work on plain records (``Estimate``, ``Bound``, ``Association``), never on the backend's
#: variables, keys or graph, and know nothing of the front end; ``compare`` reaches the graph only
#: through the pipeline.
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "fgslam.filters": ("fgslam.graph", "fgslam.frontend", "fgslam.pipeline"),
    "fgslam.eval": ("fgslam.graph", "fgslam.frontend", "fgslam.pipeline"),
    "fgslam.compare": ("fgslam.graph", "fgslam.frontend"),
}

#: No module in these packages over this many lines (issue 18).
MAX_LINES = 600
SIZE_CHECKED = ("fgslam/frontend", "fgslam/graph", "fgslam/snapshot")


def _modules() -> dict[str, Path]:
    """Module name -> file, for every module of the installed packages."""
    out = {}
    for package, folder in PACKAGE_DIRS.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _resolve(module: str, node: ast.ImportFrom) -> str:
    """The absolute module name an ``ImportFrom`` reads (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not _is_package(module):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _imports(module: str) -> Iterator[tuple[str, int, list[str]]]:
    """``(imported fgslam module, line, names taken from it)`` for every import in ``module``."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in MODULES:
                    yield alias.name, node.lineno, []
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(module, node)
            if source not in MODULES:
                continue
            names = []
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                if sub in MODULES:  # ``from fgslam.graph import keys``: the submodule itself
                    yield sub, node.lineno, []
                else:
                    names.append(alias.name)
            if names:
                yield source, node.lineno, names


IMPORTS = {m: list(_imports(m)) for m in MODULES}


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _layer(module: str) -> int:
    best, rank = -1, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if _within(module, p) and len(p) > best:
                best, rank = len(p), i
    assert rank >= 0, f"{module} is in no layer of LAYERS: add it there"
    return rank


def test_every_module_has_a_layer() -> None:
    for module in MODULES:
        _layer(module)


def test_no_import_cycle() -> None:
    """Tarjan's strongly connected components of the module graph: each must be one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w, _, _ in IMPORTS[v]:
            if w == v:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in MODULES:
        if module not in index:
            visit(module)
    lines = []
    for component in cycles:
        members = set(component)
        edges = [
            f"{m}:{line} imports {w}"
            for m in component
            for w, line, _ in IMPORTS[m]
            if w in members and w != m
        ]
        lines.append(" <-> ".join(component) + "\n    " + "\n    ".join(edges))
    assert not cycles, "import cycles:\n" + "\n".join(lines)


def test_layers_import_only_downwards() -> None:
    bad = []
    for module in MODULES:
        mine = _layer(module)
        for target, line, _ in IMPORTS[module]:
            theirs = _layer(target)
            if theirs > mine:
                bad.append(
                    f"{module}:{line} ({LAYERS[mine][0]}) imports {target} ({LAYERS[theirs][0]})"
                )
            for prefix, banned in FORBIDDEN.items():
                if _within(module, prefix) and any(_within(target, b) for b in banned):
                    bad.append(f"{module}:{line} imports {target} (forbidden for {prefix})")
    assert not bad, "upward or forbidden imports:\n" + "\n".join(bad)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_no_module_imports_another_modules_private_names() -> None:
    """``from m import _x`` or ``m._x`` on an imported module ``m``: what is shared is public."""
    bad = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        aliases: dict[str, str] = {}  # local name -> fgslam module
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in MODULES and a.asname:
                        aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                source = _resolve(module, node)
                for a in node.names:
                    sub = f"{source}.{a.name}"
                    if sub in MODULES:
                        aliases[a.asname or a.name] = sub
                    elif source in MODULES and source != module and _private(a.name):
                        bad.append(f"{module}:{node.lineno} imports {source}.{a.name}")
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and aliases[node.value.id] != module
                and _private(node.attr)
            ):
                bad.append(f"{module}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}")
    assert not bad, "private names used outside their module:\n" + "\n".join(bad)


def test_frontend_and_graph_modules_are_at_most_600_lines() -> None:
    long = []
    for folder in SIZE_CHECKED:
        for path in sorted((ROOT / folder).rglob("*.py")):
            n = len(path.read_text().splitlines())
            if n > MAX_LINES:
                long.append(f"{path.relative_to(ROOT)}: {n} lines")
    assert not long, f"modules over {MAX_LINES} lines:\n" + "\n".join(long)


#: No function in those packages over this many lines (issue 18: "no function over about 80").
MAX_FUNCTION_LINES = 80


def test_frontend_and_graph_functions_are_at_most_80_lines() -> None:
    long = []
    for folder in SIZE_CHECKED:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    n = node.end_lineno - node.lineno + 1
                    if n > MAX_FUNCTION_LINES:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {n}")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(long)
