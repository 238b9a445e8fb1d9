"""Where metrics go: a sink is anything with ``log(step, metrics)`` and ``close()``.

The library writes through this protocol only, so the CLI prints and appends JSONL while
the dashboard's worker writes to its database, and neither is imported here.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Protocol, TextIO

from reprdice.data.io import atomic_write


class MetricSink(Protocol):
    def log(self, step: int, metrics: Mapping[str, float]) -> None: ...

    def close(self) -> None: ...


def _finite_or_none(value: float) -> float | None:
    # JSON has no NaN/inf; a diverged metric is written as null rather than breaking readers.
    return value if math.isfinite(value) else None


class JsonlSink:
    """One JSON object a line: ``{"step": ..., <metric>: ...}``.

    ``resume_step`` drops records written after that step by an interrupted run, so a
    resumed run's file equals that of an uninterrupted one.
    """

    def __init__(self, path: str | os.PathLike, resume_step: int | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume_step is not None and self.path.exists():
            kept = [line for line in self.path.read_text().splitlines()
                    if line.strip() and json.loads(line)["step"] <= resume_step]
            # A new file in place of the old, never a half-rewritten one; a reader that
            # follows the file sees it replaced.
            atomic_write(self.path, lambda p: p.write_text("".join(line + "\n" for line in kept)))
        elif resume_step is None:
            self.path.write_text("")
        self._file: TextIO = self.path.open("a")

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        record = {"step": int(step), **{k: _finite_or_none(float(v)) for k, v in metrics.items()}}
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class ConsoleSink:
    """Prints evaluation results and, every ``every`` records, the training metrics."""

    def __init__(self, every: int = 1, write=print, keys: Iterable[str] | None = None) -> None:
        self.every, self.write, self.keys = every, write, set(keys) if keys else None
        self._count = 0

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        is_eval = any(k.startswith("eval/") for k in metrics)
        self._count += 1
        if not is_eval and self._count % self.every:
            return
        shown = {k: v for k, v in metrics.items() if self.keys is None or k in self.keys}
        text = "  ".join(f"{k}={v:.4g}" for k, v in shown.items())
        self.write(f"step {step:>8d}  {text}")

    def close(self) -> None:
        pass


class MultiSink:
    def __init__(self, *sinks: MetricSink) -> None:
        self.sinks = sinks

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        for sink in self.sinks:
            sink.log(step, metrics)

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


class MemorySink:
    """Keeps every record; for tests and notebooks."""

    def __init__(self) -> None:
        self.records: list[dict[str, float]] = []

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        self.records.append({"step": step, **{k: float(v) for k, v in metrics.items()}})

    def close(self) -> None:
        pass
