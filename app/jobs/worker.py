"""``python -m app.jobs.worker JOB_ID``: the process a job runs in.

Reads the job from the database named by ``REPRDICE_DATABASE_URL``, runs its kind's runner
with a database metric sink, and records the result (and ``exit_code`` 0) itself before
exiting, so success is known even if the server that started it is gone. Any error is
printed to the job's log with its traceback and stored as the job's ``error``.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import traceback
from pathlib import Path

from sqlalchemy import update

from app.jobs.scheduler import LOG_NAME
from app.jobs.sink import DatabaseSink
from app.settings import get_settings
from app.storage.engine import check_schema, make_engine
from app.storage.metric_store import delete_job_metrics
from app.storage.models import Job, utcnow
from reprdice.training.loop import INLINE_REPRESENTATION


def _prepare_dir(job_dir: Path, engine, job_id: int) -> None:
    """A retried job resumes from its checkpoint when it has one, or from the inline
    pre-training it had begun (``representation/``, the library resumes or reuses it);
    otherwise it starts over in an emptied directory (the library refuses a directory that
    already holds a run), keeping only the log, which every attempt appends to."""
    job_dir.mkdir(parents=True, exist_ok=True)
    if (job_dir / "checkpoint.pt").exists() or (job_dir / INLINE_REPRESENTATION).is_dir():
        return
    for path in job_dir.iterdir():
        if path.name == LOG_NAME:
            continue
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    with engine.begin() as connection:
        delete_job_metrics(connection, job_id)


def _interrupt(_signum, _frame) -> None:
    # A cancel (SIGTERM) ends the job like Ctrl-C, so finally blocks flush and close.
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    job_id = int(argv[0])
    signal.signal(signal.SIGTERM, _interrupt)
    import torch

    torch.set_num_threads(int(os.environ.get("REPRDICE_WORKER_THREADS", "1")))
    from app.jobs.runners import RUNNERS

    settings = get_settings()
    engine = make_engine(settings.resolved_database_url)
    try:
        check_schema(engine)
    except RuntimeError as error:
        print(f"reprdice job {job_id}: {error}", file=sys.stderr, flush=True)
        return 3
    with engine.connect() as connection:
        job = connection.execute(Job.__table__.select().where(Job.id == job_id)).first()
    if job is None:
        print(f"job {job_id} not found", file=sys.stderr)
        return 2
    job_dir = Path(job.run_dir)
    print(f"reprdice job {job_id}: {job.kind} {job.config}", flush=True)
    _prepare_dir(job_dir, engine, job_id)
    sink = DatabaseSink(engine, job_id)
    try:
        result = RUNNERS[job.kind](job_dir, dict(job.config), sink)
    except KeyboardInterrupt:
        sink.close()
        print("cancelled", flush=True)
        return 130
    except Exception as error:
        traceback.print_exc()
        sink.close()
        with engine.begin() as connection:
            connection.execute(update(Job).where(Job.id == job_id).values(
                error=f"{type(error).__name__}: {error}", updated_at=utcnow()))
        return 1
    sink.close()
    with engine.begin() as connection:
        connection.execute(update(Job).where(Job.id == job_id).values(
            result=result, exit_code=0, updated_at=utcnow()))
    print(f"reprdice job {job_id}: done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
