"""What a job does, by kind: each runner calls the library (never re-implements it) with
the job's config, writes into the job's directory and returns the job's result.

Runners run inside the worker process (``python -m app.jobs.worker``), never in the server.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.jobs.sink import DatabaseSink
from reprdice.training.sinks import MetricSink

Runner = Callable[[Path, dict[str, Any], MetricSink], dict[str, Any]]


def run_collect(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from app.jobs.kinds import env_options
    from reprdice.data import save_dataset
    from reprdice.experts.collect import collect, default_dataset_path, default_episodes

    episodes = config["episodes"] or default_episodes(config["task"], config["quality"])
    options = env_options(config)
    actions = config.get("actions")  # absent from jobs queued before the field existed
    dataset = collect(config["task"], config["quality"], episodes, config["seed"], progress=True,
                      env_options=options, actions=actions)
    out = default_dataset_path(config["task"], config["quality"], episodes, config["seed"],
                               options.get("dynamics"), actions)
    save_dataset(dataset, out)
    returns = dataset.episode_returns
    for index, (episode_return, length) in enumerate(zip(returns, dataset.episode_lengths, strict=True)):
        sink.log(index + 1, {"collect/episode_return": float(episode_return),
                             "collect/episode_length": float(length)})
    return {"outputs": [str(out)], "episodes": dataset.num_episodes,
            "transitions": dataset.num_transitions, "return_mean": float(returns.mean()),
            "return_std": float(returns.std())}


def run_imitate(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from reprdice.training import RunConfig, train

    from app.jobs.kinds import env_options

    fields = dict(config)
    fields["aux_datasets"] = tuple(fields["aux_datasets"])
    fields["env_options"] = env_options(fields)
    fields.pop("dynamics", None)
    # An inline pre-training's points are stored with the job's, under their own step axis
    # (its updates), which the job's progress (imitation updates) must not count.
    pretrain_sink = sink.without_progress() if isinstance(sink, DatabaseSink) else None
    summary = train(RunConfig(out=str(job_dir), **fields), sink=sink, progress=True,
                    pretrain_sink=pretrain_sink)
    return {**summary, "outputs": [str(job_dir / "policy.pt")]}


def run_pretrain(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    """Runs ``reprdice pretrain`` with the job's options; its metrics.jsonl is followed
    into the database while it runs."""
    from reprdice.cli import main

    argv = ["pretrain", *config_to_argv("pretrain", config), "--out", str(job_dir)]
    follower = JsonlFollower(job_dir / "metrics.jsonl", sink)
    follower.start()
    try:
        code = main(argv)
    finally:
        follower.stop()
    if code != 0:
        raise RuntimeError(f"reprdice pretrain exited with code {code}")
    summary_path = job_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return {**summary, "outputs": [str(job_dir)]}


def run_evaluate(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    """Score a policy, record episodes as replayable rollouts with an MP4 video each,
    project features of expert, auxiliary and policy states for the inspector, and export
    the first rollout as a standalone HTML page."""
    from app.jobs.kinds import env_options
    from app.viewer.export import export_html
    from app.viewer.projections import project_features
    from app.viewer.rendering import render_video
    from reprdice.cli import load_any_policy
    from reprdice.evaluation.protocol import EVAL_SEED_OFFSET, evaluate
    from reprdice.evaluation.recording import record_rollout

    task, source = config["task"], config["policy"]
    options = env_options(config)
    policy = load_any_policy(task, source)
    deterministic = source != "random"
    scored = evaluate(policy, task, config["episodes"], seed=config["seed"],
                      deterministic=deterministic, env_options=options)
    record = {"eval/return_mean": scored.return_mean, "eval/return_std": scored.return_std}
    if scored.normalized_score is not None:
        record["eval/normalized_score"] = scored.normalized_score
    for index, episode_return in enumerate(scored.returns):
        sink.log(index + 1, {"eval/episode_return": episode_return,
                             "eval/episode_length": float(scored.lengths[index])})
    sink.log(len(scored.returns), record)
    rollouts, videos = [], []
    for episode in range(config["render_episodes"]):
        rollout = record_rollout(policy, task, seed=EVAL_SEED_OFFSET + config["seed"] + episode,
                                 max_steps=config["max_steps"], deterministic=deterministic,
                                 env_options=options)
        rollout.save(job_dir / "rollouts" / f"episode_{episode}.npz")
        videos.append(render_video(rollout, job_dir / "videos" / f"episode_{episode}.mp4",
                                   config["width"], config["height"], config["fps"]))
        rollouts.append(rollout)
        print(f"episode {episode}: return {rollout.episode_return:.1f}, "
              f"{len(rollout.actions)} steps, {videos[-1]['frames']} frames", flush=True)
    projection = None
    if config["projection"] and rollouts:
        projection = project_features(policy, source, task, rollouts,
                                      job_dir / "rollouts" / "projection.npz", config["seed"])
    exports = []
    if rollouts:
        first = job_dir / "rollouts" / "episode_0.npz"
        exports.append(str(export_html(first, job_dir / "rollouts" / "projection.npz",
                                       first.with_suffix(".html"))))
    return {**scored.as_dict(), "videos": videos, "projection": projection, "exports": exports,
            "rollouts": [{"episode": i, "steps": len(r.actions), "return": r.episode_return}
                         for i, r in enumerate(rollouts)]}


RUNNERS: dict[str, Runner] = {"collect": run_collect, "pretrain": run_pretrain,
                              "imitate": run_imitate, "evaluate": run_evaluate}


def config_to_argv(command: str, config: dict[str, Any]) -> list[str]:
    """A config back into the options of ``reprdice COMMAND``: ``{"aux_datasets": [a, b]}``
    -> ``--aux-dataset a --aux-dataset b``, as the parser defines them."""
    import argparse

    from reprdice.cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    sub = subparsers.choices[command]
    by_dest = {a.dest: a for a in sub._actions if a.option_strings}
    argv: list[str] = []
    for key, value in config.items():
        action = by_dest[key]
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            argv += [flag] if value else []
        elif isinstance(value, list):
            if action.nargs in ("*", "+"):
                argv += [flag, *map(str, value)] if value else []
            else:
                for item in value:
                    argv += [flag, str(item)]
        elif value is not None:
            argv += [flag, str(value)]
    return argv


class JsonlFollower:
    """Forwards records appended to a metrics.jsonl file to a sink (for commands that
    write their metrics to a file only)."""

    def __init__(self, path: Path, sink: MetricSink, interval_s: float = 0.5) -> None:
        self.path, self.sink, self.interval_s = path, sink, interval_s
        self._offset = 0
        self._identity: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self._read()

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._read()

    def _read(self) -> None:
        if not self.path.exists():
            return
        with self.path.open("rb") as handle:
            identity = os.fstat(handle.fileno())
            if (identity.st_ino, identity.st_dev) != self._identity or identity.st_size < self._offset:
                # A resumed command rewrites the file without the records after its
                # checkpoint: read it again from the start (the sink replaces those steps).
                self._identity, self._offset = (identity.st_ino, identity.st_dev), 0
            handle.seek(self._offset)
            data = handle.read()
        complete = data[:data.rfind(b"\n") + 1]
        self._offset += len(complete)
        for line in complete.splitlines():
            if line.strip():
                record = json.loads(line)
                step = record.pop("step")
                self.sink.log(step, {k: float("nan") if v is None else v
                                     for k, v in record.items()
                                     if isinstance(v, (int, float)) or v is None})
