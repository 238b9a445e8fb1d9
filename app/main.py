"""The application factory: ``create_app(settings)`` builds the FastAPI app; its
lifespan migrates the database, starts the scheduler (and the viser inspector) and stops
them on shutdown."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from app import __version__
from app.api.routes import data, jobs, metrics, system, viewer
from app.jobs.executors import Executor, make_executor
from app.jobs.scheduler import Scheduler
from app.services.cache import JobListCache
from app.settings import Settings, get_settings
from app.storage.engine import make_engine, make_session_factory, migrate

STATIC_DIR = Path(__file__).resolve().parent.parent / "frontend_static"
log = logging.getLogger("reprdice.app")


def plotly_js_path() -> Path:
    import plotly

    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


def create_app(settings: Settings | None = None, executor: Executor | None = None) -> FastAPI:
    settings = settings or get_settings()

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
                  description="Jobs, curves, datasets and rollouts of reprdice.")
    for router in (jobs.router, metrics.router, data.router, system.router, viewer.router):
        app.include_router(router)

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        return FileResponse(plotly_js_path(), media_type="text/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    @app.get("/", include_in_schema=False)
    def index() -> RedirectResponse:
        return RedirectResponse("/ui/index.html")

    app.mount("/ui", StaticFiles(directory=STATIC_DIR, html=True), name="ui")
    return app
