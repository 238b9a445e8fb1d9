"""Jobs on a Ray cluster: each job's worker process runs under a detached Ray actor that
started it, on whichever node has the CPUs (and GPUs) the job asks for.

The actor is named (``reprdice-job-<id>-<token>`` in the executor's namespace) and the name
is the job's handle, so after a crash the next server finds the jobs still running on an
external cluster by name (a clean shutdown cancels them, as the local pool does). The actor
only starts the worker command, reports its exit code and ends its process group on
cancel; the worker itself talks to the database and writes into the runs directory as a
local job does. On a cluster of several machines both must therefore be
shared: PostgreSQL for the database (:class:`app.settings.Settings` refuses SQLite with a
cluster address) and a runs directory every node mounts at the same path. Every node runs
the same environment as the server (the image of ``docker/``), so
``python -m app.jobs.worker`` means the same thing everywhere.

With no address the executor starts a Ray instance on this machine, which ends with the
server; the database may then stay SQLite.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.jobs.executors.base import NEVER_STARTED, UNKNOWN_EXIT, LaunchSpec
from app.jobs.executors.process_group import end_group, start_worker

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


@dataclass(frozen=True)
class _Pending:
    """A job whose actor Ray has not placed on a node yet."""
    actor: Any
    started: Any
    """ObjectRef of the actor's first answer: ready once its worker process exists."""
    since: float
    log_path: Path


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None = None, namespace: str = "reprdice",
                 cpus_per_job: float = 1.0, gpus_per_job: float = 0.0,
                 kill_grace_s: float = 5.0, local_cpus: int | None = None,
                 start_timeout_s: float = 600.0) -> None:
        """``address``: an existing cluster (its head's "HOST:PORT", or "auto" on one of
        its nodes), or None to start Ray on this machine (with ``local_cpus`` CPUs, default
        all). A job that no node takes within ``start_timeout_s`` fails, never started."""
        self._ray = _import_ray()
        self.address, self.namespace = address, namespace
        self.cpus_per_job, self.gpus_per_job = cpus_per_job, gpus_per_job
        self.kill_grace_s, self.local_cpus = kill_grace_s, local_cpus
        self.start_timeout_s = start_timeout_s
        self._actors: dict[str, Any] = {}
        """The jobs this executor started and has not seen end, by handle."""
        self._pending: dict[str, _Pending] = {}
        self._failures: dict[str, str] = {}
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
        except ray.exceptions.AuthenticationError as error:
            # Ray >= 2.61 authenticates every client with the cluster's token by default.
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else ""
            raise RuntimeError(
                f"ray_address {self.address!r}: the cluster refused this server's token "
                f"({first_line}); put the cluster's token in RAY_AUTH_TOKEN, or its file's "
                f"path in RAY_AUTH_TOKEN_PATH (default ~/.ray/auth_token), on the server "
                f"and on every node") from error
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise RuntimeError(f"ray_address {self.address!r}: could not join the Ray "
                               f"cluster: {error}") from error

    def _actor(self, handle: str) -> Any | None:
        with self._lock:
            actor = self._actors.get(handle)
        if actor is not None:  # one of this executor's own: no lookup by name
            return actor
        try:
            return self._ray.get_actor(handle, namespace=self.namespace)
        except ValueError:  # no such actor: it ended, or its node or cluster went away
            return None

    def start(self, spec: LaunchSpec) -> str:
        """Ask Ray for the job's actor and return at once: the job then waits in Ray's own
        queue (an autoscaler may be adding a node) while the scheduler goes on."""
        argv = list(spec.argv)
        if argv and argv[0] == sys.executable:
            argv[0] = THIS_NODES_PYTHON
        handle = f"reprdice-job-{spec.job_id}-{uuid.uuid4().hex[:8]}"
        actor = self._actor_class.options(
            name=handle, namespace=self.namespace, lifetime="detached",
            num_cpus=self.cpus_per_job, num_gpus=self.gpus_per_job,
            max_restarts=0).remote(argv, str(spec.log_path), spec.env,
                                   str(spec.cwd or Path.cwd()))
        with self._lock:
            self._actors[handle] = actor
            self._pending[handle] = _Pending(actor, actor.node.remote(), time.monotonic(),
                                             spec.log_path)
        return handle

    def _start_state(self, handle: str) -> str:
        """"started" once the job's worker exists (or the job is not this executor's to
        start), "waiting" while it waits for a node, "given up" once this executor stopped
        waiting (``failure`` says why)."""
        with self._lock:
            pending = self._pending.get(handle)
        if pending is None:
            return "started"
        ray = self._ray
        ready, _ = ray.wait([pending.started], timeout=0)
        if not ready:
            if time.monotonic() - pending.since < self.start_timeout_s:
                return "waiting"
            reason = (f"no Ray node had {self.cpus_per_job:g} CPUs and {self.gpus_per_job:g} "
                      f"GPUs free for {self.start_timeout_s:g} s")
        else:
            try:
                ray.get(pending.started)
                with self._lock:
                    self._pending.pop(handle, None)  # from now on, polls ask the actor
                return "started"
            except ray.exceptions.RayError as error:  # e.g. the worker command failed
                reason = f"Ray could not start the worker: {str(error).strip().splitlines()[-1]}"
        self._forget_pending(handle, pending)
        with self._lock:
            self._failures[handle] = reason
        # The job's log is where its reader looks first.
        pending.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(pending.log_path, "a") as log:
            log.write(f"reprdice: could not start on Ray: {reason}\n")
        return "given up"

    def poll(self, handle: str) -> int | None:
        state = self._start_state(handle)
        if state != "started":
            return None if state == "waiting" else NEVER_STARTED
        actor = self._actor(handle)
        if actor is None:
            return UNKNOWN_EXIT
        ray = self._ray
        try:
            # A job of an earlier server may still wait for a node: then this times out.
            code = ray.get(actor.poll.remote(), timeout=2)
        except ray.exceptions.GetTimeoutError:
            return None
        except ray.exceptions.RayActorError:  # its node died, or someone killed it
            with self._lock:
                self._actors.pop(handle, None)
            return UNKNOWN_EXIT
        if code is not None:
            self._release(handle, actor)
        return code

    def failure(self, handle: str) -> str | None:
        with self._lock:
            return self._failures.pop(handle, None)

    def cancel(self, handle: str) -> None:
        if self._start_state(handle) == "waiting":  # no node yet, so no worker either
            with self._lock:
                pending = self._pending.get(handle)
            if pending is not None:
                self._forget_pending(handle, pending)
            return
        actor = self._actor(handle)
        if actor is None:
            return
        ray = self._ray
        try:
            ray.get(actor.cancel.remote(self.kill_grace_s))
        except ray.exceptions.RayActorError:
            pass
        self._release(handle, actor)

    def _forget_pending(self, handle: str, pending: _Pending) -> None:
        """Remove a job that never got a node: its actor holds no worker yet."""
        self._release(handle, pending.actor)
        with self._lock:
            self._pending.pop(handle, None)

    def _release(self, handle: str, actor: Any) -> None:
        self._ray.kill(actor)
        with self._lock:
            self._actors.pop(handle, None)

    def shutdown(self) -> None:
        """Stop this server's running jobs; a Ray instance this executor started ends too."""
        with self._lock:
            handles = list(self._actors)
        for handle in handles:
            self.cancel(handle)
        if not self.address:
            self._ray.shutdown()

    def node_of(self, handle: str) -> dict[str, Any] | None:
        """The worker's pid and the Ray node it runs on, or None once the job has ended."""
        actor = self._actor(handle)
        return None if actor is None else self._ray.get(actor.node.remote())

