"""Metric curves: one or several runs, downsampled on request; batch ingest for workers
that cannot reach the database directly (a cluster executor's remote processes)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Response
from pydantic import Field

from app.api.deps import EngineDep, SessionDep, WriterDep
from app.api.schemas import (BAD_BODY, MAX_ID, NO_NUL, ErrorOut, IngestOut, MetricKeysOut,
                             MetricPoints, MetricsOut, SeriesOut)
from app.services import jobs, metrics

router = APIRouter(prefix="/api", tags=["metrics"])

JobIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
JobIds = Annotated[list[Annotated[int, Field(ge=1, le=MAX_ID)]],
                   Query(min_length=1, max_length=500)]
MaxPoints = Annotated[int | None, Query(ge=4, le=1_000_000,
                                        description="downsample each curve to this many points")]
# A list, never null: a query string has no null, and any one value is a list of one.
Keys = Annotated[list[Annotated[str, Field(max_length=200, pattern=NO_NUL)]],
                 Query(default_factory=list, max_length=200,
                       description="metric names; default all")]
NOT_FOUND = {404: {"model": ErrorOut, "description": "no such job"}}


def _series_response(series: list[metrics.Series]) -> Response:
    # The arrays come straight from the store and match SeriesOut by construction, so the
    # answer is built without validating tens of thousands of floats one by one (the
    # response model still documents it); NaN becomes null in the JSON.
    body = MetricsOut.model_construct(series=[SeriesOut.model_construct(
        job_id=s.job_id, key=s.key, steps=s.steps.tolist(), values=s.values.tolist(),
        wall_time_s=None if s.wall_time_s is None else s.wall_time_s.tolist(),
        total_points=s.total_points) for s in series])
    return Response(body.model_dump_json(), media_type="application/json")


@router.get("/jobs/{job_id:int}/metrics", response_model=MetricsOut, responses=NOT_FOUND)
def job_metrics(job_id: JobIdPath, session: SessionDep, engine: EngineDep, keys: Keys,
                max_points: MaxPoints = None, wall_time: bool = False) -> Response:
    try:
        series = metrics.job_series(session, engine, job_id, keys or None, max_points,
                                    with_wall_time=wall_time)
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
    return _series_response(series)


@router.get("/metrics", response_model=MetricsOut)
def metrics_of_runs(engine: EngineDep, ids: JobIds, keys: Keys, max_points: MaxPoints = None,
                    wall_time: bool = False) -> Response:
    return _series_response(metrics.series(engine, ids, keys or None, max_points,
                                           with_wall_time=wall_time))


@router.get("/metrics/keys", response_model=MetricKeysOut)
def metric_keys(engine: EngineDep, ids: JobIds) -> MetricKeysOut:
    return MetricKeysOut(keys=metrics.metric_keys(engine, ids))


@router.post("/jobs/{job_id:int}/metrics", response_model=IngestOut,
             responses={**NOT_FOUND, **BAD_BODY})
def ingest_metrics(job_id: JobIdPath, body: MetricPoints, session: SessionDep,
                   engine: EngineDep, user: WriterDep) -> IngestOut:
    """Append a batch of points of a job (steps increasing per key). Like the database
    sink, it assumes one writer per job: the job's own process, local or remote."""
    try:
        return IngestOut(written=metrics.ingest(session, engine, job_id, body.points))
    except jobs.NotFound as error:
        raise HTTPException(404, str(error)) from None
