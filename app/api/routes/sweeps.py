"""/api/sweeps: launch a sweep (a child job per cell), list, inspect with its score table,
retry its failed cells, cancel its unfinished ones."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.exceptions import RequestValidationError

from app.api.deps import (EngineDep, JobListCacheDep, SchedulerDep, SessionDep, SettingsDep,
                          WriterDep, submission_client)
from app.api.schemas import (BAD_BODY, MAX_ID, ErrorOut, SweepCellOut, SweepCreate,
                             SweepCreated, SweepList, SweepOut, SweepRetried, SweepRow,
                             SweepSummary)
from app.jobs.kinds import ConfigError
from app.services import jobs, sweeps

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])

SweepIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
NOT_FOUND = {404: {"model": ErrorOut, "description": "no such sweep"}}
TOO_MANY = {429: {"model": ErrorOut, "description": "over the submission rate or the queue "
                                                   "limits; Retry-After says when to retry"}}


@router.post("", response_model=SweepCreated, status_code=201,
             responses={**TOO_MANY, **BAD_BODY})
def create_sweep(body: SweepCreate, request: Request, session: SessionDep,
                 settings: SettingsDep, scheduler: SchedulerDep, cache: JobListCacheDep,
                 user: WriterDep) -> SweepCreated:
    request.app.state.submission_rate.hit(submission_client(request, user))
    try:
        sweep = sweeps.create_sweep(session, settings=settings, user=user.name, kind=body.kind,
                                    base=body.config.base, axes=body.config.axes,
                                    name=body.name, tags=body.tags)
    except ConfigError as error:
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]}
                                      for e in error.errors]) from None
    except ValueError as error:  # library validation outside the schema
        raise RequestValidationError([{"loc": ["body", "config"], "msg": str(error),
                                       "type": "value_error"}]) from None
    job_ids = [job.id for job in sweeps.children(session, sweep.id)]
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return SweepCreated(id=sweep.id, job_ids=job_ids)


@router.get("", response_model=SweepList)
def list_sweeps(session: SessionDep,
                limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0) -> SweepList:
    return SweepList(items=[SweepSummary(**sweeps.summary(sweep, members)) for sweep, members
                            in sweeps.list_sweeps(session, limit=limit, offset=offset)])


@router.get("/{sweep_id:int}", response_model=SweepOut, responses=NOT_FOUND)
def get_sweep(sweep_id: SweepIdPath, session: SessionDep, engine: EngineDep) -> SweepOut:
    try:
        seen = sweeps.view(session, engine, sweep_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    cells = [SweepCellOut(job_id=job.id, name=job.name, values=cell.values, status=job.status,
                          progress_step=job.progress_step, total_steps=job.total_steps,
                          started_at=job.started_at, finished_at=job.finished_at)
             for job, cell in zip(seen.members, seen.cells, strict=True)]
    return SweepOut(**sweeps.summary(seen.sweep, seen.members), cells=cells,
                    table=[SweepRow(**row) for row in seen.table])


@router.post("/{sweep_id:int}/retry", response_model=SweepRetried,
             responses={**NOT_FOUND, **TOO_MANY})
def retry_sweep(sweep_id: SweepIdPath, session: SessionDep, settings: SettingsDep,
                scheduler: SchedulerDep, cache: JobListCacheDep,
                user: WriterDep) -> SweepRetried:
    try:
        retried = sweeps.retry_sweep(session, settings=settings, user=user.name,
                                     sweep_id=sweep_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return SweepRetried(retried=retried)


@router.post("/{sweep_id:int}/cancel", response_model=SweepRetried, responses=NOT_FOUND)
def cancel_sweep(sweep_id: SweepIdPath, session: SessionDep, scheduler: SchedulerDep,
                 cache: JobListCacheDep, user: WriterDep) -> SweepRetried:
    """Cancel the sweep's queued and running cells (``retried`` lists them)."""
    try:
        pending = sweeps.unfinished(session, sweep_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    session.commit()
    for job_id in pending:
        scheduler.cancel(job_id)
    cache.invalidate()
    return SweepRetried(retried=pending)
