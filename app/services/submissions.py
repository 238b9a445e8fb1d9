"""Putting jobs on the queue for a user: who launched each job, and the limits on what one
client may submit (sizes, jobs queued per user and in all, submissions per minute).

Validating a config and making its row is :func:`app.services.jobs.create_job`'s; this
module wraps it with what depends on who asks.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from limits import RateLimitItem, parse_many
from limits.storage import MemoryStorage
from limits.strategies import MovingWindowRateLimiter
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.jobs.kinds import ConfigError
from app.services import jobs
from app.settings import Settings
from app.storage.models import Job, JobStatus

# How long a client told "the queue is full" waits before asking again: jobs take minutes,
# so a shorter wait would only poll.
QUEUE_FULL_RETRY_AFTER_S = 60


class TooMany(Exception):
    """A submission over a limit: the API answers 429 with ``Retry-After``."""

    def __init__(self, message: str, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class SubmissionRateLimit:
    """Submissions per client in a moving window (the ``limits`` package, in memory: one
    server process holds the counts)."""

    def __init__(self, rate: str) -> None:
        self.rates: list[RateLimitItem] = parse_many(rate)
        self.limiter = MovingWindowRateLimiter(MemoryStorage())

    def hit(self, client: str) -> None:
        """Count one submission of ``client``; :class:`TooMany` once over the rate."""
        for rate in self.rates:
            if not self.limiter.hit(rate, "submit", client):
                reset = self.limiter.get_window_stats(rate, "submit", client).reset_time
                raise TooMany(f"more than {rate} submissions from {client}; wait and resubmit",
                              max(1, math.ceil(reset - time.time())))


def check_sizes(settings: Settings, *, name: str, tags: list[str],
                config: dict[str, Any]) -> None:
    """The size limits of the settings (the API schema holds their ceilings); a
    :class:`ConfigError` naming each field over one."""
    errors = []
    if len(name) > settings.max_name_length:
        errors.append({"loc": ["name"], "type": "string_too_long",
                       "msg": f"at most {settings.max_name_length} characters"})
    errors += tag_errors(settings, tags)
    size = len(json.dumps(config, separators=(",", ":")))
    if size > settings.max_config_bytes:
        errors.append({"loc": ["config"], "type": "too_long",
                       "msg": f"{size} bytes as JSON; at most {settings.max_config_bytes}"})
    if errors:
        raise ConfigError(errors)


def tag_errors(settings: Settings, tags: list[str]) -> list[dict[str, Any]]:
    errors: list[dict[str, Any]] = []
    if len(tags) > settings.max_tags:
        errors.append({"loc": ["tags"], "type": "too_long",
                       "msg": f"at most {settings.max_tags} tags"})
    errors += [{"loc": ["tags", index], "type": "string_too_long",
                "msg": f"at most {settings.max_tag_length} characters"}
               for index, tag in enumerate(tags) if len(tag) > settings.max_tag_length]
    return errors


def check_queue_room(session: Session, settings: Settings, user: str, adding: int) -> None:
    """:class:`TooMany` unless ``adding`` more queued jobs of ``user`` stay within the
    limits (checked before the insert: concurrent submissions may pass it together, so
    the caps hold to within the number of requests in flight)."""
    queued = session.scalar(select(func.count()).where(Job.status == JobStatus.QUEUED)) or 0
    if queued + adding > settings.max_queued_jobs:
        raise TooMany(f"{queued} jobs are queued, and the server takes at most "
                      f"{settings.max_queued_jobs}; wait for some to start",
                      QUEUE_FULL_RETRY_AFTER_S)
    own = session.scalar(select(func.count()).where(Job.status == JobStatus.QUEUED,
                                                    Job.launched_by == user)) or 0
    if own + adding > settings.max_queued_jobs_per_user:
        raise TooMany(f"{user} has {own} jobs queued, at most "
                      f"{settings.max_queued_jobs_per_user} are taken; wait for some to start",
                      QUEUE_FULL_RETRY_AFTER_S)


def launch_job(session: Session, *, settings: Settings, user: str, kind: str,
               config: dict[str, Any], name: str = "", tags: list[str] | None = None,
               after_id: int | None = None, parent_id: int | None = None) -> Job:
    """Queue one job for ``user`` (the caller commits): sizes, then room on the queue,
    then the config's own validation."""
    tags = list(tags or [])
    check_sizes(settings, name=name, tags=tags, config=config)
    check_queue_room(session, settings, user, adding=1)
    job = jobs.create_job(session, settings=settings, kind=kind, config=config, name=name,
                          tags=tags, after_id=after_id, parent_id=parent_id)
    job.launched_by = user
    return job


def requeue_job(session: Session, *, settings: Settings, user: str, job_id: int) -> Job:
    """Retry a failed or cancelled job, if the queue has room for it."""
    check_queue_room(session, settings, user, adding=1)
    return jobs.retry_job(session, job_id)
