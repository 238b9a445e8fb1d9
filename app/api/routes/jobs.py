"""/api/jobs: submit, list, inspect, cancel, retry, tag, delete; logs and artifacts."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse
from pydantic import Field

from app.api.deps import (JobListCacheDep, SchedulerDep, SessionDep, SettingsDep, WriterDep,
                          submission_client)
from app.api.schemas import (BAD_BODY, MAX_ID, NO_NUL, ArtifactList, ArtifactOut, ErrorOut,
                             JobCreate, JobCreated, JobList, JobOut, LogTail, TagsUpdate)
from app.jobs.kinds import ConfigError
from app.services import artifacts, jobs, submissions

router = APIRouter(prefix="/api/jobs", tags=["jobs"])

JobIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
JobIdItem = Annotated[int, Field(ge=1, le=MAX_ID)]
Word = Annotated[str | None, Query(max_length=200, pattern=NO_NUL)]
NOT_FOUND = {404: {"model": ErrorOut, "description": "no such job"}}
TOO_MANY = {429: {"model": ErrorOut, "description": "over the submission rate or the queue "
                                                   "limits; Retry-After says when to retry"}}
# The list shows the start of an error; the job's own page shows all of it.
LIST_ERROR_CHARS = 1000


class RunOut(JobOut):
    """A job as the runs table and the run page show it: its record, and what is derived
    from it at the time of the answer."""

    eta_s: float | None = Field(default=None, description="seconds a running job has left "
                                "at its rate so far (steps done over the time since it "
                                "started); null when not running or without progress")
    columns: dict[str, Any] = Field(default_factory=dict, description="the values of the "
                                    "columns asked for (config fields, with their defaults "
                                    "where unset; score_end, score_late)")


class RunList(JobList):
    items: list[RunOut]


def run_out(job: jobs.Job, *, columns: Mapping[str, Any] | None = None,
            error_chars: int | None = None) -> RunOut:
    """A job's :class:`RunOut`, its error cut to ``error_chars`` (the lists')."""
    out = RunOut.model_validate(job)
    out.eta_s = jobs.eta_seconds(job)
    out.columns = dict(columns or {})
    if error_chars is not None and out.error is not None:
        out.error = out.error[:error_chars]
    return out


def run_list(items: Sequence[jobs.Job], total: int,
             columns: Mapping[int, Mapping[str, Any]] | None = None) -> RunList:
    return RunList(items=[run_out(job, columns=(columns or {}).get(job.id),
                                  error_chars=LIST_ERROR_CHARS) for job in items], total=total)


def _job_or_404(session, job_id: int):
    try:
        return jobs.get_job(session, job_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None


@router.post("", response_model=JobCreated, status_code=201,
             responses={**TOO_MANY, **BAD_BODY})
def submit_job(body: JobCreate, request: Request, session: SessionDep, settings: SettingsDep,
               scheduler: SchedulerDep, cache: JobListCacheDep, user: WriterDep) -> JobCreated:
    request.app.state.submission_rate.hit(submission_client(request, user))
    try:
        job = submissions.launch_job(session, settings=settings, user=user.name,
                                     kind=body.kind, config=body.config, name=body.name,
                                     tags=body.tags, after_id=body.after_id,
                                     parent_id=body.parent_id)
    except ConfigError as error:
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]}
                                      for e in error.errors]) from None
    except ValueError as error:  # library validation outside the schema (e.g. algo_config)
        raise RequestValidationError([{"loc": ["body", "config"], "msg": str(error),
                                       "type": "value_error"}]) from None
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return JobCreated(id=job.id)


@router.get("", response_model=RunList)
async def list_jobs(request: Request,
                    ids: Annotated[list[JobIdItem], Query(default_factory=list,
                                                          max_length=1000)],
                    status: Annotated[str | None, Query(
                        max_length=200, pattern=NO_NUL,
                        description="comma-separated states")] = None,
                    kind: Word = None, algo: Word = None, task: Word = None,
                    tag: Word = None, q: Word = None,
                    parent_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
                    sort: Annotated[str, Query(max_length=64, pattern=NO_NUL,
                                               description="column, '-' for descending")] = "-id",
                    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0) -> Response:
    # Every open dashboard polls this list; answers are served from a cache that the jobs
    # table's changes invalidate (see app.services.cache), as bytes already validated
    # against RunList. A running job's eta_s is as of the answer's making: each progress
    # step the job reports changes its row, and with it the answer.
    def build() -> bytes:
        with request.app.state.sessions() as session:
            items, total = jobs.list_jobs(session, status=status, kind=kind, algo=algo,
                                          task=task, tag=tag, q=q, ids=ids,
                                          parent_id=parent_id, sort=sort, limit=limit,
                                          offset=offset)
            return run_list(items, total).model_dump_json().encode()

    cache = request.app.state.job_list_cache
    key = str(request.url.query)
    body = cache.lookup(key)  # a small indexed query at most every 0.25 s: no thread hop
    if body is None:
        body = await run_in_threadpool(build)
        cache.store(key, body)
    return Response(body, media_type="application/json")


@router.get("/{job_id:int}", response_model=RunOut, responses=NOT_FOUND)
def get_job(job_id: JobIdPath, session: SessionDep) -> RunOut:
    return run_out(_job_or_404(session, job_id))


@router.post("/{job_id:int}/cancel", response_model=JobOut, responses=NOT_FOUND)
def cancel_job(job_id: JobIdPath, session: SessionDep, scheduler: SchedulerDep,
               cache: JobListCacheDep, user: WriterDep) -> JobOut:
    _job_or_404(session, job_id)
    session.commit()
    scheduler.cancel(job_id)
    cache.invalidate()
    session.expire_all()
    return JobOut.model_validate(_job_or_404(session, job_id))


@router.post("/{job_id:int}/retry", response_model=JobOut,
             responses={**NOT_FOUND, **TOO_MANY,
                        409: {"model": ErrorOut, "description": "job is not failed or cancelled"}})
def retry_job(job_id: JobIdPath, session: SessionDep, settings: SettingsDep,
              scheduler: SchedulerDep, cache: JobListCacheDep, user: WriterDep) -> JobOut:
    _job_or_404(session, job_id)
    try:
        job = submissions.requeue_job(session, settings=settings, user=user.name, job_id=job_id)
    except jobs.Conflict as error:
        raise HTTPException(409, str(error)) from None
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return JobOut.model_validate(job)


@router.put("/{job_id:int}/tags", response_model=JobOut, responses={**NOT_FOUND, **BAD_BODY})
def set_tags(job_id: JobIdPath, body: TagsUpdate, session: SessionDep, settings: SettingsDep,
             cache: JobListCacheDep, user: WriterDep) -> JobOut:
    _job_or_404(session, job_id)
    if errors := submissions.tag_errors(settings, body.tags):
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]} for e in errors])
    job = JobOut.model_validate(jobs.set_tags(session, job_id, body.tags))
    session.commit()
    cache.invalidate()
    return job


@router.delete("/{job_id:int}", response_model=JobCreated,
               responses={**NOT_FOUND,
                          409: {"model": ErrorOut, "description": "job is queued or running"}})
def delete_job(job_id: JobIdPath, session: SessionDep, cache: JobListCacheDep,
               user: WriterDep) -> JobCreated:
    _job_or_404(session, job_id)
    try:
        jobs.delete_job(session, job_id)
    except jobs.Conflict as error:
        raise HTTPException(409, str(error)) from None
    session.commit()
    cache.invalidate()
    return JobCreated(id=job_id)


@router.get("/{job_id:int}/logs", response_model=LogTail, responses=NOT_FOUND)
def job_logs(job_id: JobIdPath, session: SessionDep,
             offset: Annotated[int | None, Query(ge=0, le=MAX_ID, description="byte offset to "
                                                 "read from; default: the tail")] = None,
             max_bytes: Annotated[int, Query(ge=1, le=1_000_000)] = 64_000) -> LogTail:
    text, size, start = jobs.tail_log(_job_or_404(session, job_id), offset=offset,
                                      max_bytes=max_bytes)
    return LogTail(text=text, size=size, offset=start)


@router.get("/{job_id:int}/artifacts", response_model=ArtifactList, responses=NOT_FOUND)
def list_artifacts(job_id: JobIdPath, session: SessionDep,
                   settings: SettingsDep) -> ArtifactList:
    job = _job_or_404(session, job_id)
    return ArtifactList(items=[
        ArtifactOut(path=name, size=size, kind=artifacts.artifact_kind(path),
                    url=f"/api/jobs/{job_id}/artifacts/{name}")
        for name, path, size in artifacts.list_artifacts(job, settings.allowed_roots())])


@router.get("/{job_id:int}/artifacts/{name:path}", response_class=FileResponse,
            responses={**NOT_FOUND, 200: {"content": {"application/octet-stream": {}}}})
def download_artifact(job_id: JobIdPath,
                      name: Annotated[str, Path(max_length=1000, pattern=NO_NUL)],
                      session: SessionDep, settings: SettingsDep) -> FileResponse:
    job = _job_or_404(session, job_id)
    try:
        path = artifacts.resolve_artifact(job, name, settings.allowed_roots())
    except FileNotFoundError:
        raise HTTPException(404, f"job {job_id} has no artifact {name!r}") from None
    media = artifacts.media_type(path)
    # Videos and exported pages open in the browser; everything else downloads. An exported
    # page is a job's output, not the app's: it runs sandboxed, in an origin of its own
    # (its scripts play the recording embedded in it, and reach neither the session
    # cookie nor the API as the user).
    headers = {"X-Content-Type-Options": "nosniff"}
    if media == "text/html":
        headers["Content-Security-Policy"] = "sandbox allow-scripts"
    return FileResponse(path, media_type=media, headers=headers,
                        filename=None if media in ("video/mp4", "text/html") else path.name)
