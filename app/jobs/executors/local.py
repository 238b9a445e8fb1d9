"""Jobs as local processes, each the leader of its own session (process group), so a
cancel reaches the worker and every process it started (data loaders, ffmpeg)."""

from __future__ import annotations

import subprocess
import threading

from app.jobs.executors.base import UNKNOWN_EXIT, LaunchSpec
from app.jobs.executors.process_group import end_group, group_alive, start_worker


class LocalProcessExecutor:
    name = "local"

    def __init__(self, kill_grace_s: float = 5.0) -> None:
        self.kill_grace_s = kill_grace_s
        self._processes: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()

    def start(self, spec: LaunchSpec) -> str:
        process = start_worker(spec.argv, spec.log_path, spec.env, spec.cwd)
        handle = str(process.pid)
        with self._lock:
            self._processes[handle] = process
        return handle

    def poll(self, handle: str) -> int | None:
        with self._lock:
            process = self._processes.get(handle)
        if process is None:
            return None if group_alive(int(handle)) else UNKNOWN_EXIT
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
        end_group(int(handle), self.kill_grace_s, process)

    def shutdown(self) -> None:
        with self._lock:
            handles = list(self._processes)
        for handle in handles:
            self.cancel(handle)

