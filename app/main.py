"""The application factory: ``create_app(settings)`` builds the FastAPI app; its
lifespan migrates the database, starts the scheduler (and the viser inspector) and stops
them on shutdown.

Every request passes the Host and Origin checks (:mod:`app.api.guards`); every API route,
the inspector and the dashboard's pages need a token (:mod:`app.api.deps`), except the
login itself.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api.deps import get_principal
from app.api.guards import PageLogin, RequestGuard
from app.api.routes import data, jobs, login, metrics, runs, sweeps, system, viewer
from app.api.schemas import ErrorOut
from app.jobs.executors import Executor, make_executor
from app.jobs.scheduler import Scheduler
from app.services.auth import TokenRegistry
from app.services.cache import JobListCache
from app.services.submissions import SubmissionRateLimit, TooMany
from app.settings import Settings, get_settings
from app.storage.engine import make_engine, make_session_factory, migrate

STATIC_DIR = Path(__file__).resolve().parent.parent / "frontend_static"
log = logging.getLogger("reprdice.app")

# What any API route may answer besides its own codes.
COMMON_RESPONSES: dict[int | str, dict] = {
    401: {"model": ErrorOut, "description": "no token, or not one of this server's"},
    403: {"model": ErrorOut, "description": "a Host this server does not answer to, a "
                                            "cross-site request, or a read-only token"},
    413: {"model": ErrorOut, "description": "the request body is over max_body_bytes"},
}


def plotly_js_path() -> Path:
    import plotly

    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


def limited_openapi(app: FastAPI, settings: Settings):
    """``app.openapi`` with this server's own limits on names and tags (the schemas hold
    only their ceilings), so /openapi.json says what this server accepts."""
    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version,
                                 description=app.description, routes=app.routes)
            bodies = schema["components"]["schemas"]
            for name in ("JobCreate", "TagsUpdate"):
                tags = bodies[name]["properties"]["tags"]
                tags["maxItems"] = settings.max_tags
                tags["items"]["maxLength"] = settings.max_tag_length
            bodies["JobCreate"]["properties"]["name"]["maxLength"] = settings.max_name_length
            app.openapi_schema = schema
        return app.openapi_schema
    return openapi


def create_app(settings: Settings | None = None, executor: Executor | None = None) -> FastAPI:
    """The app for ``settings``; ``app.state.tokens.generated`` is the token made for this
    run when none was configured (the CLI prints it)."""
    settings = settings or get_settings()
    if problem := settings.serving_problem():
        raise ValueError(problem)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings.runs_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.resolved_database_url)
        migrate(engine)
        app.state.settings = settings
        app.state.engine = engine
        app.state.sessions = make_session_factory(engine)
        app.state.job_list_cache = JobListCache(app.state.sessions)
        app.state.scheduler = Scheduler(settings, app.state.sessions,
                                        executor or make_executor(settings))
        app.state.scheduler.start()
        app.state.viewer = None
        if settings.viewer_enabled:
            from app.services.viewer import start_viewer
            app.state.viewer = start_viewer(settings)
        try:
            yield
        finally:
            if app.state.viewer is not None:
                app.state.viewer.stop()
            app.state.scheduler.stop()
            engine.dispose()

    app = FastAPI(title="reprdice", version=__version__, lifespan=lifespan,
                  max_body_size=settings.max_body_bytes,
                  description="Jobs, curves, datasets and rollouts of reprdice. Every call "
                              "needs a token: `Authorization: Bearer TOKEN`, or the cookie "
                              "`POST /api/session` sets.")
    app.openapi = limited_openapi(app, settings)
    app.state.tokens = TokenRegistry.from_settings(settings)
    app.state.submission_rate = SubmissionRateLimit(settings.submission_rate_limit)
    authenticated = [Depends(get_principal)]
    # runs.router before jobs.router: /api/jobs/search before /api/jobs/{job_id}.
    for router in (runs.router, jobs.router, sweeps.router, metrics.router, data.router,
                   system.router, viewer.router):
        app.include_router(router, dependencies=authenticated, responses=COMMON_RESPONSES)
    app.include_router(login.router, responses=COMMON_RESPONSES)
    app.include_router(viewer.proxy)

    @app.exception_handler(TooMany)
    async def too_many(_request: Request, error: TooMany) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=429,
                            headers={"Retry-After": str(error.retry_after_s)})

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        return FileResponse(plotly_js_path(), media_type="text/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    @app.get("/", include_in_schema=False)
    def index() -> RedirectResponse:
        return RedirectResponse("/ui/index.html")

    app.mount("/ui", StaticFiles(directory=STATIC_DIR, html=True), name="ui")
    # Added last, so run first: the Host and Origin checks before anything else.
    app.add_middleware(PageLogin, registry=app.state.tokens)
    app.add_middleware(RequestGuard, settings=settings)
    return app
