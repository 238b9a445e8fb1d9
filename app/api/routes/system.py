"""Health, the job kinds with their config schemas (the launch form is built from them),
the one-click demo and live updates by server-sent events."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterable
from datetime import datetime

from fastapi import APIRouter, HTTPException, Request
from fastapi.sse import EventSourceResponse
from sqlalchemy import select, text

from app import __version__
from app.api.deps import SchedulerDep, SessionDep, SettingsDep, ViewerDep
from app.job_kinds import job_kinds
from app.models import Job
from app.schemas import (AlgorithmList, AlgorithmOut, HealthOut, JobCreated, JobEvent,
                         JobKindList, JobKindOut)
from app.services import jobs

router = APIRouter(prefix="/api", tags=["system"])


@router.get("/health", response_model=HealthOut)
def health(session: SessionDep, settings: SettingsDep, viewer: ViewerDep,
           scheduler: SchedulerDep) -> HealthOut:
    session.execute(text("SELECT 1"))
    counts = jobs.counts(session)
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
            responses={404: {"description": "no such algorithm"}})
def algorithm(name: str) -> AlgorithmOut:
    from reprdice.algos import catalogue

    try:
        return AlgorithmOut(**catalogue(name)[0])
    except ValueError as error:
        raise HTTPException(404, str(error)) from None


DEMO_STEPS = 3000


@router.post("/demo", response_model=JobCreated, status_code=201)
def demo(request: Request, session: SessionDep, settings: SettingsDep,
         scheduler: SchedulerDep) -> JobCreated:
    """Behaviour cloning on one Hopper demonstration, then a rendered rollout of it."""
    train = jobs.create_job(
        session, settings=settings, kind="imitate", tags=["demo"], name="demo: bc hopper",
        config={"algo": "bc", "task": "hopper", "expert_episodes": 1, "steps": DEMO_STEPS,
                "seed": 0, "eval_every": 1000, "eval_episodes": 5, "log_every": 50,
                "checkpoint_every": 1000})
    jobs.create_job(session, settings=settings, kind="evaluate", tags=["demo"],
                    name="demo: rollout video", after_id=train.id, parent_id=train.id,
                    config={"task": "hopper", "policy": train.run_dir, "episodes": 5})
    session.commit()
    request.app.state.job_list_cache.invalidate()
    scheduler.wake()
    return JobCreated(id=train.id)


@router.get("/events", response_class=EventSourceResponse)
async def events(request: Request, interval_s: float = 0.5) -> AsyncIterable[JobEvent]:
    """A ``JobEvent`` whenever a job changes (state, progress); the first batch is every
    job changed in the last minute."""
    sessions = request.app.state.sessions
    since: datetime | None = None
    interval_s = min(max(interval_s, 0.1), 10.0)
    while not await request.is_disconnected():
        changed, since = await asyncio.to_thread(_changed_since, sessions, since)
        for event in changed:
            yield event
        await asyncio.sleep(interval_s)


def _changed_since(sessions, since: datetime | None) -> tuple[list[JobEvent], datetime | None]:
    with sessions() as session:
        query = select(Job.id, Job.status, Job.progress_step, Job.total_steps, Job.updated_at)
        if since is not None:
            query = query.where(Job.updated_at > since)
        else:
            query = query.order_by(Job.updated_at.desc()).limit(200)
        rows = session.execute(query).all()
    events = [JobEvent(id=r.id, status=r.status, progress_step=r.progress_step,
                       total_steps=r.total_steps, updated_at=r.updated_at) for r in rows]
    newest = max((r.updated_at for r in rows), default=since)
    return events, newest
