"""The viser inspector the server starts on a loopback port (reached by browsers only
through the app's authenticated proxy, :mod:`app.api.routes.viewer`), and which job's
rollouts a browser's view of it shows.

There is no shared "loaded" rollout: each page opens the inspector at its job's own URL
(``/viewer/jobs/<id>/``) and gets a view of its own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.services.artifacts import list_artifacts
from app.settings import Settings
from app.storage.engine import session_scope
from app.storage.models import Job, JobStatus
from app.viewer.client_view import RolloutSource, episode_index

# Where the browser opens the inspector: the app's route that proxies it.
VIEWER_PATH = "/viewer/"


def job_viewer_path(job_id: int, episode: str | None = None) -> str:
    """The inspector's page for one job (and one of its episodes)."""
    return f"{VIEWER_PATH}jobs/{job_id}/" + (f"{episode}/" if episode else "")


class ViewerService:
    """Finds a job's rollouts (its own, else those of its newest render job) for the
    inspector's views."""

    def __init__(self, settings: Settings) -> None:
        from app.viewer.inspector import Inspector

        # Loopback only: browsers reach it through the app's authenticated /viewer/ proxy.
        self.inspector = Inspector("127.0.0.1", settings.viewer_port)
        self.port = self.inspector.port
        self.roots = settings.allowed_roots()

    def source_of(self, job: Job, session: Session, episode: str | None = None) -> RolloutSource:
        """The rollouts a view of ``job`` plays; FileNotFoundError when it has none."""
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
        first = None
        if episode is not None:
            first = next((name for name in rollouts if Path(name).stem == Path(episode).stem),
                         None)
            if first is None:
                raise FileNotFoundError(f"job {source.id} has no rollout {episode!r}")
        root = Path(source.run_dir)
        export_urls = {}
        for name in rollouts:
            export = root / Path(name).with_suffix(".html")
            export_urls[name] = (f"/api/jobs/{source.id}/artifacts/"
                                 f"{export.relative_to(root).as_posix()}"
                                 if export.exists() else None)
        return RolloutSource(label=f"job {source.id}", episodes=rollouts,
                             projection=root / "rollouts" / "projection.npz",
                             export_urls=export_urls, first=first)

    def describe(self, job: Job, session: Session, episode: str | None = None) -> dict[str, Any]:
        """What a page needs to embed a view of ``job``: its URL and the first episode's
        size (FileNotFoundError when there is nothing to show)."""
        from reprdice.evaluation.recording import Rollout

        source = self.source_of(job, session, episode)
        first = source.first or next(iter(source.episodes))
        points = None
        if source.projection is not None and source.projection.exists():
            with np.load(source.projection) as projection:
                points = int(len(projection["points"]))
        return {"port": self.port,
                "url": job_viewer_path(job.id, Path(episode).stem if episode else None),
                "loaded": f"{source.label} {Path(first).stem}",
                "frames": len(Rollout.load(source.episodes[first]).qpos), "points": points,
                "export_url": source.export_urls.get(first)}

    def open_view(self, sessions: sessionmaker[Session], job_id: int | None,
                  episode: str | None = None) -> str:
        """Register a view of job ``job_id`` (None: no run) for the next client; the
        upstream websocket path it connects on. A job without rollouts gets a view that
        says so, rather than a refused socket the client would retry for ever."""
        from app.services import jobs

        if job_id is None:
            return self.inspector.expect(None)
        with session_scope(sessions) as session:
            try:
                source = self.source_of(jobs.get_job(session, job_id), session, episode)
            except (jobs.NotFound, FileNotFoundError) as error:
                return self.inspector.expect(None, message=str(error))
        return self.inspector.expect(source)

    def state(self) -> dict[str, Any]:
        return {"port": self.port, "url": VIEWER_PATH, "loaded": None}

    def stop(self) -> None:
        self.inspector.stop()


def _rollouts(job: Job, roots: list[Path]) -> dict[str, Path]:
    found = [(name, path) for name, path, _size in list_artifacts(job, roots)
             if name.startswith("rollouts/episode_") and name.endswith(".npz")]
    return dict(sorted(found, key=lambda item: episode_index(item[0])))


def start_viewer(settings: Settings) -> ViewerService:
    return ViewerService(settings)
