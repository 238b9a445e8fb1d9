"""Jobs on a Ray cluster: each job's worker process runs under a detached Ray actor that
started it, on whichever node has the CPUs (and GPUs) the job asks for.

The actor is named (``reprdice-job-<id>-<token>`` in the executor's namespace) and the name
is the job's handle, so after a crash the next server finds the jobs still running on an
external cluster by name (a clean shutdown cancels them, as the local pool does). The actor only starts the worker command, reports its exit code and ends
its process group on cancel; the worker itself talks to the database and writes into the
runs directory as a local job does. On a cluster of several machines both must therefore be
shared: PostgreSQL for the database (:class:`app.settings.Settings` refuses SQLite with a
cluster address) and a runs directory every node mounts at the same path. Every node runs
the same environment as the server (the image of ``docker/``), so ``python -m app.worker``
means the same thing everywhere.

With no address the executor starts a Ray instance on this machine, which ends with the
server; the database may then stay SQLite.
"""

from __future__ import annotations

import os
import sys
import threading
import uuid
from pathlib import Path
from typing import Any

from app.executors.base import UNKNOWN_EXIT, LaunchSpec
from app.executors.process_group import end_group, start_worker

# argv[0] of a launch spec that names the server's own interpreter is replaced by this
# token, and the actor puts back its node's interpreter: paths may differ between nodes.
THIS_NODES_PYTHON = "{python}"


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError("the Ray executor needs Ray: pip install 'reprdice[cluster]'") from None
    return ray


class _JobProcess:
    """The body of the Ray actor that owns one job's worker process."""

    def __init__(self, argv: list[str], log_path: str, env: dict[str, str],
                 cwd: str | None) -> None:
        if argv and argv[0] == THIS_NODES_PYTHON:
            argv = [sys.executable, *argv[1:]]
        # The server's working directory, where this node has it (a shared checkout or the
        # image's): relative paths in a job's config then mean what they do locally.
        if cwd is not None and not os.path.isdir(cwd):
            cwd = None
        self.process = start_worker(argv, Path(log_path), env, cwd)

    def node(self) -> dict[str, Any]:
        import ray

        return {"pid": self.process.pid, "node_id": ray.get_runtime_context().get_node_id()}

    def poll(self) -> int | None:
        return self.process.poll()

    def cancel(self, grace_s: float) -> int | None:
        return end_group(self.process.pid, grace_s, self.process)


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None = None, namespace: str = "reprdice",
                 cpus_per_job: float = 1.0, gpus_per_job: float = 0.0,
                 kill_grace_s: float = 5.0, local_cpus: int | None = None,
                 start_timeout_s: float = 120.0) -> None:
        """``address``: an existing cluster (its head's "HOST:PORT", or "auto" on one of
        its nodes), or None to start Ray on this machine (with ``local_cpus`` CPUs, default
        all). A job that no node can take within ``start_timeout_s`` fails to start."""
        self._ray = _import_ray()
        self.address, self.namespace = address, namespace
        self.cpus_per_job, self.gpus_per_job = cpus_per_job, gpus_per_job
        self.kill_grace_s, self.local_cpus = kill_grace_s, local_cpus
        self.start_timeout_s = start_timeout_s
        self._started: set[str] = set()
        self._lock = threading.Lock()
        self._connect()
        self._actor_class = self._ray.remote(_JobProcess)

    def _connect(self) -> None:
        """Join the cluster (or start Ray here) now, so that a wrong address fails at
        start-up rather than at the first job. Do this on the main thread: a Ray instance
        started from another thread leaves its agent processes running after
        ``ray.shutdown()`` (seen with Ray 2.61)."""
        ray = self._ray
        if ray.is_initialized():
            return
        options: dict[str, Any] = {"namespace": self.namespace, "log_to_driver": False}
        if self.address:
            options["address"] = self.address
        else:
            options.update(include_dashboard=False, num_cpus=self.local_cpus,
                           object_store_memory=80 * 1024 * 1024)
        try:
            ray.init(**options)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise RuntimeError(f"ray_address {self.address!r}: could not join the Ray "
                               f"cluster: {error}") from error

    def _actor(self, handle: str) -> Any | None:
        try:
            return self._ray.get_actor(handle, namespace=self.namespace)
        except ValueError:  # no such actor: it ended, or its node or cluster went away
            return None

    def start(self, spec: LaunchSpec) -> str:
        ray = self._ray
        argv = list(spec.argv)
        if argv and argv[0] == sys.executable:
            argv[0] = THIS_NODES_PYTHON
        handle = f"reprdice-job-{spec.job_id}-{uuid.uuid4().hex[:8]}"
        actor = self._actor_class.options(
            name=handle, namespace=self.namespace, lifetime="detached",
            num_cpus=self.cpus_per_job, num_gpus=self.gpus_per_job,
            max_restarts=0).remote(argv, str(spec.log_path), spec.env,
                                   str(spec.cwd or Path.cwd()))
        try:
            # Returns once a node had the resources and the worker process exists.
            ray.get(actor.node.remote(), timeout=self.start_timeout_s)
        except ray.exceptions.GetTimeoutError:
            ray.kill(actor)
            raise OSError(f"no Ray node had {self.cpus_per_job:g} CPUs and "
                          f"{self.gpus_per_job:g} GPUs free for "
                          f"{self.start_timeout_s:g} s") from None
        except ray.exceptions.RayError as error:  # the worker command could not start
            ray.kill(actor)
            raise OSError(f"Ray could not start the job: {error}") from error
        with self._lock:
            self._started.add(handle)
        return handle

    def poll(self, handle: str) -> int | None:
        actor = self._actor(handle)
        if actor is None:
            return UNKNOWN_EXIT
        ray = self._ray
        try:
            code = ray.get(actor.poll.remote())
        except ray.exceptions.RayActorError:
            return UNKNOWN_EXIT
        if code is not None:
            self._release(handle, actor)
        return code

    def cancel(self, handle: str) -> None:
        actor = self._actor(handle)
        if actor is None:
            return
        ray = self._ray
        try:
            ray.get(actor.cancel.remote(self.kill_grace_s))
        except ray.exceptions.RayActorError:
            pass
        self._release(handle, actor)

    def _release(self, handle: str, actor: Any) -> None:
        self._ray.kill(actor)
        with self._lock:
            self._started.discard(handle)

    def shutdown(self) -> None:
        """Stop this server's running jobs; a Ray instance this executor started ends too."""
        with self._lock:
            handles = list(self._started)
        for handle in handles:
            self.cancel(handle)
        if not self.address:
            self._ray.shutdown()

    def node_of(self, handle: str) -> dict[str, Any] | None:
        """The worker's pid and the Ray node it runs on, or None once the job has ended."""
        actor = self._actor(handle)
        return None if actor is None else self._ray.get(actor.node.remote())

