"""The app's packages import downwards only: storage and viewer at the bottom, the job
system on them, the services on those, the API on top; routes reach the database only
through the services."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import app

APP = Path(app.__file__).resolve().parent

# A package may import, of the app, only itself and what is listed.
ALLOWED = {
    "app.storage": ("app.storage",),
    "app.viewer": ("app.viewer",),
    "app.jobs": ("app.jobs", "app.storage", "app.viewer", "app.settings"),
    "app.services": ("app.services", "app.jobs", "app.storage", "app.viewer", "app.settings"),
    "app.api": ("app.api", "app.services", "app.jobs", "app.storage", "app.settings",
                "app.__init__"),
}


def _module_name(path: Path) -> str:
    return ".".join(("app", *path.relative_to(APP).with_suffix("").parts))


def _is_module(name: str) -> bool:
    relative = Path(*name.split(".")[1:])
    return (APP / relative).with_suffix(".py").is_file() or (APP / relative).is_dir()


def imported_modules(path: Path) -> set[str]:
    """Every module a source file imports, lazily (inside a function) or not; for
    ``from app import x`` the submodule ``app.x`` when there is one, else ``app.__init__``."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                candidate = f"{node.module}.{alias.name}"
                if node.module.split(".")[0] == "app" and _is_module(candidate):
                    found.add(candidate)
                else:
                    found.add(node.module if node.module != "app" else "app.__init__")
    return found


def _within(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def test_each_package_imports_only_the_layers_below_it():
    offenders = []
    for package, allowed in ALLOWED.items():
        root = APP / package.split(".")[1]
        assert root.is_dir(), package
        for path in sorted(root.rglob("*.py")):
            for module in imported_modules(path):
                if _within(module, ("app",)) and not _within(module, allowed):
                    offenders.append(f"{_module_name(path)} imports {module}")
    assert offenders == []


def test_routes_reach_the_database_only_through_the_services():
    offenders = [f"{_module_name(path)} imports {module}"
                 for path in sorted((APP / "api" / "routes").glob("*.py"))
                 for module in imported_modules(path)
                 if _within(module, ("sqlalchemy", "app.storage"))]
    assert offenders == []


def test_the_import_scan_sees_lazy_and_package_imports(tmp_path):
    # The checks above are only as good as the scan: it must see an import inside a
    # function and resolve ``from app import jobs`` to the package it names.
    source = tmp_path / "sample.py"
    source.write_text("from app import jobs, __version__\n\ndef f():\n"
                      "    from app.storage.models import Job\n    import sqlalchemy\n")
    assert imported_modules(source) == {"app.jobs", "app.__init__", "app.storage.models",
                                        "sqlalchemy"}


def test_the_scheduler_launches_the_worker_module():
    from app.jobs.scheduler import WORKER_MODULE

    spec = importlib.util.find_spec(WORKER_MODULE)
    assert spec is not None and spec.origin == str(APP / "jobs" / "worker.py")
