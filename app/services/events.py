"""Live updates: the jobs that changed (state, progress) since the last look, polled from
the jobs table so that changes made by worker processes are seen as well."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.storage.models import Job

# The first look reports the jobs changed most recently, not the whole table.
FIRST_BATCH = 200


@dataclass(frozen=True)
class JobChange:
    id: int
    status: str
    progress_step: int | None
    total_steps: int | None
    updated_at: datetime


def changed_since(sessions: sessionmaker[Session],
                  since: datetime | None) -> tuple[list[JobChange], datetime | None]:
    """The jobs updated after ``since`` (with None: the most recently updated ones), and
    the newest ``updated_at`` among them to pass as ``since`` next time."""
    with sessions() as session:
        query = select(Job.id, Job.status, Job.progress_step, Job.total_steps, Job.updated_at)
        if since is not None:
            query = query.where(Job.updated_at > since)
        else:
            query = query.order_by(Job.updated_at.desc()).limit(FIRST_BATCH)
        rows = session.execute(query).all()
    changes = [JobChange(id=r.id, status=r.status, progress_step=r.progress_step,
                         total_steps=r.total_steps, updated_at=r.updated_at) for r in rows]
    newest = max((r.updated_at for r in rows), default=since)
    return changes, newest


async def job_changes(sessions: sessionmaker[Session], disconnected: Callable[[], Awaitable[bool]],
                      interval_s: float) -> AsyncIterator[JobChange]:
    """Every change, looked for every ``interval_s`` seconds (held to 0.1-10 s) until
    ``disconnected()`` says the client has gone; the database is read off the event loop."""
    since: datetime | None = None
    interval_s = min(max(interval_s, 0.1), 10.0)
    while not await disconnected():
        changes, since = await asyncio.to_thread(changed_since, sessions, since)
        for change in changes:
            yield change
        await asyncio.sleep(interval_s)
