"""The package's modules import one another without a circle: its import
graph, read from the source files with ``ast`` (imports inside functions
included, since a lazy import only hides a circle; those under ``if
TYPE_CHECKING:`` left out, since they never run), has no cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import lfid

ROOT = Path(lfid.__file__).parent


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(tree: ast.AST) -> set:
    skipped = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(child) for stmt in node.body for child in ast.walk(stmt))
    return skipped


def import_graph(root: Path = ROOT) -> dict:
    """{module: {lfid modules it imports}} of every .py file under ``root``."""
    files = {module_name(p, root): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text())
        skipped = _type_checking_only(tree)
        targets = set()
        for node in ast.walk(tree):
            if id(node) in skipped:
                continue
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:  # `from lfid.sim import protocol` names a module
                    sub = f"{node.module}.{alias.name}"
                    targets.add(sub if sub in files else node.module)
        graph[name] = {t for t in targets if t in files and t != name}
    return graph


def find_cycle(graph: dict):
    """One cycle as a list of modules (first == last), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 30 and "lfid.experiment" in str(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_a_lazy_circle_and_skips_type_checking(tmp_path):
    """The checker itself, on a package with a lazy circle a -> b -> a."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("import pkg.b\n")
    (package / "b.py").write_text("def f():\n    from pkg.a import x\n")
    (package / "c.py").write_text("from typing import TYPE_CHECKING\n"
                                  "if TYPE_CHECKING:\n    import pkg.a\n")
    graph = import_graph(package)
    assert graph["pkg.c"] == set()
    assert find_cycle(graph) == ["pkg.a", "pkg.b", "pkg.a"]
    (package / "b.py").write_text("")
    assert find_cycle(import_graph(package)) is None


# lfid's layers, lowest first: a module may import its own layer's and those
# below, never one above (imports inside functions count: a lazy import only
# hides the dependency). A module's layer is that of its longest prefix here.
LAYERS = (
    ("core", ("lfid", "lfid.errors", "lfid.files", "lfid.paths", "lfid.version", "lfid.validate",
              "lfid.plugins", "lfid.progress", "lfid.stopping", "lfid.locks", "lfid.overlap", "lfid.checkpoints",
              "lfid.hub", "lfid.metrics", "lfid.train_config")),
    ("phyre facts", ("lfid.phyre_b", "lfid.tasks", "lfid.published", "lfid.results_file")),
    ("simulator", ("lfid.sim",)),
    ("data", ("lfid.data", "lfid.degrade")),
    ("models", ("lfid.models",)),
    ("train and evaluate", ("lfid.runs", "lfid.recipes", "lfid.train", "lfid.train_job", "lfid.evaluate",
                            "lfid.online", "lfid.scorers", "lfid.scoring", "lfid.report.figures",
                            "lfid.report.heatmap")),
    ("experiment", ("lfid.experiment",)),
    ("report", ("lfid.report", "lfid.statistics")),
    ("front", ("lfid.export", "lfid.demo", "lfid.cli")),
)
MAX_LINES = 700


def layer_of(module: str):
    """(index, name) of the module's layer, or None where no prefix claims it."""
    best = None
    for index, (name, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and \
                    (best is None or len(prefix) > best[2]):
                best = (index, name, len(prefix))
    return None if best is None else best[:2]


def upward_imports(graph: dict) -> list:
    """'a (layer) -> b (layer)' for every import of a higher layer."""
    found = []
    for module in sorted(graph):
        for target in sorted(graph[module]):
            low, high = layer_of(module), layer_of(target)
            if high[0] > low[0]:
                found.append(f"{module} ({low[1]}) -> {target} ({high[1]})")
    return found


def test_every_module_has_a_layer_and_imports_none_above_it():
    graph = import_graph()
    assert [m for m in graph if layer_of(m) is None] == []
    assert upward_imports(graph) == []
    # The check sees imports inside functions: one placed there is still found.
    graph["lfid.data.build"] = graph["lfid.data.build"] | {"lfid.evaluate"}
    assert upward_imports(graph) == ["lfid.data.build (data) -> lfid.evaluate (train and evaluate)"]


def test_no_module_is_over_700_lines():
    long = {module_name(p): len(p.read_text().splitlines()) for p in ROOT.rglob("*.py")}
    assert {m: n for m, n in long.items() if n > MAX_LINES} == {}
