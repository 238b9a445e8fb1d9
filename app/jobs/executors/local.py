"""Jobs as local processes, each the leader of its own session (process group), so a
cancel reaches the worker and every process it started (data loaders, ffmpeg).

A job's handle is ``PID@START`` (:func:`process_start_time`). A server that restarts finds
the jobs of the one before it by handle, and follows or signals such an orphan only while
the process holding that pid started when the worker did (or, the worker gone, while
processes of its group remain: a pid is not handed out again while its group lives). A
pid another process holds now (after a reboot, or pids wrapping round) is the job's
worker no more: the job is taken as ended and nothing is signalled. Handles without a
start time (written before it was recorded) cannot be told apart, so are taken as ended.
"""

from __future__ import annotations

import subprocess
import threading

from app.jobs.executors.base import UNKNOWN_EXIT, LaunchSpec
from app.jobs.executors.process_group import (end_group, group_alive, process_start_time,
                                              start_worker)


def parse_handle(handle: str) -> tuple[int, str | None]:
    """``(pid, start time)`` of a handle; no start time in handles of earlier servers."""
    pid, _, started = handle.partition("@")
    return int(pid), started or None


def is_our_worker(handle: str) -> bool:
    """Whether the process group a handle names is still the job's own (see the module
    docstring)."""
    pid, started = parse_handle(handle)
    if started is None:
        return False
    now = process_start_time(pid)
    if now is None:  # the worker is gone; its children may still be running
        return group_alive(pid)
    return now == started


class LocalProcessExecutor:
    name = "local"

    def __init__(self, kill_grace_s: float = 5.0) -> None:
        self.kill_grace_s = kill_grace_s
        self._processes: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()

    def start(self, spec: LaunchSpec) -> str:
        process = start_worker(spec.argv, spec.log_path, spec.env, spec.cwd)
        # Read while this process holds the child unreaped: the pid cannot change hands.
        handle = f"{process.pid}@{process_start_time(process.pid) or ''}"
        with self._lock:
            self._processes[handle] = process
        return handle

    def poll(self, handle: str) -> int | None:
        with self._lock:
            process = self._processes.get(handle)
        if process is None:  # a worker of an earlier server
            return None if is_our_worker(handle) else UNKNOWN_EXIT
        code = process.poll()
        if code is not None:
            with self._lock:
                self._processes.pop(handle, None)
        return code

    def failure(self, handle: str) -> str | None:
        return None  # a local start either works or raises OSError at once

    def cancel(self, handle: str) -> None:
        with self._lock:
            process = self._processes.get(handle)
        if process is None and not is_our_worker(handle):
            return  # that pid is some other process's now: never signal it
        end_group(parse_handle(handle)[0], self.kill_grace_s, process)

    def shutdown(self) -> None:
        with self._lock:
            handles = list(self._processes)
        for handle in handles:
            self.cancel(handle)

