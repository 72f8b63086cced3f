"""The package's import graph: no cycles, and lower layers never import higher ones.

Built with ``ast`` from the source (module-level and function-level imports alike; imports
under ``if TYPE_CHECKING:`` are annotations only and are left out), so an import hidden in a
function to dodge a cycle counts as what it is.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "dmp_handover"

#: Layer (package or module prefix) -> prefixes it must not import.
FORBIDDEN = {
    "dmp_handover.dmp": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                         "dmp_handover.experiment", "dmp_handover.recordings",
                         "dmp_handover.kinematics", "dmp_handover.perception",
                         "dmp_handover.safety", "dmp_handover.cli", "dmp_handover.bench",
                         "dmp_handover.benchmarks", "dmp_handover.testing"),
    "dmp_handover.recordings": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                                "dmp_handover.cli"),
    "dmp_handover.kinematics": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                                "dmp_handover.experiment", "dmp_handover.cli"),
    "dmp_handover.perception": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                                "dmp_handover.experiment", "dmp_handover.cli"),
    "dmp_handover.safety": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                            "dmp_handover.experiment", "dmp_handover.cli"),
    "dmp_handover.transforms": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                                "dmp_handover.experiment", "dmp_handover.cli"),
    "dmp_handover.experiment": ("rclpy", "dmp_handover.nodes", "dmp_handover.orchestration",
                                "dmp_handover.cli"),
    "dmp_handover.errors": ("dmp_handover.",),
}  # fmt: skip


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, module: str) -> set[str]:
    """Every module ``path`` imports, at any depth of its code."""
    tree = ast.parse(path.read_text(), str(path))
    found: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            found.add(target)
            for alias in node.names:  # from package import module: the module, not the package
                found.add(f"{target}.{alias.name}")
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (names resolved to existing modules)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        edges = set()
        targets = _imports(path, name)
        # ``from package import module`` names the module; the package's __init__ then counts
        # only if something else is imported from it
        submodule_of = {t.rpartition(".")[0] for t in targets if t in modules}
        targets = {t for t in targets
                   if not (t in submodule_of and not _imports_names_from(path, t, modules))}
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name and target != "dmp_handover":
                edges.add(target)
        graph[name] = edges
    return graph


def _imports_names_from(path: Path, package: str, modules: dict[str, Path]) -> bool:
    """Whether ``path`` imports from ``package`` a name that is not one of its modules."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module == package:
            if any(f"{package}.{a.name}" not in modules for a in node.names):
                return True
    return False


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def _path_in(component: list[str], graph: dict[str, set[str]]) -> str:
    """One cycle through the component, as ``a -> b -> a``."""
    start = component[0]
    members = set(component)
    previous = {start: None}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & members):
            if w == start:
                path = [v]
                while previous[path[-1]] is not None:
                    path.append(previous[path[-1]])
                return " -> ".join([*reversed(path), start])
            if w not in previous:
                previous[w] = v
                queue.append(w)
    return " <-> ".join(component)


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "dmp_handover.orchestration.dispatch" in graph  # the walk found the package
    found = [_path_in(component, graph) for component in cycles(graph)]
    assert not found, "import cycle(s): " + "; ".join(found)


def test_the_cycle_finder_finds_a_cycle_hidden_in_a_function():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert _path_in(["a", "b", "c"], graph) == "a -> b -> c -> a"
    source = "def f():\n    from dmp_handover.dmp import model\n"
    tree_path = PACKAGE / "dmp" / "io.py"
    assert "dmp_handover.dmp.model" not in _imports(tree_path, "dmp_handover.dmp.io"), (
        "dmp/io.py imports the model again (a cycle)"
    )
    assert "dmp_handover.dmp.model" in {
        target for node in ast.walk(ast.parse(source)) if isinstance(node, ast.ImportFrom)
        for target in (f"{node.module}.{a.name}" for a in node.names)
    }  # fmt: skip


def test_lower_layers_never_import_higher_ones():
    graph = import_graph()
    raw = {name: _imports(PACKAGE.parent / (name.replace(".", "/") + ".py"), name)
           if (PACKAGE.parent / (name.replace(".", "/") + ".py")).exists()
           else _imports(PACKAGE.parent / name.replace(".", "/") / "__init__.py", name)
           for name in graph}  # fmt: skip
    problems = []
    for name, targets in raw.items():
        for layer, forbidden in FORBIDDEN.items():
            if name != layer and not name.startswith(layer + "."):
                continue
            for target in sorted(targets):
                if any(target == f.rstrip(".") or target.startswith(f.rstrip(".") + ".")
                       or (f.endswith(".") and target.startswith(f)) for f in forbidden):
                    problems.append(f"{name} imports {target}")
    assert not problems, "layering broken: " + "; ".join(problems)


def test_nodes_are_imported_by_no_library_layer():
    graph = import_graph()
    library = ("dmp_handover.dmp", "dmp_handover.kinematics", "dmp_handover.perception",
               "dmp_handover.recordings", "dmp_handover.experiment", "dmp_handover.safety",
               "dmp_handover.transforms")  # fmt: skip
    problems = [f"{name} imports {target}" for name, targets in graph.items()
                if name.startswith(library) for target in targets
                if target.startswith("dmp_handover.nodes")]  # fmt: skip
    assert not problems, "a library layer imports a node: " + "; ".join(problems)
