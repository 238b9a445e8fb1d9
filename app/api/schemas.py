"""Request and response bodies of the REST API (pydantic), apart from the tables."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AwareDatetime, BaseModel, ConfigDict, Field, StrictBool

from app.settings import NAME_LENGTH_CEILING, TAG_LENGTH_CEILING, TAGS_CEILING

# Ids are 64-bit integers in every database this runs on; anything larger is a 422, not
# an overflow deep inside a query.
MAX_ID = 2**63 - 1
JobId = Annotated[int, Field(ge=1, le=MAX_ID)]
# Text that reaches the database or the file system: PostgreSQL refuses NUL in text, and
# no path holds one.
NO_NUL = r"^[^\x00]*$"
Tag = Annotated[str, Field(min_length=1, max_length=TAG_LENGTH_CEILING, pattern=NO_NUL)]
Tags = Annotated[list[Tag], Field(max_length=TAGS_CEILING, description=(
    "at most max_tags tags (default 32) of at most max_tag_length characters (default 64)"))]


class ErrorOut(BaseModel):
    """Every refusal but a 422: 400, 401, 403, 404, 409, 413, 429."""

    detail: str


# Routes that take a JSON body answer 400 to a body that is not text at all (bytes that
# are no UTF-8); a body that is text but not JSON is a 422.
BAD_BODY = {400: {"model": ErrorOut, "description": "the body is not UTF-8 text"}}


class JobCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: str = Field(max_length=32, pattern=NO_NUL,
                      description="collect, pretrain, imitate or evaluate")
    config: dict[str, Any] = Field(default_factory=dict,
                                   description="options of the matching reprdice command "
                                               "(at most max_config_bytes as JSON)")
    name: str = Field(default="", max_length=NAME_LENGTH_CEILING, pattern=NO_NUL,
                      description="at most max_name_length characters (default 200)")
    tags: Tags = Field(default_factory=list)
    after_id: JobId | None = Field(default=None,
                                   description="start only once this job has succeeded")
    parent_id: JobId | None = Field(default=None,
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
    error: str | None = Field(description="why it failed; in the jobs list only its first "
                                          "1,000 characters")
    progress_step: int | None
    total_steps: int | None
    result: dict[str, Any] | None
    launched_by: str | None = Field(description="the user whose token submitted it")
    sweep_id: int | None = Field(default=None, description="the sweep it is a cell of")
    notes: str = Field(default="", description="the user's notes (markdown)")
    archived: bool = Field(default=False, description="hidden from the runs table unless "
                                                      "archived runs are asked for")
    created_at: AwareDatetime
    started_at: AwareDatetime | None
    finished_at: AwareDatetime | None
    updated_at: AwareDatetime


class JobList(BaseModel):
    items: list[JobOut]
    total: int


class TagsUpdate(BaseModel):
    tags: Tags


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

    points: dict[Annotated[str, Field(min_length=1, max_length=200, pattern=NO_NUL)],
                 list[tuple[Annotated[int, Field(ge=-MAX_ID - 1, le=MAX_ID)], float]]]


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
    created_at: AwareDatetime | None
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


class SessionLogin(BaseModel):
    token: str = Field(min_length=1, max_length=1000)


class SessionOut(BaseModel):
    user: str = Field(description="the user the request's token stands for")
    can_write: bool = Field(description="false for a read-only token")
    auth: bool = Field(description="false where the server runs without tokens (loopback)")


class JobEvent(BaseModel):
    """One server-sent event: a job that changed."""

    id: int
    status: str
    progress_step: int | None
    total_steps: int | None
    updated_at: AwareDatetime


class ViewerLoad(BaseModel):
    job_id: JobId
    rollout: str | None = Field(default=None, max_length=1000, pattern=NO_NUL,
                                description="rollout artifact path; default: the newest of "
                                            "the job")


class ViewerOut(BaseModel):
    port: int | None = Field(description="the inspector's loopback port (not reachable from "
                                         "a browser on another machine: use url)")
    url: str | None = Field(default=None, description="where the browser opens the "
                                                      "inspector, through this server")
    loaded: str | None
    frames: int | None = None
    points: int | None = None
    export_url: str | None = None


# ------------------------------------------------------------------ sweeps
MAX_AXES = 16
"""The most axes a sweep takes."""


class SweepConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    base: dict[str, Any] = Field(default_factory=dict,
                                 description="options of the kind every cell shares")
    axes: dict[Annotated[str, Field(min_length=1, max_length=200, pattern=NO_NUL)],
               Annotated[list[Any], Field(min_length=1, max_length=100)]] = Field(
        max_length=MAX_AXES,
        description="field (dotted when nested, e.g. algo_config.lr) -> the values it takes; "
                    "every combination is a cell")


class SweepCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: str = Field(max_length=32, pattern=NO_NUL,
                      description="the job kind of every cell: collect, pretrain, imitate or "
                                  "evaluate")
    config: SweepConfig
    name: str = Field(default="", max_length=NAME_LENGTH_CEILING, pattern=NO_NUL)
    tags: Tags = Field(default_factory=list, description="given to every cell's job")


class SweepCreated(BaseModel):
    id: int
    job_ids: list[int] = Field(description="the cells' jobs, in the cells' order")


class ScoreSpread(BaseModel):
    mean: float
    std: float = Field(description="the seeds' sample standard deviation (0 with one)")
    n: int = Field(description="how many seeds have a score")


class SweepRow(BaseModel):
    """The cells that differ only in seed."""

    values: dict[str, str]
    cells: list[int] = Field(description="the job ids of the row's cells")
    finished: int = Field(description="cells with a score")
    total: int
    end: ScoreSpread | None = Field(description="the last evaluation's normalised score")
    late: ScoreSpread | None = Field(description="the mean over the last 40 % of evaluations")


class SweepCellOut(BaseModel):
    job_id: int
    name: str
    values: dict[str, Any]
    status: str
    progress_step: int | None
    total_steps: int | None
    started_at: AwareDatetime | None
    finished_at: AwareDatetime | None


class SweepSummary(BaseModel):
    id: int
    name: str
    kind: str
    base: dict[str, Any]
    axes: dict[str, list[Any]]
    launched_by: str | None
    created_at: AwareDatetime
    status: str = Field(description="derived from the cells' jobs")
    counts: dict[str, int] = Field(description="cells per job state")
    total: int = Field(description="cells")


class SweepOut(SweepSummary):
    cells: list[SweepCellOut]
    table: list[SweepRow]


class SweepList(BaseModel):
    items: list[SweepSummary]


class SweepRetried(BaseModel):
    retried: list[int] = Field(description="the failed or cancelled cells queued again")


# ------------------------------------------------------------------ run management
class RunUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(default=None, min_length=1, max_length=NAME_LENGTH_CEILING,
                             pattern=NO_NUL)
    notes: str | None = Field(default=None, max_length=20_000, pattern=NO_NUL,
                              description="markdown, at most 20,000 characters")
    # Strict: the schema says boolean, so 0 or "yes" is refused rather than read as one.
    archived: StrictBool | None = None
    add_tags: Tags = Field(default_factory=list)
    remove_tags: Tags = Field(default_factory=list)


class BulkAction(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ids: list[JobId] = Field(min_length=1, max_length=1000)
    action: Literal["archive", "unarchive", "delete", "add_tags", "remove_tags"]
    tags: Tags = Field(default_factory=list, description="for add_tags and remove_tags")


class BulkOut(BaseModel):
    done: list[int]
    refused: dict[int, str] = Field(description="job id -> why it was left as it was")
