"""The house (docs/architecture.md): the layers import only downwards, no module imports itself
back through others, and no file outgrows one job."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: package → its folder; morphgym is envs/ (pyproject.toml's package-dir)
PACKAGES = {"morphgym": ROOT / "envs", "prism": ROOT / "prism", "optimize": ROOT / "optimize"}


def _modules() -> dict[str, Path]:
    modules = {}
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((package, *parts))] = path
    return modules


MODULES = _modules()


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """The modules ``path`` imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``);
    with ``top_level_only``, those imported when the module loads (not inside a function, nor
    under ``TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text())
    nodes: list[ast.AST] = list(ast.walk(tree))
    if top_level_only:
        nodes = []
        for node in tree.body:
            is_type_checking = isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(
                node.test
            )
            if not is_type_checking and not isinstance(node, ast.FunctionDef | ast.ClassDef):
                nodes.extend(ast.walk(node))
    names = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def _prefixed(names: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(n for n in names if any(n == p or n.startswith(p + ".") for p in prefixes))


#: what each layer must never import, anywhere in its code
FORBIDDEN = {
    "morphgym": ("torch", "prism", "optimize"),
    "prism": ("mujoco", "morphgym", "optimize"),
    "optimize": ("optimize.app", "optimize.experiments"),  # the library, below the application
    "optimize.app": ("optimize.experiments",),
    "optimize.experiments": (),  # the top: the experiments may use everything below
}


def _layer(module: str) -> str:
    for layer in sorted(FORBIDDEN, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    raise AssertionError(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down_the_layers(module):
    """No module imports a layer above its own (morphgym ↛ torch, prism ↛ mujoco, the search
    library ↛ the application, the application ↛ the experiments)."""
    names = _imports(MODULES[module], top_level_only=False)
    assert _prefixed(names, FORBIDDEN[_layer(module)]) == []


def test_no_import_cycles():
    """No module imports itself back through the others when it loads."""
    graph = {
        m: {n for n in _imports(p, top_level_only=True) if n in MODULES and n != m}
        for m, p in MODULES.items()
    }
    # a package's __init__ re-exporting its submodules is no cycle: a submodule imports from
    # the package's siblings, never from the package itself, which the graph checks below
    done: set[str] = set()

    def visit(module: str, path: tuple[str, ...]) -> None:
        if module in path:
            cycle = (*path[path.index(module) :], module)
            raise AssertionError(" -> ".join(cycle))
        if module in done:
            return
        for name in sorted(graph[module]):
            if not module.startswith(name + "."):  # a submodule loading its own package
                visit(name, (*path, module))
        done.add(module)

    for module in sorted(graph):
        visit(module, ())


@pytest.mark.parametrize(
    "path",
    sorted(p for folder in [*PACKAGES.values(), ROOT / "examples"] for p in folder.rglob("*.py")),
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_no_file_outgrows_one_job(path):
    """No source file is longer than 600 lines."""
    assert len(path.read_text().splitlines()) <= 600
