"""Where job processes run. The scheduler talks to one :class:`Executor`: the local
process pool by default, or a Ray cluster (:mod:`app.jobs.executors.ray_cluster`), which
implements the same protocol."""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.jobs.executors.base import NEVER_STARTED, UNKNOWN_EXIT, Executor, LaunchSpec
from app.jobs.executors.local import LocalProcessExecutor

if TYPE_CHECKING:
    from app.settings import Settings

__all__ = ["NEVER_STARTED", "UNKNOWN_EXIT", "Executor", "LaunchSpec", "LocalProcessExecutor",
           "make_executor"]


def make_executor(settings: Settings) -> Executor:
    """The executor that ``settings.executor`` names (Ray is imported only when chosen)."""
    if settings.executor == "ray":
        from app.jobs.executors.ray_cluster import RayExecutor

        return RayExecutor(address=settings.ray_address, namespace=settings.ray_namespace,
                           cpus_per_job=settings.ray_cpus_per_job,
                           gpus_per_job=settings.ray_gpus_per_job,
                           start_timeout_s=settings.ray_start_timeout_s)
    return LocalProcessExecutor()
