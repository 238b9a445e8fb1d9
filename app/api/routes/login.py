"""The browser's login: a token exchanged for an HttpOnly, SameSite=Strict cookie, the
user it stands for, and logging out. Scripts skip this and send the token as
``Authorization: Bearer``."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response

from app.api.deps import PrincipalDep
from app.api.guards import set_session_cookie
from app.api.schemas import BAD_BODY, ErrorOut, SessionLogin, SessionOut
from app.services.auth import SESSION_COOKIE

router = APIRouter(prefix="/api/session", tags=["session"])


@router.post("", response_model=SessionOut,
             responses={**BAD_BODY,
                        401: {"model": ErrorOut, "description": "not a token of this server"}})
def log_in(body: SessionLogin, request: Request, response: Response) -> SessionOut:
    """Set the login cookie from a token; the browser then sends it with every request."""
    registry = request.app.state.tokens
    principal = registry.lookup(body.token)
    if principal is None:
        raise HTTPException(401, "not a token of this server",
                            headers={"WWW-Authenticate": "Bearer"})
    if registry.enabled:
        set_session_cookie(response, body.token, secure=request.url.scheme == "https")
    return SessionOut(user=principal.name, can_write=principal.can_write, auth=registry.enabled)


@router.get("", response_model=SessionOut)
def who_am_i(request: Request, principal: PrincipalDep) -> SessionOut:
    return SessionOut(user=principal.name, can_write=principal.can_write,
                      auth=request.app.state.tokens.enabled)


@router.delete("", response_model=SessionOut)
def log_out(request: Request, response: Response, principal: PrincipalDep) -> SessionOut:
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return SessionOut(user=principal.name, can_write=principal.can_write,
                      auth=request.app.state.tokens.enabled)
