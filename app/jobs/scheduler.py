"""The queue: starts queued jobs on the executor, up to ``workers`` at a time, in order of
submission (a job with ``after_id`` waits for that job to succeed), and records how each
ended. It runs as one thread in the server process and never does a job's work itself.
"""

from __future__ import annotations

import logging
import sys
import threading
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.jobs.executors import NEVER_STARTED, UNKNOWN_EXIT, Executor, LaunchSpec
from app.settings import Settings
from app.storage.engine import session_scope
from app.storage.models import Job, JobStatus, utcnow

log = logging.getLogger("reprdice.scheduler")

LOG_NAME = "job.log"
# The worker command every executor launches: ``python -m app.jobs.worker JOB_ID``.
WORKER_MODULE = "app.jobs.worker"


def log_path(job: Job) -> Path:
    return Path(job.run_dir) / LOG_NAME


def worker_env(settings: Settings) -> dict[str, str]:
    threads = str(settings.worker_threads)
    return {
        "REPRDICE_DATABASE_URL": settings.resolved_database_url,
        "REPRDICE_RUNS_DIR": str(settings.runs_dir.resolve()),
        "REPRDICE_DATA_ROOTS": ":".join(str(root) for root in settings.allowed_roots()[1:]),
        # Small networks: more threads only contend with the other jobs on the machine.
        "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads,
        "REPRDICE_WORKER_THREADS": threads,
        # Headless rendering without a display; EGL runs on Mesa's CPU driver.
        "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl",
        "PYTHONUNBUFFERED": "1",
    }


class Scheduler:
    def __init__(self, settings: Settings, sessions: sessionmaker[Session],
                 executor: Executor) -> None:
        self.settings, self.sessions, self.executor = settings, sessions, executor
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="reprdice-scheduler",
                                        daemon=True)
        self._thread.start()

    def stop(self, cancel_running: bool = True) -> None:
        """Stop the loop; with ``cancel_running`` end the running jobs too, recorded as
        cancelled (a retry resumes an imitation run from its last checkpoint)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        if cancel_running:
            with self._lock, session_scope(self.sessions) as session:
                for job in session.scalars(select(Job).where(Job.status == JobStatus.RUNNING)):
                    job.cancel_requested = True
                    job.error = "cancelled: the server shut down"
            self.executor.shutdown()
            self.tick()

    def wake(self) -> None:
        """Look at the queue now (a job was submitted or cancelled)."""
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # the loop must outlive a transient database error
                log.exception("scheduler tick failed")
            self._wake.wait(self.settings.poll_interval_s)
            self._wake.clear()

    # ------------------------------------------------------------------ one pass
    def tick(self) -> None:
        with self._lock, session_scope(self.sessions) as session:
            running = session.scalars(select(Job).where(Job.status == JobStatus.RUNNING)).all()
            still_running = 0
            for job in running:
                code = self.executor.poll(job.handle) if job.handle else -1
                if code is None:
                    still_running += 1
                elif code == NEVER_STARTED and not job.cancel_requested:
                    reason = self.executor.failure(job.handle) or "see the log"
                    self._end(job, JobStatus.FAILED, code=code, error=f"could not start: {reason}")
                else:
                    session.refresh(job)  # the worker may have written its error or result
                    self._finish(job, code)
            if self._stop.is_set():
                return
            queued = session.scalars(select(Job).where(Job.status == JobStatus.QUEUED)
                                     .order_by(Job.id)).all()
            for job in queued:
                if job.after_id is not None:
                    before = session.get(Job, job.after_id)
                    if before is not None and before.status in (JobStatus.FAILED,
                                                                JobStatus.CANCELLED):
                        self._end(job, JobStatus.FAILED,
                                  error=f"job {before.id} it waits for ended {before.status}")
                        continue
                    if before is not None and before.status != JobStatus.SUCCEEDED:
                        continue
                if still_running >= self.settings.workers:
                    break
                self._launch(job)
                still_running += 1

    def _launch(self, job: Job) -> None:
        spec = LaunchSpec(job_id=job.id, argv=[sys.executable, "-m", WORKER_MODULE, str(job.id)],
                          log_path=log_path(job), env=worker_env(self.settings))
        job.status, job.started_at, job.finished_at = JobStatus.RUNNING, utcnow(), None
        job.attempts += 1
        job.exit_code, job.error, job.executor = None, None, self.executor.name
        try:
            job.handle = self.executor.start(spec)
        except OSError as error:
            self._end(job, JobStatus.FAILED, error=f"could not start: {error}")

    def _finish(self, job: Job, code: int) -> None:
        if job.cancel_requested:
            self._end(job, JobStatus.CANCELLED, code=code)
        elif code == 0 or (code == UNKNOWN_EXIT and job.exit_code == 0):
            # UNKNOWN_EXIT: a job of an earlier server; its worker records success itself.
            self._end(job, JobStatus.SUCCEEDED, code=0)
        elif code == UNKNOWN_EXIT:
            self._end(job, JobStatus.FAILED, code=code, error=job.error or (
                "its process ended while no server watched it (a server restart); retry "
                "resumes from its last checkpoint"))
        else:
            self._end(job, JobStatus.FAILED, code=code,
                      error=job.error or f"worker exited with code {code}; see the log")

    @staticmethod
    def _end(job: Job, status: str, code: int | None = None, error: str | None = None) -> None:
        job.status, job.finished_at, job.handle = status, utcnow(), None
        if code is not None:
            job.exit_code = code
        if error is not None:
            job.error = error

    # ------------------------------------------------------------------ requests
    def cancel(self, job_id: int) -> None:
        """Cancel a queued or running job; returns once its processes are gone."""
        with self._lock, session_scope(self.sessions) as session:
            job = session.get(Job, job_id)
            if job is None or job.status in JobStatus.FINAL:
                return
            job.cancel_requested = True
            if job.status == JobStatus.QUEUED:
                self._end(job, JobStatus.CANCELLED)
                return
            handle = job.handle
        if handle:
            self.executor.cancel(handle)
        self.tick()
