"""The viser inspector: which rollout it shows, a standalone HTML export of it, and the
inspector itself, proxied.

viser listens on a loopback port only and knows nothing of tokens; the browser reaches it
through ``/viewer/`` here (its page over HTTP, its websocket at ``/viewer``; a run's at
``/viewer/jobs/<id>/``, whose websocket tells the inspector which run that browser's own
view shows), behind the same login as every other page. Proxying, rather than opening
viser's port and gating its websocket, keeps one origin: the login cookie (SameSite=Strict)
reaches the inspector unchanged, the Host and Origin checks cover it, and only the app's
port needs to be reachable (or forwarded).
"""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Path, Request, WebSocket
from fastapi.websockets import WebSocketDisconnect
from fastapi.responses import RedirectResponse, Response

from app.api.deps import SessionDep, ViewerDep, get_principal, principal_of
from app.api.schemas import BAD_BODY, NO_NUL, ErrorOut, ViewerLoad, ViewerOut
from app.services import jobs
from app.services.auth import SESSION_COOKIE

router = APIRouter(prefix="/api/viewer", tags=["viewer"])
proxy = APIRouter(tags=["viewer"], include_in_schema=False)

NOT_RUNNING = "the inspector is not running (REPRDICE_VIEWER_ENABLED=0)"
# viser's own limit on one websocket message (a scene can be large).
MAX_MESSAGE_BYTES = 50 * 1024 * 1024
EPISODE = r"^episode_[0-9]{1,6}$"


@router.get("", response_model=ViewerOut)
def viewer_state(viewer: ViewerDep) -> ViewerOut:
    if viewer is None:
        return ViewerOut(port=None, loaded=None)
    return ViewerOut(**viewer.state())


@router.post("/load", response_model=ViewerOut,
             responses={**BAD_BODY,
                        404: {"model": ErrorOut, "description": "no such job or rollout"},
                        409: {"model": ErrorOut, "description": "the inspector is switched "
                                                                "off on this server"}})
def load_rollout(body: ViewerLoad, session: SessionDep, viewer: ViewerDep) -> ViewerOut:
    """Where to open the inspector on a job's rollout (``url``, for an iframe) and its
    size. Nothing is loaded for anyone else: each page that opens the URL gets its own
    view, with its own playback and camera."""
    if viewer is None:  # the server's configuration, not a failure: no 5xx
        raise HTTPException(409, NOT_RUNNING)
    try:
        job = jobs.get_job(session, body.job_id)
        return ViewerOut(**viewer.describe(job, session, body.rollout))
    except (jobs.NotFound, FileNotFoundError) as error:
        raise HTTPException(404, str(error)) from None


@proxy.get("/viewer")
@proxy.get("/viewer/jobs/{job_id}")
@proxy.get("/viewer/jobs/{job_id}/{episode}")
def viewer_page_slash(request: Request) -> RedirectResponse:
    # viser's client opens its websocket at its page's URL less the slash (and less the
    # query), so a page's run lives in its path: /viewer/jobs/7/ talks on /viewer/jobs/7.
    return RedirectResponse(request.url.path + "/", status_code=308)


@proxy.get("/viewer/{path:path}", dependencies=[Depends(get_principal)])
async def viewer_page(path: Annotated[str, Path(max_length=1000, pattern=NO_NUL)],
                      viewer: ViewerDep) -> Response:
    """viser's client (one HTML file with everything in it), from its loopback port, for
    every page under /viewer/ (a run's page is the same client on another websocket)."""
    if viewer is None:
        raise HTTPException(503, NOT_RUNNING)
    import httpx

    async with httpx.AsyncClient(timeout=30) as client:
        upstream = await client.get(f"http://127.0.0.1:{viewer.port}/{path.rsplit('/', 1)[-1]}")
    return Response(upstream.content, status_code=upstream.status_code,
                    media_type=upstream.headers.get("content-type", "application/octet-stream"),
                    headers={"Cache-Control": "no-store"})


@proxy.websocket("/viewer")
async def viewer_socket(websocket: WebSocket) -> None:
    """The inspector without a run: a view that says to open one."""
    await _relay(websocket, None, None)


@proxy.websocket("/viewer/jobs/{job_id}")
async def job_viewer_socket(websocket: WebSocket, job_id: int) -> None:
    """A view of one job's rollouts, its own for this page."""
    await _relay(websocket, job_id, None)


@proxy.websocket("/viewer/jobs/{job_id}/{episode}")
async def episode_viewer_socket(websocket: WebSocket, job_id: int,
                                episode: Annotated[str, Path(max_length=200,
                                                             pattern=EPISODE)]) -> None:
    """A view of one job's rollouts that starts on ``episode`` (e.g. episode_2)."""
    await _relay(websocket, job_id, episode)


async def _relay(websocket: WebSocket, job_id: int | None, episode: str | None) -> None:
    """Relay the browser's websocket both ways to viser's, on a path that tells the
    inspector which run this client's view shows."""
    authorization = websocket.headers.get("authorization", "")
    bearer = authorization[7:] if authorization.lower().startswith("bearer ") else None
    try:
        principal_of(websocket.app.state.tokens, bearer, websocket.cookies.get(SESSION_COOKIE))
    except HTTPException:
        await websocket.close(code=1008, reason="log in first")
        return
    viewer = websocket.app.state.viewer
    if viewer is None:
        await websocket.close(code=1011, reason=NOT_RUNNING)
        return
    path = await asyncio.to_thread(viewer.open_view, websocket.app.state.sessions,
                                   job_id, episode)
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    offered = websocket.scope.get("subprotocols") or None
    async with connect(f"ws://127.0.0.1:{viewer.port}{path}", subprotocols=offered,
                       max_size=MAX_MESSAGE_BYTES, compression=None,
                       open_timeout=10) as upstream:
        await websocket.accept(subprotocol=upstream.subprotocol)

        async def to_browser() -> None:
            async for message in upstream:
                if isinstance(message, bytes):
                    await websocket.send_bytes(message)
                else:
                    await websocket.send_text(message)

        async def to_viser() -> None:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
                if message.get("bytes") is not None:
                    await upstream.send(message["bytes"])
                elif message.get("text") is not None:
                    await upstream.send(message["text"])

        relays = [asyncio.create_task(to_browser()), asyncio.create_task(to_viser())]
        try:
            done, pending = await asyncio.wait(relays, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in relays:
                task.cancel()
        for task in done:
            # Either side hanging up ends the relay; only other failures are errors.
            if (error := task.exception()) is not None and \
                    not isinstance(error, (ConnectionClosed, WebSocketDisconnect)):
                raise error
    try:
        await websocket.close()
    except (RuntimeError, WebSocketDisconnect):  # the browser closed it first
        pass
