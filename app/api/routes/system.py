"""Health, the job kinds with their config schemas (the launch form is built from them),
the one-click demo and live updates by server-sent events."""

from __future__ import annotations

from collections.abc import AsyncIterable
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.sse import EventSourceResponse

from app import __version__
from app.api.deps import (JobListCacheDep, SchedulerDep, SessionDep, SettingsDep, ViewerDep,
                          WriterDep, submission_client)
from app.api.schemas import (NO_NUL, AlgorithmList, AlgorithmOut, ErrorOut, HealthOut,
                             JobCreated, JobEvent, JobKindList, JobKindOut)
from app.jobs.kinds import job_kinds
from app.services import demo as demo_jobs
from app.services import events as job_events
from app.services import jobs

router = APIRouter(prefix="/api", tags=["system"])


@router.get("/health", response_model=HealthOut)
def health(session: SessionDep, settings: SettingsDep, viewer: ViewerDep,
           scheduler: SchedulerDep) -> HealthOut:
    counts = jobs.counts(session)  # also the check that the database answers
    return HealthOut(status="ok", version=__version__,
                     database=session.get_bind().dialect.name,
                     executor=scheduler.executor.name, workers=settings.workers,
                     queued=counts.get("queued", 0), running=counts.get("running", 0),
                     viewer_port=viewer.port if viewer is not None else None)


@router.get("/kinds", response_model=JobKindList)
def kinds() -> JobKindList:
    from reprdice import envs
    from reprdice.algos import ALGORITHMS

    return JobKindList(
        items=[JobKindOut(name=k.name, command=k.command, summary=k.summary,
                          available=k.available,
                          config_schema=k.model.model_json_schema() if k.model else None)
               for k in job_kinds().values()],
        algorithms=sorted(ALGORITHMS), tasks=envs.names())


@router.get("/algorithms", response_model=AlgorithmList)
def algorithms() -> AlgorithmList:
    """Every algorithm, and pre-training, with the config fields it takes: type, default, what
    it does and, where the value is one of a few, the choices."""
    from reprdice.algos import catalogue

    return AlgorithmList(items=catalogue())


@router.get("/algorithms/{name}", response_model=AlgorithmOut,
            responses={404: {"model": ErrorOut, "description": "no such algorithm"}})
def algorithm(name: Annotated[str, Path(max_length=64, pattern=NO_NUL)]) -> AlgorithmOut:
    from reprdice.algos import catalogue

    try:
        return AlgorithmOut(**catalogue(name)[0])
    except ValueError as error:
        raise HTTPException(404, str(error)) from None


@router.post("/demo", response_model=JobCreated, status_code=201,
             responses={429: {"model": ErrorOut, "description": "over the submission rate or "
                                                                "the queue limits"}})
def demo(request: Request, session: SessionDep, settings: SettingsDep,
         scheduler: SchedulerDep, cache: JobListCacheDep, user: WriterDep) -> JobCreated:
    """Behaviour cloning on one Hopper demonstration, then a rendered rollout of it."""
    request.app.state.submission_rate.hit(submission_client(request, user))
    train = demo_jobs.submit_demo(session, settings=settings, user=user.name)
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return JobCreated(id=train.id)


@router.get("/events", response_class=EventSourceResponse)
async def events(request: Request,
                 interval_s: Annotated[float, Query(ge=0.1, le=10.0, allow_inf_nan=False,
                                                    description="seconds between looks")] = 0.5,
                 ) -> AsyncIterable[JobEvent]:
    """A ``JobEvent`` whenever a job changes (state, progress); the first batch is the
    jobs changed most recently."""
    async for change in job_events.job_changes(request.app.state.sessions,
                                               request.is_disconnected, interval_s):
        yield JobEvent.model_validate(change, from_attributes=True)
