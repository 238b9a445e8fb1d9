"""Run management under /api/jobs: search with the query language, rename, notes,
archive, tags added and removed, and the same for many runs at once."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query
from fastapi.exceptions import RequestValidationError

from app.api.deps import EngineDep, JobListCacheDep, SessionDep, SettingsDep, WriterDep
from app.api.routes.jobs import RunList, run_list
from app.api.schemas import (BAD_BODY, MAX_ID, NO_NUL, BulkAction, BulkOut, ErrorOut,
                             JobOut, RunUpdate)
from app.services import jobs, runs, submissions

router = APIRouter(prefix="/api/jobs", tags=["runs"])

JobIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
Word = Annotated[str | None, Query(max_length=200, pattern=NO_NUL)]
NOT_FOUND = {404: {"model": ErrorOut, "description": "no such job"}}


@router.get("/search", response_model=RunList)
def search_runs(session: SessionDep, engine: EngineDep,
                where: Annotated[str, Query(max_length=runs.MAX_QUERY, pattern=NO_NUL,
                                            description="e.g. algo = bc and score > 50")] = "",
                archived: Annotated[bool | None, Query(
                    description="true: only archived runs; false (default): none; "
                                "unset with all=true: both")] = False,
                all: Annotated[bool, Query(description="archived and unarchived")] = False,
                status: Word = None, kind: Word = None, tag: Word = None, q: Word = None,
                sweep_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
                sort: Annotated[str, Query(max_length=200, pattern=NO_NUL,
                                           description="a column, score, a config field "
                                                       "(algo_config.actor_lr), score_end "
                                                       "or score_late; '-' for "
                                                       "descending")] = "-id",
                columns: Annotated[str, Query(max_length=2000, pattern=NO_NUL,
                                              description="comma-separated config fields "
                                                          "and score summaries whose values "
                                                          "each run's columns holds")] = "",
                limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0) -> RunList:
    chosen = [name.strip() for name in columns.split(",") if name.strip()]
    for name in chosen:
        try:
            runs.resolve_column(name)
        except runs.QueryError as error:
            raise RequestValidationError([{"loc": ["query", "columns"], "msg": str(error),
                                           "type": "value_error"}]) from None
    try:
        items, total = runs.search_runs(session, query=where, archived=None if all else archived,
                                        status=status, kind=kind, tag=tag, q=q,
                                        sweep_id=sweep_id, sort=sort, limit=limit,
                                        offset=offset)
    except runs.QueryError as error:
        field = "sort" if isinstance(error, runs.SortError) else "where"
        raise RequestValidationError([{"loc": ["query", field], "msg": str(error),
                                       "type": "value_error"}]) from None
    values = runs.column_values(engine, items, chosen) if chosen else None
    return run_list(items, total, values)


# Ids are ``:int`` in every route's path, so /api/jobs/bulk and /search never match a job's
# route: another method there is a 405, not a 422 about a job id.
@router.patch("/{job_id:int}", response_model=JobOut, responses={**NOT_FOUND, **BAD_BODY})
def update_run(job_id: JobIdPath, body: RunUpdate, session: SessionDep,
               settings: SettingsDep, cache: JobListCacheDep, user: WriterDep) -> JobOut:
    errors = [{**e, "loc": ["body", "add_tags", *e["loc"][1:]]}
              for e in submissions.tag_errors(settings, body.add_tags)]
    if body.name is not None and len(body.name) > settings.max_name_length:
        errors.append({"loc": ["body", "name"], "type": "string_too_long",
                       "msg": f"at most {settings.max_name_length} characters"})
    if errors:
        raise RequestValidationError(errors)
    try:
        job = runs.update_run(session, job_id, name=body.name, notes=body.notes,
                              archived=body.archived, add_tags=body.add_tags,
                              remove_tags=body.remove_tags)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    if len(job.tags) > settings.max_tags:
        raise RequestValidationError([{"loc": ["body", "add_tags"], "type": "too_long",
                                       "msg": f"a job has at most {settings.max_tags} tags"}])
    out = JobOut.model_validate(job)
    session.commit()
    cache.invalidate()
    return out


@router.post("/bulk", response_model=BulkOut, responses=BAD_BODY)
def bulk_action(body: BulkAction, session: SessionDep, settings: SettingsDep,
                cache: JobListCacheDep, user: WriterDep) -> BulkOut:
    """One action on many runs: each that cannot take it (not found, a delete of a queued
    or running job) is named in ``refused``; the others are changed."""
    if body.action in ("add_tags", "remove_tags") and not body.tags:
        raise RequestValidationError([{"loc": ["body", "tags"], "type": "missing",
                                       "msg": f"{body.action} needs tags"}])
    if errors := submissions.tag_errors(settings, body.tags):
        raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]} for e in errors])
    outcome = runs.bulk_action(session, ids=body.ids, action=body.action, tags=body.tags)
    session.commit()
    cache.invalidate()
    return BulkOut(done=outcome.done, refused=outcome.refused)
