"""The library never depends on the web stack: app/ imports reprdice, never the reverse."""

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
