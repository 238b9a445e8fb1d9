"""The viser inspector the server starts on a loopback port (reached by browsers only
through the app's authenticated proxy, :mod:`app.api.routes.viewer`), and which job's
rollout it shows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.services.artifacts import list_artifacts
from app.settings import Settings
from app.storage.models import Job, JobStatus


# Where the browser opens the inspector: the app's route that proxies it.
VIEWER_PATH = "/viewer/"


class ViewerService:
    """Finds a job's rollout (its own, else that of its newest render job) and loads it."""

    def __init__(self, settings: Settings) -> None:
        from app.viewer.inspector import Inspector

        # Loopback only: browsers reach it through the app's authenticated /viewer/ proxy.
        self.inspector = Inspector("127.0.0.1", settings.viewer_port)
        self.port = self.inspector.port
        self.roots = settings.allowed_roots()

    def load_job(self, job: Job, session: Session, rollout: str | None = None) -> None:
        source = job
        rollouts = _rollouts(job, self.roots)
        if not rollouts:
            child = session.scalars(select(Job).where(
                Job.parent_id == job.id, Job.kind == "evaluate",
                Job.status == JobStatus.SUCCEEDED).order_by(Job.id.desc()).limit(1)).first()
            if child is not None:
                source, rollouts = child, _rollouts(child, self.roots)
        if not rollouts:
            raise FileNotFoundError(f"job {job.id} has no recorded rollout; run an evaluate job")
        name = rollout or next(iter(rollouts))
        if name not in rollouts:
            raise FileNotFoundError(f"job {source.id} has no rollout {name!r}")
        root = Path(source.run_dir)
        export = root / Path(name).with_suffix(".html")
        self.inspector.load(rollouts[name], root / "rollouts" / "projection.npz",
                            label=f"job {source.id} {Path(name).stem}",
                            export_url=(f"/api/jobs/{source.id}/artifacts/"
                                        f"{export.relative_to(root).as_posix()}"
                                        if export.exists() else None))

    def state(self) -> dict[str, Any]:
        return {**self.inspector.state(), "url": VIEWER_PATH}

    def stop(self) -> None:
        self.inspector.stop()


def _rollouts(job: Job, roots: list[Path]) -> dict[str, Path]:
    return {name: path for name, path, _size in list_artifacts(job, roots)
            if name.startswith("rollouts/episode_") and name.endswith(".npz")}


def start_viewer(settings: Settings) -> ViewerService:
    return ViewerService(settings)
