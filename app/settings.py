"""Server settings, read from ``REPRDICE_*`` environment variables (or a ``.env`` file).

``get_settings()`` is cached so every part of one process sees one object; tests build
their own :class:`Settings` and hand it to ``create_app`` instead.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="REPRDICE_", env_file=".env", extra="ignore")

    runs_dir: Path = Field(default_factory=lambda: Path.cwd() / "runs",
                           description="where datasets, job directories and logs live")
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default sqlite:///RUNS_DIR/reprdice.db")
    workers: int = Field(default=1, ge=1, description="jobs running at once")
    host: str = Field(default="127.0.0.1", description="address the HTTP server binds")
    port: int = Field(default=8000, ge=0, le=65535)
    viewer_port: int = Field(default=8081, ge=0, le=65535,
                             description="port of the viser inspector (0: pick a free one)")
    viewer_enabled: bool = Field(default=True, description="start the viser inspector")
    viewer_host: str | None = Field(
        default=None, description="host the browser uses for the inspector; default: the "
                                  "host the dashboard page was loaded from")
    poll_interval_s: float = Field(default=0.25, gt=0,
                                   description="how often the scheduler looks at the queue")
    worker_threads: int = Field(default=1, ge=1,
                                description="torch/OMP threads of each job process")
    executor: Literal["local", "ray"] = Field(
        default="local", description="where job processes run: this machine's process pool, "
                                     "or a Ray cluster (the 'cluster' extra)")
    ray_address: str | None = Field(
        default=None, description="Ray cluster to join: its head's HOST:PORT, or 'auto' "
                                  "on a node of it; default: start Ray on this machine")
    ray_namespace: str = Field(default="reprdice", min_length=1,
                               description="Ray namespace of the job actors")
    ray_cpus_per_job: float = Field(default=1.0, gt=0, description="CPUs Ray reserves per job")
    ray_gpus_per_job: float = Field(default=0.0, ge=0, description="GPUs Ray reserves per job")
    ray_start_timeout_s: float = Field(
        default=600.0, gt=0, description="how long a job may wait for a Ray node with room "
                                         "(an autoscaler adding one) before it fails")

    @model_validator(mode="after")
    def _cluster_needs_a_shared_database(self) -> "Settings":
        # Workers on other machines cannot write into this machine's SQLite file.
        if self.executor == "ray" and self.ray_address and \
                self.resolved_database_url.startswith("sqlite"):
            raise ValueError(
                "database_url: the Ray cluster at ray_address needs a database every node "
                "reaches; set it (--db, REPRDICE_DATABASE_URL) to PostgreSQL "
                "(postgresql+psycopg://USER@HOST/DB), or leave ray_address unset to run Ray "
                "on this machine only")
        return self

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.runs_dir / 'reprdice.db').resolve()}"

    @property
    def jobs_dir(self) -> Path:
        return self.runs_dir / "jobs"

    @property
    def datasets_dir(self) -> Path:
        return self.runs_dir / "datasets"

    def job_dir(self, job_id: int) -> Path:
        return self.jobs_dir / str(job_id)


@functools.cache
def get_settings() -> Settings:
    return Settings()
