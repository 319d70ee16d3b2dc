"""The package's import graph: no cycles, and each layer imports only the layers below it.

The graph is read from the source (every ``import`` and ``from ... import`` statement, also
those inside functions and under ``TYPE_CHECKING``), one node per module. The layer order is
that of ``docs/architecture.md`` (and ``/work/shared/docs/house-style.md``), from the bottom:

0. the foundation: ``errors``, ``schema``, ``config``, ``isa``, ``geo``, ``safety``,
   ``atomic``, ``_arrow``, ``_memory``, ``segments``, ``summary``, and ``writers.streams``
   (the simulated streams type that readers and writers share);
1. ``readers`` and ``filter`` (neither imports the other);
2. ``align`` (from a read log to the aligned table), ``kernel`` (the environment side of the
   kernel choice, over ``filter.dispatch``), ``writers`` (the ROS writers use the readers'
   message definitions);
3. ``result`` (the replay's result type, shared by the pipeline, the output and reports);
4. ``output``;
5. ``pipeline`` and ``simulate``;
6. ``validate`` (GPS outages cut into a log, every estimator scored);
7. ``report``, and ``cli_options`` (the click options, config loading and error handling
   that the command line and batch share);
8. ``batch`` (it builds reports), and ``cli_inspect`` (the ``inspect`` command);
9. ``cli`` on top (10: ``__main__``, which only calls it).

A module may import a module of a lower layer, or one of its own group (a subpackage or a
top-level module); the foundation's modules may import each other. The cycle check covers
the imports inside a group and inside the foundation.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "zsb_replay"

#: Module name prefix -> layer (the longest matching prefix wins).
LAYERS: dict[str, int] = {
    "zsb_replay": 0,
    "zsb_replay.errors": 0,
    "zsb_replay.schema": 0,
    "zsb_replay.config": 0,
    "zsb_replay.isa": 0,
    "zsb_replay.geo": 0,
    "zsb_replay.safety": 0,
    "zsb_replay.atomic": 0,
    "zsb_replay._arrow": 0,
    "zsb_replay._memory": 0,
    "zsb_replay.segments": 0,
    "zsb_replay.summary": 0,
    "zsb_replay.writers.streams": 0,
    "zsb_replay.readers": 1,
    "zsb_replay.filter": 1,
    "zsb_replay.align": 2,
    "zsb_replay.kernel": 2,
    "zsb_replay.writers": 2,
    "zsb_replay.result": 3,
    "zsb_replay.output": 4,
    "zsb_replay.pipeline": 5,
    "zsb_replay.simulate": 5,
    "zsb_replay.validate": 6,
    "zsb_replay.report": 7,
    "zsb_replay.cli_options": 7,
    "zsb_replay.batch": 8,
    "zsb_replay.cli_inspect": 8,
    "zsb_replay.cli": 9,
    "zsb_replay.__main__": 10,
}


def module_files(package: Path) -> dict[str, Path]:
    """Dotted module name -> source file, for every ``.py`` file under ``package``."""
    root = package.parent
    modules: dict[str, Path] = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules


def _targets(name: str, is_package: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The dotted names an import statement of module ``name`` may refer to."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:
        base = name.split(".") if is_package else name.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join([*base, *([node.module] if node.module else [])])
    else:
        target = node.module or ""
    return [target, *(f"{target}.{alias.name}" for alias in node.names)]


def _is_import_module(node: ast.AST) -> bool:
    """Whether a node is a call of ``import_module`` or ``importlib.import_module``."""
    if not isinstance(node, ast.Call) or not node.args:
        return False
    func = node.func
    return (isinstance(func, ast.Name) and func.id == "import_module") or (
        isinstance(func, ast.Attribute) and func.attr == "import_module"
    )


def _dynamic_targets(name: str, is_package: bool, call: ast.Call, modules: set[str]) -> set[str]:
    """The package modules an ``import_module(...)`` call may import.

    A string constant is that module; ``f"{__name__}.{x}"`` in a package's ``__init__`` may
    be any module below the package (every one is an edge: the check cannot know ``x``).

    Raises:
        AssertionError: Any other argument: the check cannot see what it imports.
    """
    arg = call.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        target = arg.value
        while target and target not in modules:
            target = target.rpartition(".")[0]
        return {target} if target else set()
    head = arg.values[:2] if isinstance(arg, ast.JoinedStr) else []
    if (
        is_package
        and len(head) == 2
        and isinstance(head[0], ast.FormattedValue)
        and isinstance(head[0].value, ast.Name)
        and head[0].value.id == "__name__"
        and isinstance(head[1], ast.Constant)
        and str(head[1].value).startswith(".")
    ):
        return {m for m in modules if m.startswith(name + ".")}
    raise AssertionError(
        f"{name}: import_module({ast.unparse(arg)}) imports what the import check cannot "
        "see; use a string constant or f'{__name__}.{...}' in a package's __init__"
    )


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the package modules it imports (a package's ``__init__`` counts as a module).

    ``from . import x`` where ``x`` is a submodule is an edge to the submodule, not to the
    package; ``from .pkg import name`` is an edge to ``pkg``'s ``__init__`` only when that
    file defines or re-exports it. ``import_module`` calls count too
    (:func:`_dynamic_targets`).
    """
    modules = module_files(package)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if _is_import_module(node):
                assert isinstance(node, ast.Call)
                found_dyn = _dynamic_targets(name, is_package, node, set(modules))
                graph[name].update(t for t in found_dyn if t != name)
                continue
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            candidates = _targets(name, is_package, node)
            if isinstance(node, ast.ImportFrom):
                base, *subs = candidates
                found = [s for s in subs if s in modules]
                rest = len(found) < len(subs)
                hits = found + ([base] if rest and base in modules else [])
            else:
                hits = []
                for candidate in candidates:
                    target = candidate
                    while target and target not in modules:
                        target = target.rpartition(".")[0]
                    if target:
                        hits.append(target)
            graph[name].update(h for h in hits if h != name)
    return graph


