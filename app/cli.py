"""The ``reprdice`` command as installed: the library's CLI plus the dashboard's ``serve``.

The library (``reprdice.cli``) knows nothing of the web stack; this module adds ``serve``
through :class:`reprdice.cli.CommandExtension` and imports the server only when ``serve``
runs, so every other command works without the ``app`` extra installed.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from reprdice import cli as library_cli


def add_serve_parser(commands: Any) -> None:
    serve = commands.add_parser(
        "serve", help="start the dashboard (needs the 'app' extra)",
        description="Serve the dashboard and job queue. Options left out come from "
                    "REPRDICE_* environment variables, then the defaults.")
    serve.add_argument("--host", default=None, help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    serve.add_argument("--db", default=None, dest="database_url", metavar="URL",
                       help="SQLAlchemy database URL (default sqlite:///RUNS_DIR/reprdice.db)")
    serve.add_argument("--runs-dir", type=Path, default=None,
                       help="where datasets, jobs and the database live (default ./runs)")
    serve.add_argument("--data-root", action="append", type=Path, default=None,
                       dest="data_roots", metavar="DIR",
                       help="a directory job configs may read datasets, representations and "
                            "policies from, besides the runs dir (repeatable)")
    serve.add_argument("--workers", type=int, default=None, help="jobs running at once (default 1)")
    serve.add_argument("--viewer-port", type=int, default=None,
                       help="port of the viser inspector (default 8081)")
    serve.add_argument("--token-file", type=Path, default=None, metavar="FILE",
                       help="users' tokens, one NAME:TOKEN (or NAME:TOKEN:read) a line; "
                            "default: REPRDICE_TOKENS, else a token made at start-up")
    serve.add_argument("--no-auth", action="store_const", const=False, default=None,
                       dest="auth", help="serve without tokens (refused beyond loopback)")
    serve.add_argument("--allowed-host", action="append", default=None, dest="allowed_hosts",
                       metavar="NAME", help="a Host name to answer to besides the bound "
                                            "address and localhost, e.g. the machine's DNS "
                                            "name or a proxy's (repeatable)")
    serve.add_argument("--executor", choices=("local", "ray"), default=None,
                       help="run jobs as local processes (default) or on a Ray cluster "
                            "(needs the 'cluster' extra)")
    serve.add_argument("--ray-address", default=None, metavar="ADDRESS",
                       help="Ray cluster to join: its head's HOST:PORT, or auto (default: "
                            "start Ray on this machine); needs a PostgreSQL --db")


def run_serve(args: argparse.Namespace) -> None:
    try:
        import uvicorn

        from pydantic import ValidationError

        from app.jobs.executors import make_executor
        from app.main import create_app
        from app.settings import Settings
    except ImportError as error:
        raise ValueError(f"the dashboard needs the app extra (pip install 'reprdice[app]'): "
                         f"{error}") from None
    given = {"host": args.host, "port": args.port, "database_url": args.database_url,
             "runs_dir": args.runs_dir, "workers": args.workers,
             "viewer_port": args.viewer_port, "executor": args.executor,
             "ray_address": args.ray_address, "data_roots": args.data_roots,
             "token_file": args.token_file, "auth": args.auth,
             "allowed_hosts": args.allowed_hosts}
    try:
        settings = Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as error:
        raise ValueError(settings_error(error)) from None
    if problem := settings.serving_problem():
        raise ValueError(problem)
    try:
        executor = make_executor(settings)
    except RuntimeError as error:  # the chosen executor's package is not installed
        raise ValueError(str(error)) from None
    # The library's own default paths (shipped datasets) follow the server's runs dir.
    os.environ["REPRDICE_RUNS_DIR"] = str(settings.runs_dir.resolve())
    app = create_app(settings, executor)  # a ValueError for a bad token file: one line
    print(start_up_line(settings, app.state.tokens, executor.name), flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning",
                access_log=False)


def start_up_line(settings: Any, tokens: Any, executor_name: str) -> str:
    """Where the dashboard is and how to get in: with a token made for this run, the
    address carries it (opening it logs the browser in), as Jupyter's does."""
    host = f"[{settings.host}]" if ":" in settings.host else settings.host
    address = f"http://{host}:{settings.port}/"
    if tokens.generated:
        how = f"open {address}?token={tokens.generated}"
    elif tokens.enabled:
        how = f"open {address} and log in with your token"
    else:
        how = f"open {address} (no tokens: --no-auth)"
    return (f"reprdice dashboard: {how} (runs in {settings.runs_dir}, jobs on "
            f"{executor_name})")


def settings_error(error: Any) -> str:
    """One line from a pydantic ValidationError of the server's settings."""
    parts = []
    for item in error.errors():
        message = str(item["msg"]).removeprefix("Value error, ")
        field = ".".join(str(part) for part in item["loc"])
        parts.append(f"{field}: {message}" if field else message)
    return "; ".join(parts)


SERVE = library_cli.CommandExtension("serve", add_serve_parser, run_serve)


def main(argv: list[str] | None = None) -> int:
    return library_cli.main(argv, extensions=[SERVE])


if __name__ == "__main__":
    sys.exit(main())
