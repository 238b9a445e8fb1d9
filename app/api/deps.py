"""Dependencies the routes declare: the user a request acts as (its token, from the
``Authorization: Bearer`` header or the login cookie), settings, a database session, the
scheduler, the engine (for the metric store) and the viewer — all taken from the running
app's state, so tests override them by building the app with their own settings."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from app.jobs.scheduler import Scheduler
from app.services.auth import SESSION_COOKIE, Principal, TokenRegistry
from app.services.cache import JobListCache
from app.services.viewer import ViewerService
from app.settings import Settings
from app.storage.engine import session_scope


bearer_token = HTTPBearer(
    auto_error=False, scheme_name="token",
    description="a token of the server's (REPRDICE_TOKENS, or the one printed at start-up)")
session_cookie = APIKeyCookie(
    name=SESSION_COOKIE, auto_error=False, scheme_name="session",
    description="the cookie POST /api/session sets from a token (the browser's login)")


def principal_of(registry: TokenRegistry, bearer: str | None,
                 cookie: str | None) -> Principal:
    """The user of a request's credentials (the header's token before the cookie's); 401
    without a known one."""
    principal = registry.lookup(bearer or cookie)
    if principal is None:
        raise HTTPException(401, "a token is required: send Authorization: Bearer TOKEN, or "
                                 "log in at /ui/login.html",
                            headers={"WWW-Authenticate": "Bearer"})
    return principal


def get_principal(request: Request,
                  bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_token)],
                  cookie: Annotated[str | None, Depends(session_cookie)]) -> Principal:
    return principal_of(request.app.state.tokens, bearer.credentials if bearer else None,
                        cookie)


def require_write(principal: Annotated[Principal, Depends(get_principal)]) -> Principal:
    if not principal.can_write:
        raise HTTPException(403, f"{principal.name}'s token is read-only")
    return principal


def submission_client(request: Request, principal: Principal) -> str:
    """Whom the submission rate limit counts: the user, or without tokens (loopback, auth
    off) the client's address."""
    if request.app.state.tokens.enabled:
        return principal.name
    return request.client.host if request.client else "unknown"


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


PrincipalDep = Annotated[Principal, Depends(get_principal)]
WriterDep = Annotated[Principal, Depends(require_write)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
EngineDep = Annotated[Engine, Depends(get_engine)]
SchedulerDep = Annotated[Scheduler, Depends(get_scheduler)]
JobListCacheDep = Annotated[JobListCache, Depends(get_job_list_cache)]
ViewerDep = Annotated[ViewerService | None, Depends(get_viewer)]
