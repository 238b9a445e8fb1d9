"""A cache of serialised job-list responses.

The runs table is polled by every open dashboard, and its answer changes only when a job
does; so a list answer is kept, as bytes, until the jobs table changes. A change is noticed
by a cheap version query (row count and newest ``updated_at``), run at most every
``check_every_s`` seconds, and at once after a change made through this server.
"""

from __future__ import annotations

import threading
import time
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.storage.models import Job


class JobListCache:
    def __init__(self, sessions: sessionmaker[Session], check_every_s: float = 0.25,
                 max_entries: int = 256) -> None:
        self.sessions, self.check_every_s, self.max_entries = sessions, check_every_s, max_entries
        self._lock = threading.Lock()
        self._entries: dict[str, bytes] = {}
        self._version: tuple | None = None
        self._checked_at = 0.0

    def invalidate(self) -> None:
        with self._lock:
            self._checked_at = 0.0

    def _current_version(self) -> tuple:
        with self.sessions() as session:
            return tuple(session.execute(select(func.count(Job.id), func.max(Job.updated_at))).one())

    def lookup(self, key: str) -> bytes | None:
        """The cached answer for ``key`` if the jobs table has not changed since."""
        now = time.monotonic()
        with self._lock:
            stale = now - self._checked_at >= self.check_every_s
        if stale:
            version = self._current_version()
            with self._lock:
                self._checked_at = now
                if version != self._version:
                    self._version, self._entries = version, {}
        with self._lock:
            return self._entries.get(key)

    def store(self, key: str, body: bytes) -> None:
        with self._lock:
            if len(self._entries) >= self.max_entries:
                self._entries.clear()
            self._entries[key] = body
