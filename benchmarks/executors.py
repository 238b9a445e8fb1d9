"""Benchmark of the job executors: what starting, following and cancelling a job costs on a
Ray cluster, against the local process pool in the same run.

    python benchmarks/executors.py                 # a one-node Ray head started here
    python benchmarks/executors.py --address HOST:6379   # an existing cluster
    python benchmarks/executors.py --jobs 5        # fewer jobs (a smoke test)

Each executor runs the same jobs, one at a time: a worker command that is a bare Python
interpreter printing one line, so what is measured is the executor, not the work. Per job:

  * start: the ``start`` call (Ray's returns once it has the request; the worker starts
    after it);
  * start to end seen: from ``start`` until ``poll`` first returns the exit code (polled
    every 10 ms; the scheduler polls every 250 ms by default);
  * poll: one ``poll`` of a running job (the scheduler's steady cost per job and tick);
  * cancel: ``cancel`` of a running job, until its process group is gone.
Poll and cancel are measured once the worker has printed that it runs.

It prints the median and the 90th percentile of each, and Ray's median over the local one.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import secrets
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.jobs.executors import LaunchSpec, LocalProcessExecutor  # noqa: E402


def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def write_ray_token(directory: Path) -> Path:
    """A new Ray authentication token (256 random bits, hex) in ``directory/auth_token``,
    readable by its owner only: the shared secret of a cluster started with token
    authentication, which every node and client must read (``RAY_AUTH_TOKEN_PATH``)."""
    path = directory / "auth_token"
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as token_file:
        token_file.write(secrets.token_hex(32))
    return path


def start_ray_head(temp_dir: Path) -> tuple[subprocess.Popen, str, dict[str, str]]:
    """A one-node Ray cluster with 2 CPUs and token authentication on, its files in
    ``temp_dir``: the head process (leader of its own process group, which holds all of
    the cluster's processes), its address, and the environment a client needs to join it
    (``RAY_AUTH_MODE=token`` and the token's path). Killing the group ends the cluster."""
    port = free_port()
    log = temp_dir / "head.log"
    auth_env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(write_ray_token(temp_dir))}
    with open(log, "wb") as output:  # the head keeps its own copy of the descriptor
        head = subprocess.Popen(
            [str(Path(sys.executable).with_name("ray")), "start", "--head", "--port", str(port),
             "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats",
             # Jobs pass no objects through Ray: a small store, whatever /dev/shm holds.
             "--object-store-memory", str(100 * 1024 ** 2), "--temp-dir", str(temp_dir),
             "--block"],
            stdout=output, stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, **auth_env})
    deadline = time.monotonic() + 120
    while b"Ray runtime started" not in log.read_bytes():
        if head.poll() is not None or time.monotonic() > deadline:
            # Whatever the head started is in its process group: none of it outlives this.
            with contextlib.suppress(ProcessLookupError):
                os.killpg(head.pid, signal.SIGKILL)
            raise SystemExit(f"the Ray head did not start:\n{log.read_text()[-2000:]}")
        time.sleep(0.2)
    return head, f"127.0.0.1:{port}", auth_env


def measure(executor, root: Path, jobs: int) -> dict[str, list[float]]:
    quick = [sys.executable, "-c", "print('done')"]
    sleeper = [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"]
    times: dict[str, list[float]] = {"start": [], "start to end seen": [], "poll": [],
                                     "cancel": []}
    for i in range(jobs):
        spec = LaunchSpec(job_id=i, argv=quick, log_path=root / executor.name / f"{i}.log")
        began = time.perf_counter()
        handle = executor.start(spec)
        times["start"].append(time.perf_counter() - began)
        while executor.poll(handle) is None:
            time.sleep(0.01)
        times["start to end seen"].append(time.perf_counter() - began)

        spec = LaunchSpec(job_id=jobs + i, argv=sleeper,
                          log_path=root / executor.name / f"s{i}.log")
        handle = executor.start(spec)
        # Poll and cancel a worker that runs, not one still waiting for its node.
        while not (spec.log_path.exists() and b"up" in spec.log_path.read_bytes()):
            time.sleep(0.01)
        began = time.perf_counter()
        assert executor.poll(handle) is None
        times["poll"].append(time.perf_counter() - began)
        began = time.perf_counter()
        executor.cancel(handle)
        times["cancel"].append(time.perf_counter() - began)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=20, help="jobs per executor (default 20)")
    parser.add_argument("--address", default=None,
                        help="an existing Ray cluster (default: start a one-node head here)")
    options = parser.parse_args()
    if options.jobs < 1:
        parser.error("--jobs: must be at least 1")
    try:
        from app.jobs.executors.ray_cluster import RayExecutor
    except RuntimeError as error:
        raise SystemExit(str(error)) from None

    with tempfile.TemporaryDirectory(prefix="reprdice-executors-") as tmp:
        root = Path(tmp)
        head = None
        address = options.address
        if address is None:
            head, address, auth_env = start_ray_head(root)
            os.environ.update(auth_env)  # this process joins it as a client
        try:
            local = measure(LocalProcessExecutor(), root, options.jobs)
            ray_executor = RayExecutor(address=address, namespace="reprdice-benchmark")
            ray_times = measure(ray_executor, root, options.jobs)
            ray_executor.shutdown()
            import ray

            ray.shutdown()
        finally:
            if head is not None:
                os.killpg(head.pid, signal.SIGKILL)
                head.wait(timeout=60)

    print(f"\n{options.jobs} jobs per executor, one at a time; Ray at {address}"
          f"{' (one node started here)' if options.address is None else ''}")
    header = f"{'ms per job':20s}  {'local p50':>10s}  {'local p90':>10s}  {'Ray p50':>10s}  " \
             f"{'Ray p90':>10s}  {'Ray / local':>11s}"
    print(header)
    print("-" * len(header))
    for key in local:
        ours, base = np.asarray(ray_times[key]) * 1e3, np.asarray(local[key]) * 1e3
        print(f"{key:20s}  {statistics.median(base):10.1f}  {np.percentile(base, 90):10.1f}  "
              f"{statistics.median(ours):10.1f}  {np.percentile(ours, 90):10.1f}  "
              f"{statistics.median(ours) / statistics.median(base):11.1f}")


if __name__ == "__main__":
    main()
