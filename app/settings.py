"""Server settings, read from ``REPRDICE_*`` environment variables (or a ``.env`` file).

``get_settings()`` is cached so every part of one process sees one object; tests build
their own :class:`Settings` and hand it to ``create_app`` instead.

List settings read from the environment are one string: ``data_roots`` colon-separated
(like PATH), the others comma-separated.
"""

from __future__ import annotations

import functools
import ipaddress
import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


# Tags and names are also bounded by the API schema (these are the ceilings the settings
# may lower); a job's name is a String(200) column.
NAME_LENGTH_CEILING = 200
TAG_LENGTH_CEILING = 100
TAGS_CEILING = 100
TOKEN_MIN_LENGTH = 16
MAKE_A_TOKEN = "python -c 'import secrets; print(secrets.token_urlsafe(32))'"


class TokenEntry(BaseModel):
    """One user's token. Written ``NAME:TOKEN`` (may write) or ``NAME:TOKEN:read``."""

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@+-]+$",
                      description="the user the token stands for, recorded on their jobs")
    token: SecretStr = Field(min_length=TOKEN_MIN_LENGTH)
    role: Literal["read", "write"] = Field(
        default="write", description="read: look at everything, change nothing")

    @field_validator("token")
    @classmethod
    def _fits_a_cookie(cls, token: SecretStr) -> SecretStr:
        # The browser's login keeps the token in a cookie, and it travels in headers.
        if not re.fullmatch(r"[A-Za-z0-9._~+/=-]+", token.get_secret_value()):
            raise ValueError("a token may hold letters, digits and ._~+/=- only")
        return token


def parse_token_entries(text: str) -> list[dict[str, str]]:
    """``NAME:TOKEN[:ROLE]`` entries, separated by commas or new lines; '#' starts a
    comment line (the format of REPRDICE_TOKENS and of a token file)."""
    entries = []
    for line in text.replace(",", "\n").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"a token entry is NAME:TOKEN or NAME:TOKEN:read, not "
                             f"{parts[0]!r} followed by {len(parts) - 1} fields")
        entry = {"name": parts[0], "token": parts[1]}
        if len(parts) == 3:
            entry["role"] = parts[2]
        entries.append(entry)
    return entries


def is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        return False


def _comma_separated(value: object) -> object:
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="REPRDICE_", env_file=".env", extra="ignore")

    runs_dir: Path = Field(default_factory=lambda: Path.cwd() / "runs",
                           description="where datasets, job directories and logs live")
    data_roots: Annotated[list[Path], NoDecode] = Field(
        default_factory=list,
        description="directories besides runs_dir that job configs may read datasets, "
                    "representations and policies from (env: colon-separated)")
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default sqlite:///RUNS_DIR/reprdice.db")
    workers: int = Field(default=1, ge=1, description="jobs running at once")
    host: str = Field(default="127.0.0.1", description="address the HTTP server binds")
    port: int = Field(default=8000, ge=0, le=65535)
    viewer_port: int = Field(default=8081, ge=0, le=65535,
                             description="loopback port of the viser inspector, which the "
                                         "browser reaches through the app (0: any free one)")
    viewer_enabled: bool = Field(default=True, description="start the viser inspector")
    auth: bool = Field(default=True, description="require a token on every request; may be "
                                                 "switched off only on a loopback address")
    tokens: Annotated[list[TokenEntry], NoDecode] = Field(
        default_factory=list,
        description="users and their tokens, NAME:TOKEN or NAME:TOKEN:read, comma-separated; "
                    "with none here nor in token_file, a token is made at start-up")
    token_file: Path | None = Field(
        default=None, description="a file of NAME:TOKEN[:read] lines, read at start-up (keeps "
                                  "tokens out of the environment and the process list)")
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Host header names accepted besides the bound address, localhost, "
                    "127.0.0.1 and [::1] (the name users type, or a reverse proxy's); "
                    "'*' accepts any")
    allowed_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="origins (scheme://host[:port]) whose pages may change things besides "
                    "the server's own, e.g. a TLS proxy's https://lab.example")
    max_body_bytes: int = Field(default=1_000_000, ge=1_000,
                                description="largest request body; a larger one is a 413")
    max_name_length: int = Field(default=NAME_LENGTH_CEILING, ge=1, le=NAME_LENGTH_CEILING,
                                 description="longest job name")
    max_tags: int = Field(default=32, ge=0, le=TAGS_CEILING, description="most tags on a job")
    max_tag_length: int = Field(default=64, ge=1, le=TAG_LENGTH_CEILING,
                                description="longest tag")
    max_config_bytes: int = Field(default=16_384, ge=256,
                                  description="largest job config (as JSON); the jobs list "
                                              "carries every listed job's config")
    max_queued_jobs: int = Field(default=1000, ge=1,
                                 description="jobs queued at once in all; beyond, a 429")
    max_queued_jobs_per_user: int = Field(default=500, ge=1,
                                          description="jobs one user may have queued at once")
    submission_rate_limit: str = Field(
        default="120/minute",
        description="job submissions one client may make, in the notation of the limits "
                    "package ('120/minute', '10/second; 1000/hour')")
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

    @field_validator("data_roots", mode="before")
    @classmethod
    def _split_data_roots(cls, value: object) -> object:
        # The environment gives one string, colon-separated like PATH.
        if isinstance(value, str):
            return [part for part in value.split(":") if part]
        return value

    @field_validator("tokens", mode="before")
    @classmethod
    def _parse_tokens(cls, value: object) -> object:
        if isinstance(value, str):
            return parse_token_entries(value)
        if isinstance(value, list):
            return [parse_token_entries(item)[0] if isinstance(item, str) else item
                    for item in value]
        return value

    _split_hosts = field_validator("allowed_hosts", "allowed_origins",
                                   mode="before")(_comma_separated)

    @field_validator("allowed_origins")
    @classmethod
    def _origins_are_bare(cls, value: list[str]) -> list[str]:
        for origin in value:
            if "://" not in origin or origin.rstrip("/").count("/") > 2:
                raise ValueError(f"{origin!r} is not an origin (scheme://host[:port])")
        return [origin.rstrip("/").lower() for origin in value]

    @field_validator("submission_rate_limit")
    @classmethod
    def _rate_is_parsable(cls, value: str) -> str:
        from limits import parse_many

        try:
            parse_many(value)
        except ValueError:
            raise ValueError(f"{value!r} is not a rate such as '120/minute'") from None
        return value

    def serving_problem(self) -> str | None:
        """Why this server may not serve as configured, in one line, or None: bound beyond
        loopback, it needs a token (checked when serving, not on every reading of the
        settings: a job's worker reads them too)."""
        if is_loopback(self.host):
            return None
        if not self.auth:
            return (f"auth: a server bound to {self.host} (beyond loopback) always requires "
                    f"a token; drop --no-auth / REPRDICE_AUTH=0")
        if not self.tokens and self.token_file is None:
            return (f"host {self.host} is beyond loopback, so the server needs a token first: "
                    f"set REPRDICE_TOKENS=NAME:TOKEN (or --token-file FILE with NAME:TOKEN "
                    f"lines); make a token with {MAKE_A_TOKEN}")
        return None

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

    def allowed_roots(self) -> list[Path]:
        """The directories a job config's paths must resolve inside (symlinks resolved):
        the runs directory first, then the configured data roots."""
        return [root.expanduser().resolve() for root in (self.runs_dir, *self.data_roots)]

    def job_dir(self, job_id: int) -> Path:
        return self.jobs_dir / str(job_id)


@functools.cache
def get_settings() -> Settings:
    return Settings()
