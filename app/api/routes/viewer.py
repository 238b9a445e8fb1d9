"""The viser inspector: which rollout it shows, and a standalone HTML export of it."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.api.deps import SessionDep, ViewerDep
from app.api.schemas import ViewerLoad, ViewerOut
from app.services import jobs

router = APIRouter(prefix="/api/viewer", tags=["viewer"])


@router.get("", response_model=ViewerOut)
def viewer_state(viewer: ViewerDep) -> ViewerOut:
    if viewer is None:
        return ViewerOut(port=None, loaded=None)
    return ViewerOut(**viewer.state())


@router.post("/load", response_model=ViewerOut,
             responses={404: {"description": "no such job or rollout"},
                        503: {"description": "inspector not running"}})
def load_rollout(body: ViewerLoad, session: SessionDep, viewer: ViewerDep) -> ViewerOut:
    if viewer is None:
        raise HTTPException(503, "the inspector is not running (REPRDICE_VIEWER_ENABLED=0)")
    try:
        job = jobs.get_job(session, body.job_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    try:
        viewer.load_job(job, session, body.rollout)
    except FileNotFoundError as error:
        raise HTTPException(404, str(error)) from None
    return ViewerOut(**viewer.state())