def cycles(graph: dict[str, set[str]]) -> set[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan), sorted tuples."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[tuple[str, ...]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
                found.add(tuple(sorted(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer_of(module: str, layers: dict[str, int]) -> tuple[str, int]:
    """(the matching prefix, its layer) for a module; KeyError when none matches."""
    prefixes = [p for p in layers if module == p or module.startswith(p + ".")]
    if not prefixes:
        raise KeyError(module)
    best = max(prefixes, key=len)
    return best, layers[best]


def group_of(module: str) -> str:
    """A module's group: its first-level subpackage or top-level module."""
    return ".".join(module.split(".")[:2])


def upward_imports(graph: dict[str, set[str]], layers: dict[str, int]) -> set[tuple[str, str]]:
    """Imports (importer, imported) against the layer order.

    Allowed: into a lower layer, inside the importer's own group, or between two modules of
    the foundation (layer 0). Anything else (a higher layer, or another group of the same
    layer above the foundation) is returned.
    """
    bad: set[tuple[str, str]] = set()
    for module, targets in graph.items():
        _, own = layer_of(module, layers)
        for target in targets:
            _, theirs = layer_of(target, layers)
            if module == "zsb_replay" or group_of(module) == group_of(target):
                continue
            if theirs > own or (theirs == own and own > 0):
                bad.add((module, target))
    return bad


GRAPH = import_graph(PACKAGE)


def test_graph_sees_the_package() -> None:
    assert len(GRAPH) > 40
    assert "zsb_replay.filter.dispatch" in GRAPH["zsb_replay.filter.smoother"]
    assert "zsb_replay.result" in GRAPH["zsb_replay.output.parquet"]  # a TYPE_CHECKING import
    # Batch builds reports: a plain import inside a function (no importlib), so it is seen.
    assert "zsb_replay.report" in GRAPH["zsb_replay.batch.worker"]
    # The lazy fronts' import_module(f"{__name__}.{...}") calls are edges to their package.
    assert "zsb_replay.readers.mcap_reader" in GRAPH["zsb_replay.readers"]
    assert "zsb_replay.batch.runner" in GRAPH["zsb_replay.batch"]


def test_dynamic_imports_are_edges_or_refused(tmp_path: Path) -> None:
    package = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "filter/__init__.py": "",
            "filter/zsb.py": (
                "import importlib\nimportlib.import_module('zsb_replay.readers.base')\n"
            ),
            "readers/__init__.py": (
                "from importlib import import_module\n"
                "def load(m):\n    return import_module(f'{__name__}.{m}')\n"
            ),
            "readers/base.py": "from . import load\n",
            "readers/other.py": "",
        },
    )
    graph = import_graph(package)
    assert graph["zsb_replay.filter.zsb"] == {"zsb_replay.readers.base"}
    assert graph["zsb_replay.readers"] == {"zsb_replay.readers.base", "zsb_replay.readers.other"}
    assert cycles(graph) == {("zsb_replay.readers", "zsb_replay.readers.base")}
    assert upward_imports(graph, LAYERS) == {("zsb_replay.filter.zsb", "zsb_replay.readers.base")}
    (package / "readers" / "other.py").write_text(
        "import importlib\nname = 'x'\nimportlib.import_module(name)\n", encoding="utf-8"
    )
    with pytest.raises(AssertionError, match=r"zsb_replay.readers.other: import_module\(name\)"):
        import_graph(package)


def test_every_module_has_a_layer() -> None:
    missing = []
    for module in GRAPH:
        try:
            layer_of(module, LAYERS)
        except KeyError:
            missing.append(module)
    assert not missing, f"place these modules in LAYERS (and docs/architecture.md): {missing}"


def test_no_import_cycle() -> None:
    found = cycles(GRAPH)
    assert not found, f"import cycles: {sorted(found)}"


def test_layers_only_look_down() -> None:
    bad = upward_imports(GRAPH, LAYERS)
    assert not bad, f"imports against the layer order (importer, imported): {sorted(bad)}"


def test_cli_and_batch_share_their_options_below_both() -> None:
    """The command line imports batch's command; batch takes the shared options from below."""
    assert "zsb_replay.cli_options" in GRAPH["zsb_replay.cli"]
    assert "zsb_replay.cli_options" in GRAPH["zsb_replay.batch.command"]
    assert "zsb_replay.batch.command" in GRAPH["zsb_replay.cli"]
    assert not {m for m in GRAPH if m.startswith("zsb_replay.batch")} & {
        m for m, targets in GRAPH.items() if "zsb_replay.cli" in targets
    }
    assert layer_of("zsb_replay.cli_options", LAYERS)[1] < layer_of("zsb_replay.batch", LAYERS)[1]


def _write_package(root: Path, files: dict[str, str]) -> Path:
    package = root / "zsb_replay"
    for rel, text in files.items():
        path = package / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return package


def test_checks_catch_a_planted_cycle_and_an_upward_import(tmp_path: Path) -> None:
    package = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "errors.py": "",
            "readers/__init__.py": "from .base import Reader\n",
            "readers/base.py": "from ..errors import ZsbError\n",
            "readers/csv_reader.py": "def f():\n    from .mcap_reader import g\n",
            "readers/mcap_reader.py": "from . import csv_reader\n",
            "filter/__init__.py": "",
            "filter/zsb.py": "if True:\n    import zsb_replay.readers.base\n",
            "pipeline.py": "from .filter import zsb\nfrom .readers import Reader\n",
        },
    )
    graph = import_graph(package)
    assert graph["zsb_replay.filter.zsb"] == {"zsb_replay.readers.base"}
    assert graph["zsb_replay.pipeline"] == {"zsb_replay.filter.zsb", "zsb_replay.readers"}
    assert cycles(graph) == {("zsb_replay.readers.csv_reader", "zsb_replay.readers.mcap_reader")}
    assert upward_imports(graph, LAYERS) == {("zsb_replay.filter.zsb", "zsb_replay.readers.base")}
