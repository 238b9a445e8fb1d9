"""The reference returns of the normalised score: the shipped experts' manifest.

``reprdice/experts/manifest.json`` records, for each task, the 20-episode mean and std
return of the shipped expert, medium and uniform random policies and where their weights
came from; ``python -m reprdice.experts.build`` writes it. Evaluation reads it here, below
the experts package, so that the package that builds the experts can use the evaluation
protocol without an import circle.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

MANIFEST_PATH = Path(__file__).resolve().parent.parent / "experts" / "manifest.json"


@functools.cache
def manifest() -> dict[str, Any]:
    """Task -> quality -> {mean, std, episodes, ...}; empty when nothing is shipped yet."""
    if not MANIFEST_PATH.exists():
        return {}
    return json.loads(MANIFEST_PATH.read_text())


def normalized_score(task: str, episode_return: float) -> float | None:
    """100 (R - R_random) / (R_expert - R_random) with the manifest's mean returns; None
    when the task has no expert or random reference."""
    entry = manifest().get(task)
    if not entry or "expert" not in entry or "random" not in entry:
        return None
    expert, random = entry["expert"]["mean"], entry["random"]["mean"]
    return 100.0 * (episode_return - random) / (expert - random)
