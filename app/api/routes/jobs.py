"""/api/jobs: submit, list, inspect, cancel, retry, tag, delete; logs and artifacts."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse

from app.api.deps import JobListCacheDep, SchedulerDep, SessionDep, SettingsDep
from app.api.schemas import (ArtifactList, ArtifactOut, JobCreate, JobCreated, JobList,
                             JobOut, LogTail, TagsUpdate)
from app.jobs.kinds import ConfigError
from app.services import artifacts, jobs

router = APIRouter(prefix="/api/jobs", tags=["jobs"])

NOT_FOUND = {404: {"description": "no such job"}}


def _job_or_404(session, job_id: int):
    try:
        return jobs.get_job(session, job_id)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None


@router.post("", response_model=JobCreated, status_code=201)
def submit_job(body: JobCreate, session: SessionDep, settings: SettingsDep,
               scheduler: SchedulerDep, cache: JobListCacheDep) -> JobCreated:
    try:
        job = jobs.create_job(session, settings=settings, kind=body.kind, config=body.config,
                              name=body.name, tags=body.tags, after_id=body.after_id,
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


@router.get("", response_model=JobList)
async def list_jobs(request: Request,
                    status: Annotated[str | None, Query(description="comma-separated states")] = None,
                    kind: str | None = None, algo: str | None = None, task: str | None = None,
                    tag: str | None = None, q: Annotated[str | None, Query(max_length=200)] = None,
                    ids: Annotated[list[int] | None, Query()] = None,
                    parent_id: int | None = None,
                    sort: Annotated[str, Query(description="column, '-' for descending")] = "-id",
                    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                    offset: Annotated[int, Query(ge=0)] = 0) -> Response:
    # Every open dashboard polls this list; answers are served from a cache that the jobs
    # table's changes invalidate (see app.services.cache), as bytes already validated
    # against JobList.
    def build() -> bytes:
        with request.app.state.sessions() as session:
            items, total = jobs.list_jobs(session, status=status, kind=kind, algo=algo,
                                          task=task, tag=tag, q=q, ids=ids,
                                          parent_id=parent_id, sort=sort, limit=limit,
                                          offset=offset)
            return JobList(items=[JobOut.model_validate(j) for j in items],
                           total=total).model_dump_json().encode()

    cache = request.app.state.job_list_cache
    key = str(request.url.query)
    body = cache.lookup(key)  # a small indexed query at most every 0.25 s: no thread hop
    if body is None:
        body = await run_in_threadpool(build)
        cache.store(key, body)
    return Response(body, media_type="application/json")


@router.get("/{job_id}", response_model=JobOut, responses=NOT_FOUND)
def get_job(job_id: int, session: SessionDep) -> JobOut:
    return JobOut.model_validate(_job_or_404(session, job_id))


@router.post("/{job_id}/cancel", response_model=JobOut, responses=NOT_FOUND)
def cancel_job(job_id: int, session: SessionDep, scheduler: SchedulerDep,
               cache: JobListCacheDep) -> JobOut:
    _job_or_404(session, job_id)
    session.commit()
    scheduler.cancel(job_id)
    cache.invalidate()
    session.expire_all()
    return JobOut.model_validate(_job_or_404(session, job_id))


@router.post("/{job_id}/retry", response_model=JobOut,
             responses={**NOT_FOUND, 409: {"description": "job is not failed or cancelled"}})
def retry_job(job_id: int, session: SessionDep, scheduler: SchedulerDep,
              cache: JobListCacheDep) -> JobOut:
    _job_or_404(session, job_id)
    try:
        job = jobs.retry_job(session, job_id)
    except jobs.Conflict as error:
        raise HTTPException(409, str(error)) from None
    session.commit()
    cache.invalidate()
    scheduler.wake()
    return JobOut.model_validate(job)


@router.put("/{job_id}/tags", response_model=JobOut, responses=NOT_FOUND)
def set_tags(job_id: int, body: TagsUpdate, session: SessionDep,
             cache: JobListCacheDep) -> JobOut:
    _job_or_404(session, job_id)
    job = JobOut.model_validate(jobs.set_tags(session, job_id, body.tags))
    session.commit()
    cache.invalidate()
    return job


@router.delete("/{job_id}", response_model=JobCreated,
               responses={**NOT_FOUND, 409: {"description": "job is queued or running"}})
def delete_job(job_id: int, session: SessionDep, cache: JobListCacheDep) -> JobCreated:
    _job_or_404(session, job_id)
    try:
        jobs.delete_job(session, job_id)
    except jobs.Conflict as error:
        raise HTTPException(409, str(error)) from None
    session.commit()
    cache.invalidate()
    return JobCreated(id=job_id)


@router.get("/{job_id}/logs", response_model=LogTail, responses=NOT_FOUND)
def job_logs(job_id: int, session: SessionDep,
             offset: Annotated[int | None, Query(ge=0, description="byte offset to read "
                                                 "from; default: the tail")] = None,
             max_bytes: Annotated[int, Query(ge=1, le=1_000_000)] = 64_000) -> LogTail:
    text, size, start = jobs.tail_log(_job_or_404(session, job_id), offset=offset,
                                      max_bytes=max_bytes)
    return LogTail(text=text, size=size, offset=start)


@router.get("/{job_id}/artifacts", response_model=ArtifactList, responses=NOT_FOUND)
def list_artifacts(job_id: int, session: SessionDep) -> ArtifactList:
    job = _job_or_404(session, job_id)
    return ArtifactList(items=[
        ArtifactOut(path=name, size=path.stat().st_size, kind=artifacts.artifact_kind(path),
                    url=f"/api/jobs/{job_id}/artifacts/{name}")
        for name, path in artifacts.list_artifacts(job)])


@router.get("/{job_id}/artifacts/{name:path}", response_class=FileResponse,
            responses={**NOT_FOUND, 200: {"content": {"application/octet-stream": {}}}})
def download_artifact(job_id: int, name: str, session: SessionDep) -> FileResponse:
    job = _job_or_404(session, job_id)
    try:
        path = artifacts.resolve_artifact(job, name)
    except FileNotFoundError:
        raise HTTPException(404, f"job {job_id} has no artifact {name!r}") from None
    media = artifacts.media_type(path)
    # Videos and exported pages open in the browser; everything else downloads.
    return FileResponse(path, media_type=media,
                        filename=None if media in ("video/mp4", "text/html") else path.name)
