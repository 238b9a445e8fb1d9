"""A job's files: everything in its directory plus the outputs it wrote elsewhere
(datasets go to the shared datasets directory so later jobs find them).

Only regular files count: a symbolic link, to a file or a directory, is never listed nor
followed, so a link planted in a job directory (to /etc/passwd, say) serves nothing; and
every file must lie, symlinks resolved, inside the job directory or, for outputs, inside
the runs directory or a data root.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Sequence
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


def list_artifacts(job: Job, roots: Sequence[Path]) -> list[tuple[str, Path, int]]:
    """``(name, absolute path, size)`` of every file; names are what the download URL
    takes. ``roots``: where outputs written outside the job directory may lie
    (``Settings.allowed_roots()``)."""
    root = Path(job.run_dir)
    found: list[tuple[str, Path, int]] = []
    if job.run_dir and _inside_any(root, roots) and not root.is_symlink() and root.is_dir():
        real_root = root.resolve()
        for directory, subdirectories, files in os.walk(root, followlinks=False):
            subdirectories[:] = sorted(d for d in subdirectories
                                       if not (Path(directory) / d).is_symlink())
            for name in sorted(files):
                path = Path(directory) / name
                size = _regular_file_size(path)
                if size is None or name.startswith(".") or not _inside(path, real_root):
                    continue
                found.append((path.relative_to(root).as_posix(), path, size))
        found.sort(key=lambda item: item[0])
    for output in (job.result or {}).get("outputs", []):
        path = Path(output)
        size = _regular_file_size(path)
        if size is not None and not _inside(path, root) and _inside_any(path, roots):
            found.append((f"outputs/{path.name}", path, size))
    return found


def resolve_artifact(job: Job, name: str, roots: Sequence[Path]) -> Path:
    """The file a download name refers to; never a path outside the job's own files."""
    for artifact_name, path, _size in list_artifacts(job, roots):
        if artifact_name == name:
            return path
    raise FileNotFoundError(name)


def _regular_file_size(path: Path) -> int | None:
    """The size of a regular file that is no symbolic link, else None."""
    try:
        info = path.lstat()
    except (OSError, ValueError):
        return None
    return info.st_size if stat.S_ISREG(info.st_mode) else None


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
    except (ValueError, OSError):
        return False
    return True


def _inside_any(path: Path, roots: Sequence[Path]) -> bool:
    return any(_inside(path, root) for root in roots)
