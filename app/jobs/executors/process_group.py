"""Signals to a job's process group (a job's worker leads its own session), shared by the
executors: wherever the worker runs, cancel ends it and everything it started; and the
identity of a process (its start time), so that a pid recorded before a crash or a
reboot is never taken for a job's worker once another process holds it."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import time
from pathlib import Path


@functools.cache
def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return "unknown-boot"


def process_start_time(pid: int) -> str | None:
    """When the process that now holds ``pid`` started, as ``BOOT_ID/TICKS`` (this boot's
    id, then clock ticks since boot, from /proc); None when no process holds the pid (or
    /proc is not there to ask). Two processes that ever held one pid differ here."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (OSError, ValueError):
        return None
    # Field 22 is the start time; field 2, the command name, may itself hold spaces and
    # parentheses, so fields are counted from after its closing one (field 3 on).
    fields = stat.rpartition(")")[2].split()
    if len(fields) < 20:
        return None
    return f"{_boot_id()}/{fields[19]}"


def start_worker(argv: list[str], log_path: Path, env: dict[str, str],
                 cwd: Path | str | None = None) -> subprocess.Popen:
    """Start a job's worker as the leader of a new session, stdout and stderr appended to
    ``log_path``, with ``env`` added to this process's environment (less the tokens)."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    # A job needs the database, not the users' tokens.
    inherited = {k: v for k, v in os.environ.items() if k != "REPRDICE_TOKENS"}
    with open(log_path, "ab", buffering=0) as log:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, env={**inherited, **env}, cwd=cwd,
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
