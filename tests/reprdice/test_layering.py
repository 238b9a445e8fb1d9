"""The library's layering: it never depends on the web stack (app/ imports reprdice, never
the reverse), its modules and packages import each other without a cycle, and no algorithm
module outgrows one reading."""

import ast
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import reprdice

WEB_STACK = ("fastapi", "starlette", "sqlalchemy", "alembic", "pydantic_settings", "plotly",
             "viser", "uvicorn", "imageio_ffmpeg", "ray", "psycopg")
# The library never reaches up into the application built on it either.
UPWARD = WEB_STACK + ("app",)
LIBRARY = Path(reprdice.__file__).parent


def test_no_source_file_of_the_library_imports_the_web_stack():
    # Indented (lazy) imports count too: a function-level import is still a dependency.
    pattern = re.compile(rf"^\s*(import|from)\s+({'|'.join(UPWARD)})\b", re.MULTILINE)
    offenders = [str(p) for p in LIBRARY.rglob("*.py") if pattern.search(p.read_text())]
    assert offenders == []


def test_importing_every_library_module_loads_no_web_package():
    modules = sorted(m.name for m in pkgutil.walk_packages([str(LIBRARY)], prefix="reprdice."))
    assert "reprdice.cli" in modules and "reprdice.algos.bc" in modules
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "from reprdice.cli import build_parser\n"
        "build_parser()\n"
        f"loaded = sorted(m for m in sys.modules if m.split('.')[0] in {UPWARD!r})\n"
        "print(','.join(loaded))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""


# ------------------------------------------------------------------ the library's own graph
def _module_name(path: Path) -> str:
    parts = list(path.relative_to(LIBRARY.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """reprdice module -> the reprdice modules it imports, at module level or inside a
    function alike (``from reprdice.x import y`` names ``reprdice.x.y`` when that is a
    module, else ``reprdice.x``)."""
    modules = {_module_name(path): path for path in LIBRARY.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, up level - 1 packages
                    anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                for alias in node.names:
                    targets.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules
                                else base)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle a depth-first search meets (one per back edge), as node lists."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for successor in sorted(graph.get(node, ())):
            if state.get(successor) == 1:
                found.append(path[path.index(successor):] + [successor])
            elif successor not in state:
                visit(successor)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set(), "c": {"a", "b"}}) == []


def test_no_import_cycle_between_library_modules():
    graph = _import_graph()
    assert {"reprdice.evaluation.protocol", "reprdice.experts.build"} <= set(graph)
    assert "reprdice.evaluation.protocol" in graph["reprdice.experts.build"]
    assert _cycles(graph) == []


def test_no_import_cycle_between_library_packages():
    # One floor never reaches back into one that imports it (evaluation and experts, say),
    # even through different modules of each.
    packages: dict[str, set[str]] = {}
    for module, targets in _import_graph().items():
        top = module.split(".")[1] if "." in module else module
        packages.setdefault(top, set()).update(
            t.split(".")[1] for t in targets if "." in t and t.split(".")[1] != top)
    assert "evaluation" in packages["experts"]
    assert _cycles(packages) == []


ALGORITHM_MODULE_LINES = 320


def test_no_algorithm_module_is_longer_than_the_limit():
    lengths = {path.name: len(path.read_text().splitlines())
               for path in (LIBRARY / "algos").glob("*.py")}
    assert "repr_valuedice.py" in lengths
    assert {name: n for name, n in lengths.items() if n > ALGORITHM_MODULE_LINES} == {}


def _imported_modules(path: Path) -> set[str]:
    """Every module a file imports by absolute name, anywhere in it (``from a.b import c``
    counts as a.b and a.b.c)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def test_only_the_command_that_adds_serve_imports_the_cli():
    # The CLI is a front end derived from the option declarations, like the API: nothing
    # else builds on it.
    root = LIBRARY.parent
    importers = sorted(
        str(path.relative_to(root))
        for folder in ("reprdice", "app", "benchmarks", "lab", "scripts")
        for path in (root / folder).rglob("*.py")
        if path != LIBRARY / "cli.py" and "reprdice.cli" in _imported_modules(path))
    assert importers == ["app/cli.py"]
