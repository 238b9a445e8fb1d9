"""A job's files: everything in its directory plus the outputs it wrote elsewhere
(datasets go to the shared datasets directory so later jobs find them)."""

from __future__ import annotations

from pathlib import Path

from app.storage.models import Job

KINDS = {".pt": "checkpoint", ".npz": "dataset", ".mp4": "video", ".jsonl": "metrics",
         ".log": "log", ".json": "config", ".html": "export"}
MEDIA_TYPES = {".mp4": "video/mp4", ".json": "application/json", ".html": "text/html",
               ".jsonl": "application/x-ndjson", ".log": "text/plain"}


def artifact_kind(path: Path) -> str:
    if path.name == "policy.pt":
        return "policy"
    if path.suffix == ".npz" and path.parent.name == "rollouts":
        return "projection" if path.stem.startswith("projection") else "rollout"
    return KINDS.get(path.suffix, "other")


def media_type(path: Path) -> str:
    """The Content-Type a download of the file is served with."""
    return MEDIA_TYPES.get(path.suffix, "application/octet-stream")


def list_artifacts(job: Job) -> list[tuple[str, Path]]:
    """``(name, absolute path)`` of every file; names are what the download URL takes."""
    root = Path(job.run_dir)
    found: list[tuple[str, Path]] = []
    if root.is_dir():
        for path in sorted(root.rglob("*")):
            if path.is_file() and not path.name.startswith("."):
                found.append((path.relative_to(root).as_posix(), path))
    for output in (job.result or {}).get("outputs", []):
        path = Path(output)
        if path.is_file() and not _inside(path, root):
            found.append((f"outputs/{path.name}", path))
    return found


def resolve_artifact(job: Job, name: str) -> Path:
    """The file a download name refers to; never a path outside the job's own files."""
    for artifact_name, path in list_artifacts(job):
        if artifact_name == name:
            return path
    raise FileNotFoundError(name)


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True
