"""What a job does, by kind: each runner calls the library (never re-implements it) with
the job's config, writes into the job's directory and returns the job's result.

Runners run inside the worker process (``python -m app.jobs.worker``), never in the server.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.jobs.kinds import options_of
from app.jobs.sink import DatabaseSink
from reprdice.training.sinks import MetricSink

Runner = Callable[[Path, dict[str, Any], MetricSink], dict[str, Any]]


def run_collect(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from reprdice.training.jobs import collect_dataset

    dataset, out = collect_dataset(options_of("collect", config), progress=True)
    returns = dataset.episode_returns
    for index, (episode_return, length) in enumerate(zip(returns, dataset.episode_lengths, strict=True)):
        sink.log(index + 1, {"collect/episode_return": float(episode_return),
                             "collect/episode_length": float(length)})
    return {"outputs": [str(out)], "episodes": dataset.num_episodes,
            "transitions": dataset.num_transitions, "return_mean": float(returns.mean()),
            "return_std": float(returns.std())}


def run_imitate(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from reprdice.training import train

    # An inline pre-training's points are stored with the job's, under their own step axis
    # (its updates), which the job's progress (imitation updates) must not count.
    pretrain_sink = sink.without_progress() if isinstance(sink, DatabaseSink) else None
    summary = train(options_of("imitate", config), job_dir, sink=sink, progress=True,
                    pretrain_sink=pretrain_sink)
    return {**summary, "outputs": [str(job_dir / "policy.pt")]}


def run_pretrain(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    from reprdice.training.jobs import pretrain_representation

    pretrain_representation(options_of("pretrain", config), job_dir, sink=sink, progress=True)
    summary = json.loads((job_dir / "summary.json").read_text())
    return {**summary, "outputs": [str(job_dir)]}


def run_evaluate(job_dir: Path, config: dict[str, Any], sink: MetricSink) -> dict[str, Any]:
    """Score a policy, record episodes as replayable rollouts with an MP4 video each,
    project features of expert, auxiliary and policy states for the inspector, and export
    the first rollout as a standalone HTML page."""
    from app.viewer.export import export_html
    from app.viewer.projections import project_features
    from app.viewer.rendering import render_video
    from reprdice.evaluation.protocol import EVAL_SEED_OFFSET
    from reprdice.evaluation.recording import record_rollout
    from reprdice.training.jobs import evaluate_policy

    options = options_of("evaluate", config)
    policy, scored = evaluate_policy(options)
    deterministic = options.policy != "random"
    record = {"eval/return_mean": scored.return_mean, "eval/return_std": scored.return_std}
    if scored.normalized_score is not None:
        record["eval/normalized_score"] = scored.normalized_score
    for index, episode_return in enumerate(scored.returns):
        sink.log(index + 1, {"eval/episode_return": episode_return,
                             "eval/episode_length": float(scored.lengths[index])})
    sink.log(len(scored.returns), record)
    rollouts, videos = [], []
    for episode in range(options.render_episodes):
        rollout = record_rollout(policy, options.task,
                                 seed=EVAL_SEED_OFFSET + options.seed + episode,
                                 max_steps=options.max_steps, deterministic=deterministic,
                                 env_options=options.env_options)
        rollout.save(job_dir / "rollouts" / f"episode_{episode}.npz")
        videos.append(render_video(rollout, job_dir / "videos" / f"episode_{episode}.mp4",
                                   options.width, options.height, options.fps))
        rollouts.append(rollout)
        print(f"episode {episode}: return {rollout.episode_return:.1f}, "
              f"{len(rollout.actions)} steps, {videos[-1]['frames']} frames", flush=True)
    projection = None
    if options.projection and rollouts:
        projection = project_features(policy, options.policy, options.task, rollouts,
                                      job_dir / "rollouts" / "projection.npz", options.seed)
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
