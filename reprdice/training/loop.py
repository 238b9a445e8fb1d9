"""The training loop every algorithm shares, and a run directory around it.

A run directory holds::

    config.json     the whole run configuration (enough to rebuild it exactly)
    metrics.jsonl   one JSON object a line: {"step": ..., <metric>: ...}
    checkpoint.pt   latest checkpoint: learner state, step, wall time (atomic writes)
    policy.pt       the final policy (reprdice policy file)
    representation/ the representation a ReprValueDICE run given none pre-trains first (an
                    artifact like ``reprdice pretrain``'s, with its own metrics.jsonl and,
                    while it runs, checkpoint.pt)
    summary.json    final evaluation: return_mean, return_std, normalized_score, steps,
                    action_mse_demos and action_mse_held_out, wall_time_s (the run's, its
                    pre-training included), ...

Every evaluation also logs ``eval/action_mse_demos`` (the policy's mean action against the
demonstrations it imitates) and ``eval/action_mse_held_out`` (against expert episodes it
never saw, when the expert dataset has more than it imitates). So does every checkpoint
that no evaluation falls on, so a run evaluated only at its end still has a curve of them.

Started again on the same directory with the same configuration, a run resumes from its
checkpoint and produces the same metrics as an uninterrupted one: checkpoints fall on log
boundaries, the learner's samplers and noise carry their generator state, and every evaluation
uses the same seeded initial states.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reprdice.algos import get_algorithm
from reprdice.algos.representation import RepresentationConfig
from reprdice.algos.base import ImitationData, Learner, load_imitation_data
from reprdice.algos.representation_artifact import Representation
from reprdice.config import to_dict
from reprdice.data.io import atomic_write
from reprdice.evaluation.protocol import action_error, evaluate
from reprdice.nets import default_device, flush_denormals
from reprdice.training.options import ImitateOptions
from reprdice.training.pretraining import load_representation, pretrain, pretrain_into
from reprdice.training.sinks import JsonlSink, MetricSink, MultiSink

INLINE_REPRESENTATION = "representation"
"""The folder of a run directory that holds the representation the run pre-trained itself."""


class RunError(ValueError):
    """A run that cannot start as asked (bad option, clashing run directory)."""


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return default_device()
    if name == "cuda" and not torch.cuda.is_available():
        raise RunError("device cuda asked for but CUDA is not available")
    return torch.device(name)


def load_run_data(config: ImitateOptions, progress: bool = False) -> ImitationData:
    """The expert (and auxiliary) data ``config`` imitates, with its provenance."""
    data = load_imitation_data(config.task, config.expert_episodes, config.expert_dataset,
                               tuple(config.aux_datasets), progress=progress,
                               env_options=config.env_options)
    if config.representation is not None:
        data.provenance["representation"] = config.representation
    return data


def build_learner(algo: str, data: ImitationData, algo_config: Any, seed: int,
                  device: torch.device | str,
                  representation: str | Path | Representation | None = None,
                  representation_config: RepresentationConfig | None = None) -> Learner:
    """The learner of ``algo`` on ``data``. An algorithm that works on a representation gets
    ``representation`` (an artifact directory or a loaded one); without one it gets a fresh
    pre-training of ``representation_config`` (default: the representation's defaults) on
    ``data``, in memory (no checkpoints: :func:`train` pre-trains into the run directory
    instead)."""
    entry = get_algorithm(algo)
    device = torch.device(device)
    if not entry.uses_representation:
        if representation is not None:
            raise RunError(f"algorithm {algo} does not use a pre-trained representation")
        return entry.build(data, algo_config, seed=seed, device=device)
    if representation is None:
        representation = pretrain(data, representation_config or RepresentationConfig(),
                                  seed, device)
    elif not isinstance(representation, Representation):
        representation = load_representation(representation, data.obs_dim, data.act_dim, device)
    return entry.build(data, algo_config, seed=seed, device=device,
                       representation=representation)


def action_references(data: ImitationData) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Metric name -> (states, expert actions) that each evaluation compares the policy with:
    the imitated demonstrations and, when the expert dataset has more, held-out episodes."""
    sets = {"eval/action_mse_demos": data.expert, "eval/action_mse_held_out": data.held_out}
    references = {}
    for name, dataset in sets.items():
        if dataset is not None:
            rows = dataset.transitions()
            references[name] = (rows.observations, rows.actions)
    return references


def action_errors(policy: Any, references: dict[str, tuple[np.ndarray, np.ndarray]]
                  ) -> dict[str, float]:
    """Metric name -> the policy's action MSE on that reference set (:func:`action_references`)."""
    return {name: action_error(policy, states, actions)
            for name, (states, actions) in references.items()}


def train(config: ImitateOptions, out: str | Path, sink: MetricSink | None = None,
          progress: bool = False, stop_after: int | None = None,
          pretrain_sink: MetricSink | None = None) -> dict[str, Any]:
    """Run (or resume) ``config`` in the run directory ``out``; returns the summary (also
    written to summary.json).

    ``stop_after`` ends the call after that many updates in total without finishing the
    run (its checkpoint stays) — the way tests simulate an interruption.

    An algorithm that works on a representation (ReprValueDICE) gets the artifact
    ``config.representation`` or, without one, its representation is pre-trained first, into
    ``out/representation``: its metrics go to ``representation/metrics.jsonl`` and to
    ``pretrain_sink`` (default ``sink``; a ``pretrain_sink`` is closed once the pre-training
    is over), its checkpoints to ``representation/checkpoint.pt`` every
    ``checkpoint_every`` updates, so a run stopped during it resumes it. The run's
    ``wall_time_s`` counts that pre-training too.
    """
    flush_denormals()
    entry = get_algorithm(config.algo)
    algo_config = config.algorithm_config()
    device = resolve_device(config.device)
    data = load_run_data(config, progress=progress)
    references = action_references(data)
    pretrains_inline = entry.uses_representation and config.representation is None
    learner = None
    if not pretrains_inline:  # a bad option or artifact fails before anything is written
        learner = build_learner(config.algo, data, algo_config, config.seed, device,
                                config.representation)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} is a file, not a run directory; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    config_path, checkpoint_path = out / "config.json", out / "checkpoint.pt"
    full_config = {"run": to_dict(config), "algo_config": asdict(algo_config),
                   "data": data.provenance}
    inline_dir = out / INLINE_REPRESENTATION
    if checkpoint_path.exists() or inline_dir.is_dir():
        saved = json.loads(config_path.read_text()) if config_path.exists() else {}
        # Compared as JSON: a tuple in the config is the list it was saved as.
        if saved.get("run") != json.loads(json.dumps(full_config["run"])):
            raise RunError(f"{out} holds a different run; choose another --out or delete it")
    if not checkpoint_path.exists() and (
            (out / "summary.json").exists()
            or ((out / "metrics.jsonl").exists() and not inline_dir.is_dir())):
        # (With its inline pre-training there, a run without a checkpoint stopped before
        # its first one: it keeps the pre-training and starts its updates again.)
        raise RunError(f"{out} already holds a run; choose another --out or delete it")
    atomic_write(config_path, lambda p: p.write_text(json.dumps(full_config, indent=2)))
    wall_before = 0.0
    try:
        if pretrains_inline:
            representation = pretrain_into(
                inline_dir, data, config.pretraining_config(), config.seed, device,
                sink=pretrain_sink if pretrain_sink is not None else sink,
                log_every=config.log_every, checkpoint_every=config.checkpoint_every,
                progress=progress, description="inline pre-training")
            wall_before = float(representation.provenance.get("wall_time_s", 0.0))
            learner = entry.build(data, algo_config, seed=config.seed, device=device,
                                  representation=representation)
    finally:
        if pretrain_sink is not None:
            pretrain_sink.close()
    start_step = 0
    if checkpoint_path.exists():
        state = torch.load(checkpoint_path, map_location=device, weights_only=False)
        learner.load_state_dict(state["learner"])
        start_step, wall_before = int(state["step"]), float(state["wall_time_s"])

    jsonl = JsonlSink(out / "metrics.jsonl", resume_step=start_step if start_step else None)
    sinks = MultiSink(jsonl, sink) if sink is not None else jsonl
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=config.steps, initial=start_step, desc=f"{config.algo} {config.task}",
                   unit="upd", dynamic_ncols=True)
    started = time.perf_counter()
    sums: dict[str, torch.Tensor] = {}
    count = 0
    end_step = config.steps if stop_after is None else min(config.steps, stop_after)
    last_eval, last_action_errors = None, {}
    try:
        for step in range(start_step + 1, end_step + 1):
            metrics = learner.update(learner.next_batch())
            for key, value in metrics.items():
                sums[key] = sums[key] + value if key in sums else value.clone()
            count += 1
            if step % config.log_every == 0 or step == config.steps:
                record = {k: float(v) / count for k, v in sums.items()}
                record["wall_time_s"] = wall_before + time.perf_counter() - started
                sinks.log(step, record)
                sums, count = {}, 0
                if bar:
                    bar.update(config.log_every if step % config.log_every == 0
                               else step % config.log_every)
                    bar.set_postfix({k: f"{v:.3g}" for k, v in list(record.items())[:2]})
            evaluates = bool(config.eval_every and step % config.eval_every == 0)
            if evaluates or step == config.steps:
                policy = learner.policy()
                last_eval = evaluate(policy, config.task, config.eval_episodes,
                                     seed=config.seed, env_options=config.env_options)
                eval_record = {"eval/return_mean": last_eval.return_mean,
                               "eval/return_std": last_eval.return_std}
                if last_eval.normalized_score is not None:
                    eval_record["eval/normalized_score"] = last_eval.normalized_score
                for name, value in (last_eval.metrics or {}).items():
                    eval_record[f"eval/{name}"] = value["mean"]
                last_action_errors = action_errors(policy, references)
                eval_record.update(last_action_errors)
                sinks.log(step, eval_record)
                if bar:
                    bar.write(f"step {step}: return {last_eval.return_mean:.1f}"
                              + (f", normalised {last_eval.normalized_score:.1f}"
                                 if last_eval.normalized_score is not None else ""))
            if step % config.checkpoint_every == 0 and step < config.steps:
                if not evaluates and references:
                    # Runs evaluated only at the end (the Go2 benchmark's) still get a curve
                    # of how closely the policy follows the expert: a forward pass, no env.
                    sinks.log(step, action_errors(learner.policy(), references))
                _checkpoint(checkpoint_path, learner, step,
                            wall_before + time.perf_counter() - started)
    finally:
        if bar:
            bar.close()
        sinks.close()
    wall = wall_before + time.perf_counter() - started
    if end_step < config.steps:
        _checkpoint(checkpoint_path, learner, end_step, wall)
        return {"finished": False, "steps": end_step}
    policy = learner.policy()
    policy.save(out / "policy.pt", extra={"task": config.task, "algo": config.algo})
    assert last_eval is not None
    summary = {
        "algo": config.algo, "task": config.task, "seed": config.seed,
        "expert_episodes": config.expert_episodes,
        "return_mean": last_eval.return_mean, "return_std": last_eval.return_std,
        "normalized_score": last_eval.normalized_score,
        "eval_episodes": last_eval.episodes, "returns": last_eval.returns,
        "steps": config.steps, "wall_time_s": wall, "finished": True,
    }
    if pretrains_inline:  # its artifact, reusable like any other
        summary["representation"] = str(inline_dir)
    if last_eval.metrics is not None:
        summary["metrics"] = last_eval.metrics
    if last_action_errors:
        # "eval/action_mse_held_out" -> "action_mse_held_out", as the return's keys are.
        summary.update({name.removeprefix("eval/"): value
                        for name, value in last_action_errors.items()})
    atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=2)))
    checkpoint_path.unlink(missing_ok=True)
    return summary


def _checkpoint(path: Path, learner: Learner, step: int, wall_time_s: float) -> None:
    state = {"learner": learner.state_dict(), "step": step, "wall_time_s": wall_time_s}
    atomic_write(path, lambda p: torch.save(state, p))
