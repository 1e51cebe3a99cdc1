"""The package's import graph, read from the sources with ``ast`` (imports inside functions
included): a DAG in which no layer imports a higher one, and no underscore name crosses a module."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "hoist_ocp"
#: The pipeline's layers, lowest first; a module may import its own layer and the ones below.
LAYERS = (
    ("hoist_ocp.outputs", "hoist_ocp.params", "hoist_ocp.profiles", "hoist_ocp.excitation", "hoist_ocp.scenarios", "hoist_ocp.parallel"),
    ("hoist_ocp.model",),
    ("hoist_ocp.simulation",),
    ("hoist_ocp.planning",),
    ("hoist_ocp.export",),
    ("hoist_ocp.cli", "hoist_ocp.sweeps", "hoist_ocp.plots", "hoist_ocp.reproduce", "hoist_ocp.analysis"),
)


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> int:
    if module == "hoist_ocp":
        return len(LAYERS)  # the package's own __init__: the public API, above everything
    for k, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    raise AssertionError(f"{module} belongs to no layer: add it to LAYERS")


def imports():
    """(importer, imported module, imported names) for every import of the package in its sources."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[:len(package.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                elif node.module and node.module.startswith("hoist_ocp"):
                    target = node.module
                else:
                    continue
                names = [a.name for a in node.names]
                # "from . import sub" imports the module sub
                subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in modules]
                yield name, target, [n for n in names if f"{target}.{n}" not in modules]
                for sub in subs:
                    yield name, sub, []
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("hoist_ocp"):
                        yield name, alias.name, []


EDGES = list(imports())


def test_the_layers_cover_every_module():
    for path in PACKAGE.rglob("*.py"):
        layer(module_name(path))


@pytest.mark.parametrize("importer,target,names", EDGES, ids=[f"{a}->{b}" for a, b, _ in EDGES])
def test_no_import_goes_up_a_layer_or_takes_a_private_name(importer, target, names):
    if importer.startswith(target + "."):
        return  # a module of a package importing that package's __init__ re-exports is not layering
    assert layer(target) <= layer(importer), f"{importer} (layer {layer(importer)}) imports {target} (layer {layer(target)})"
    private = [n for n in names if n.startswith("_") and not n.startswith("__")]
    assert not private, f"{importer} imports private names {private} from {target}"


def test_the_import_graph_is_acyclic():
    graph = {}
    for importer, target, _ in EDGES:
        if not importer.startswith(target + "."):
            graph.setdefault(importer, set()).add(target)
    state = {}

    def visit(node, trail):
        if state.get(node) == "done":
            return
        assert state.get(node) != "open", f"import cycle: {' -> '.join(trail + [node])}"
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, trail + [node])
        state[node] = "done"

    for node in sorted(graph):
        visit(node, [])


def test_the_checks_can_fail():
    """The layer rule itself: an upward import is caught."""
    assert layer("hoist_ocp.simulation.core") < layer("hoist_ocp.planning.ocp")
    with pytest.raises(AssertionError):
        test_no_import_goes_up_a_layer_or_takes_a_private_name("hoist_ocp.simulation.core", "hoist_ocp.planning.ocp", [])
    with pytest.raises(AssertionError):
        test_no_import_goes_up_a_layer_or_takes_a_private_name("hoist_ocp.cli", "hoist_ocp.params", ["_coerce"])
