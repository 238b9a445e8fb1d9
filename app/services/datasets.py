"""Datasets and pretrained representations the server can see on disk."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.settings import Settings
from app.storage.models import Job, JobStatus


def _describe(path: Path) -> dict[str, Any]:
    from reprdice.data import read_metadata

    try:
        meta = read_metadata(path)
    except (ValueError, OSError):
        meta = {}
    returns = meta.get("episode_returns") or []
    return {"path": str(path), "name": path.name, "task": meta.get("task"),
            "source": meta.get("source_policy") or meta.get("source"),
            "episodes": meta.get("num_episodes"), "transitions": meta.get("num_transitions"),
            "return_mean": float(np.mean(returns)) if returns else None,
            "return_std": float(np.std(returns)) if returns else None,
            "size": path.stat().st_size, "metadata": meta}


def dataset_paths(settings: Settings) -> list[Path]:
    root = settings.datasets_dir
    return sorted(root.rglob("*.npz")) if root.is_dir() else []


def list_datasets(settings: Settings) -> list[dict[str, Any]]:
    return [{k: v for k, v in _describe(p).items() if k != "metadata"}
            for p in dataset_paths(settings)]


def dataset_detail(settings: Settings, path: str) -> dict[str, Any]:
    """Statistics of one dataset under the datasets directory (other paths are refused)."""
    try:
        wanted = Path(path).resolve()
    except (OSError, ValueError):  # not a path at all (a NUL byte, a loop of links)
        raise FileNotFoundError(path) from None
    for candidate in dataset_paths(settings):
        if candidate.resolve() == wanted:
            info = _describe(candidate)
            with np.load(candidate) as arrays:
                lengths = arrays["episode_lengths"].astype(int).tolist()
            info["episode_lengths"] = lengths
            info["episode_returns"] = [float(r) for r in info["metadata"].get("episode_returns", [])]
            info["metadata"] = {k: v for k, v in info["metadata"].items() if k != "episode_returns"}
            return info
    raise FileNotFoundError(path)


def list_representations(session: Session, settings: Settings) -> list[dict[str, Any]]:
    """Directories of succeeded pretrain jobs, and any under RUNS_DIR/representations."""
    items = []
    jobs = session.scalars(select(Job).where(Job.kind == "pretrain",
                                             Job.status == JobStatus.SUCCEEDED)
                           .order_by(Job.id.desc())).all()
    for job in jobs:
        items.append(_representation(Path(job.run_dir), job.id, job.task, job.finished_at))
    root = settings.runs_dir / "representations"
    if root.is_dir():
        for path in sorted(p for p in root.iterdir() if p.is_dir()):
            created = datetime.fromtimestamp(path.stat().st_mtime, timezone.utc)
            items.append(_representation(path, None, None, created))
    return items


def _representation(path: Path, job_id: int | None, task: str | None,
                    created: datetime | None) -> dict[str, Any]:
    files = sorted(p.name for p in path.iterdir() if p.is_file()) if path.is_dir() else []
    return {"path": str(path), "name": path.name if job_id is None else f"job {job_id}",
            "job_id": job_id, "task": task, "created_at": created, "files": files}
