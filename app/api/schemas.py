"""Request and response bodies of the REST API (pydantic), apart from the tables."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class JobCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: str = Field(description="collect, pretrain, imitate or evaluate")
    config: dict[str, Any] = Field(default_factory=dict,
                                   description="options of the matching reprdice command")
    name: str = Field(default="", max_length=200)
    tags: list[str] = Field(default_factory=list)
    after_id: int | None = Field(default=None,
                                 description="start only once this job has succeeded")
    parent_id: int | None = Field(default=None,
                                  description="the run an evaluate job looks at")


class JobCreated(BaseModel):
    id: int


class JobOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    kind: str
    status: str
    name: str
    config: dict[str, Any]
    tags: list[str]
    algo: str | None
    task: str | None
    seed: int | None
    dataset: str | None
    run_dir: str
    after_id: int | None
    parent_id: int | None
    executor: str
    attempts: int
    exit_code: int | None
    error: str | None
    progress_step: int | None
    total_steps: int | None
    result: dict[str, Any] | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    updated_at: datetime


class JobList(BaseModel):
    items: list[JobOut]
    total: int


class TagsUpdate(BaseModel):
    tags: list[str]


class LogTail(BaseModel):
    text: str
    size: int = Field(description="bytes in the log file; pass as offset to read on")
    offset: int = Field(description="where the returned text starts")


class SeriesOut(BaseModel):
    job_id: int
    key: str
    steps: list[int]
    values: list[float | None]
    wall_time_s: list[float] | None = None
    total_points: int = Field(description="points stored, before downsampling")


class MetricsOut(BaseModel):
    series: list[SeriesOut]


class MetricKeysOut(BaseModel):
    keys: dict[int, list[str]]


class MetricPoints(BaseModel):
    """Points of one job: ``{key: [[step, value], ...]}``."""

    points: dict[str, list[tuple[int, float]]]


class IngestOut(BaseModel):
    written: int


class ArtifactOut(BaseModel):
    path: str = Field(description="relative to the job directory, or absolute for outputs "
                                  "written elsewhere (datasets)")
    size: int
    kind: str = Field(description="checkpoint, policy, dataset, video, rollout, "
                                  "projection, metrics, log, config, other")
    url: str


class ArtifactList(BaseModel):
    items: list[ArtifactOut]


class DatasetOut(BaseModel):
    path: str
    name: str
    task: str | None
    source: str | None
    episodes: int | None
    transitions: int | None
    return_mean: float | None
    return_std: float | None
    size: int
    job_id: int | None = None


class DatasetList(BaseModel):
    items: list[DatasetOut]


class DatasetDetail(DatasetOut):
    episode_returns: list[float]
    episode_lengths: list[int]
    metadata: dict[str, Any]


class RepresentationOut(BaseModel):
    path: str
    name: str
    job_id: int | None
    task: str | None
    created_at: datetime | None
    files: list[str]


class RepresentationList(BaseModel):
    items: list[RepresentationOut]


class JobKindOut(BaseModel):
    name: str
    command: str
    summary: str
    available: bool
    config_schema: dict[str, Any] | None


class ConfigFieldOut(BaseModel):
    name: str
    type: str = Field(description="the annotation as written, e.g. float or tuple[int, ...]")
    default: Any
    doc: str
    choices: list[str] | None = None


class AlgorithmOut(BaseModel):
    name: str = Field(description="an algorithm, or 'representation' for pre-training")
    summary: str
    command: str = Field(description="the reprdice command whose --set takes these fields")
    uses_representation: bool
    fields: list[ConfigFieldOut] = Field(
        description="what an imitate job's algo_config (a pretrain job's set) may change")


class AlgorithmList(BaseModel):
    items: list[AlgorithmOut]


class JobKindList(BaseModel):
    items: list[JobKindOut]
    algorithms: list[str]
    tasks: list[str]


class HealthOut(BaseModel):
    status: str
    version: str
    database: str
    executor: str
    workers: int
    queued: int
    running: int
    viewer_port: int | None


class JobEvent(BaseModel):
    """One server-sent event: a job that changed."""

    id: int
    status: str
    progress_step: int | None
    total_steps: int | None
    updated_at: datetime


class ViewerLoad(BaseModel):
    job_id: int
    rollout: str | None = Field(default=None, description="rollout artifact path; default: "
                                                          "the newest of the job")


class ViewerOut(BaseModel):
    port: int | None
    loaded: str | None
    frames: int | None = None
    points: int | None = None
    export_url: str | None = None
