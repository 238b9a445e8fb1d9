"""Signals to a job's process group (a job's worker leads its own session), shared by the
executors: wherever the worker runs, cancel ends it and everything it started."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def start_worker(argv: list[str], log_path: Path, env: dict[str, str],
                 cwd: Path | str | None = None) -> subprocess.Popen:
    """Start a job's worker as the leader of a new session, stdout and stderr appended to
    ``log_path``, with ``env`` added to this process's environment."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab", buffering=0) as log:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, env={**os.environ, **env}, cwd=cwd,
                                start_new_session=True)


def signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def end_group(pgid: int, grace_s: float, process: subprocess.Popen | None = None) -> int | None:
    """SIGTERM the group, wait up to ``grace_s`` for it (and ``process``, the leader, when
    this process started it) to end, then SIGKILL what is left; the leader's exit code."""
    signal_group(pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        if (process is None or process.poll() is not None) and not group_alive(pgid):
            break
        time.sleep(0.05)
    signal_group(pgid, signal.SIGKILL)
    if process is None:
        return None
    try:
        return process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        return None
