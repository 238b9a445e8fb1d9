"""The executor protocol: start a job's worker, ask whether it ended, stop it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol


# Exit code for a job whose process is gone but whose end this executor did not see (it was
# started by an earlier server): success is then read off what the worker recorded.
UNKNOWN_EXIT = -255
# Exit code for a job the executor gave up starting (a cluster that never found room for it);
# ``Executor.failure`` says why.
NEVER_STARTED = -254


@dataclass(frozen=True)
class LaunchSpec:
    job_id: int
    argv: list[str]
    """The worker command, e.g. ``python -m app.jobs.worker JOB_ID``."""
    log_path: Path
    """Where the job's stdout and stderr go."""
    env: dict[str, str] = field(default_factory=dict)
    """Variables added to the worker's environment (database URL, runs dir, threads)."""
    cwd: Path | None = None


class Executor(Protocol):
    name: str
    """Stored on the job row, so a restarted server knows who ran it."""

    def start(self, spec: LaunchSpec) -> str:
        """Start the job, or queue it where the executor has a queue of its own; returns a
        handle that :meth:`poll` and :meth:`cancel` accept."""
        ...

    def poll(self, handle: str) -> int | None:
        """The exit code once the job has ended, None while it runs (or waits to)."""
        ...

    def failure(self, handle: str) -> str | None:
        """Why the job never started, once :meth:`poll` has returned NEVER_STARTED."""
        ...

    def cancel(self, handle: str) -> None:
        """End the job and everything it started; idempotent."""
        ...

    def shutdown(self) -> None:
        """Stop every job still running (server shutdown)."""
        ...
