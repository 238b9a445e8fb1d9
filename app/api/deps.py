"""Dependencies the routes declare: settings, a database session, the scheduler, the
engine (for the metric store) and the viewer — all taken from the running app's state,
so tests override them by building the app with their own settings."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.jobs.scheduler import Scheduler
from app.services.cache import JobListCache
from app.services.viewer import ViewerService
from app.settings import Settings
from app.storage.engine import session_scope


def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(request: Request) -> Iterator[Session]:
    with session_scope(request.app.state.sessions) as session:
        yield session


def get_engine(request: Request) -> Engine:
    return request.app.state.engine


def get_scheduler(request: Request) -> Scheduler:
    return request.app.state.scheduler


def get_job_list_cache(request: Request) -> JobListCache:
    return request.app.state.job_list_cache


def get_viewer(request: Request) -> ViewerService | None:
    """The inspector, None when it is switched off (REPRDICE_VIEWER_ENABLED=0)."""
    return request.app.state.viewer


SettingsDep = Annotated[Settings, Depends(get_app_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
EngineDep = Annotated[Engine, Depends(get_engine)]
SchedulerDep = Annotated[Scheduler, Depends(get_scheduler)]
JobListCacheDep = Annotated[JobListCache, Depends(get_job_list_cache)]
ViewerDep = Annotated[ViewerService | None, Depends(get_viewer)]
