"""The pre-training loop: phi, mu trained on an :class:`ImitationData`'s transitions into a
:class:`~reprdice.algos.representation_artifact.Representation` artifact, checkpointed and
resumable.

While :func:`pretrain` runs into a directory, the directory holds its ``checkpoint.pt``
(the learner's state, the step, the wall time, the last diagnostics and a fingerprint of
the config, data and seed); an interrupted pre-training started again on the same
directory resumes from it and ends with the same artifact and metrics. ``reprdice
pretrain`` and the inline pre-training of a ReprValueDICE run
(:func:`reprdice.training.loop.train`, into ``RUN/representation``) both run it.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from reprdice.algos.base import ImitationData
from reprdice.algos.representation import RepresentationConfig, make_learner
from reprdice.algos.representation_artifact import META_FILE, Representation
from reprdice.data.io import atomic_write
from reprdice.evaluation.ranking import action_ranking_text
from reprdice.nets import flush_denormals
from reprdice.training.sinks import JsonlSink, MetricSink, MultiSink

CHECKPOINT_FILE = "checkpoint.pt"  # of an interrupted pre-training (pretrain(out=...))


def interrupted_step(out: str | Path) -> int | None:
    """The update at which an interrupted :func:`pretrain` into ``out`` left its checkpoint,
    or None: what a caller passes as the metric file's ``resume_step``."""
    path = Path(out) / CHECKPOINT_FILE
    if not path.exists():
        return None
    return int(torch.load(path, map_location="cpu", weights_only=False)["step"])


def _fingerprint(data: ImitationData, config: RepresentationConfig, seed: int) -> dict[str, Any]:
    # What must be equal for a checkpoint to belong to this pre-training.
    return json.loads(json.dumps({"config": asdict(config), "seed": seed, "task": data.task,
                                  "provenance": data.provenance}, default=str))


def pretrain(data: ImitationData, config: RepresentationConfig, seed: int = 0,
             device: torch.device | str = "cpu", sink: MetricSink | None = None,
             out: str | Path | None = None, log_every: int = 1000, eval_every: int = 5000,
             on_step: Callable[[int], None] | None = None,
             checkpoint_every: int = 10_000) -> Representation:
    """Pre-train phi, mu on ``data`` for ``config.steps`` updates; write the artifact to ``out``.

    ``sink`` (a :class:`reprdice.training.sinks.MetricSink`) receives training metrics
    averaged over ``log_every`` updates and the held-out diagnostics every ``eval_every``
    updates and at the end. Tensors become floats only at those points.

    With ``out``, the learner is checkpointed to ``out/checkpoint.pt`` every
    ``checkpoint_every`` updates (a multiple of ``log_every``, so no partial average is
    lost), and a call that finds a checkpoint of the same config, data and seed resumes
    from it: the artifact and the metrics logged after the checkpoint are the same as an
    uninterrupted run's (open the sink with ``resume_step=interrupted_step(out)``). A
    checkpoint of another pre-training is refused with a ValueError. The checkpoint is
    removed once the artifact is written.
    """
    if checkpoint_every < 1 or checkpoint_every % log_every:
        raise ValueError(f"checkpoint_every ({checkpoint_every}) must be a positive multiple "
                         f"of log_every ({log_every})")
    flush_denormals()
    learner = make_learner(data, config, seed, device)
    checkpoint = Path(out) / CHECKPOINT_FILE if out is not None else None
    fingerprint = _fingerprint(data, config, seed)
    start_step, wall_before, diagnostics = 0, 0.0, {}
    if checkpoint is not None and checkpoint.exists():
        state = torch.load(checkpoint, map_location=learner.device, weights_only=False)
        if state["fingerprint"] != fingerprint:
            raise ValueError(f"{out} holds an interrupted pre-training of other data or "
                             "settings; choose another output directory or delete it")
        learner.load_state_dict(state["learner"])
        start_step, wall_before = int(state["step"]), float(state["wall_time_s"])
        diagnostics = dict(state["diagnostics"])
    started = time.perf_counter()
    sums: dict[str, torch.Tensor] = {}
    count = 0
    if config.steps == 0:
        # Untrained phi, mu (the control of an ablation): the artifact still carries its
        # diagnostics, which then say how an untrained representation ranks next states.
        diagnostics = {k: float(v) for k, v in learner.diagnostics().items()}
        if sink is not None and diagnostics:
            sink.log(0, diagnostics)
    for step in range(start_step + 1, config.steps + 1):
        for key, value in learner.update(learner.next_batch()).items():
            sums[key] = sums[key] + value if key in sums else value.clone()
        count += 1
        last = step == config.steps
        if step % log_every == 0 or last:
            if sink is not None:
                record = {k: float(v) / count for k, v in sums.items()}
                record["wall_time_s"] = wall_before + time.perf_counter() - started
                sink.log(step, record)
            sums, count = {}, 0
        if (eval_every and step % eval_every == 0) or last:
            diagnostics = {k: float(v) for k, v in learner.diagnostics().items()}
            if sink is not None and diagnostics:
                sink.log(step, diagnostics)
        if checkpoint is not None and step % checkpoint_every == 0 and not last:
            state = {"learner": learner.state_dict(), "step": step,
                     "wall_time_s": wall_before + time.perf_counter() - started,
                     "diagnostics": diagnostics, "fingerprint": fingerprint}
            atomic_write(checkpoint, lambda p: torch.save(state, p))
        if on_step is not None:
            on_step(step)
    provenance = {**data.provenance, "task": data.task, "seed": seed, "steps": config.steps,
                  "transitions": int(len(learner.sampler)), "negatives": config.negatives,
                  "wall_time_s": wall_before + time.perf_counter() - started}
    for parameter in learner.nets.parameters():
        parameter.requires_grad_(False)
    representation = Representation(learner.nets.eval(), learner.normalizer, config,
                                    provenance, diagnostics)
    if out is not None:
        representation.save(out)
        checkpoint.unlink(missing_ok=True)
    return representation


@contextlib.contextmanager
def pretraining_output(directory: Path, steps: int, description: str, progress: bool,
                       sink: MetricSink | None = None
                       ) -> Iterator[tuple[MetricSink, Callable[[int], None] | None]]:
    """The sink and per-update callback of a pre-training into ``directory``: its
    ``metrics.jsonl`` (resumed from an interrupted pre-training's checkpoint) plus ``sink``,
    and with ``progress`` a progress bar that also prints each held-out diagnostic."""
    resumed = interrupted_step(directory)
    bar = None
    if progress:
        from tqdm import tqdm
        if resumed is not None:
            print(f"resuming the {description} in {directory} from update {resumed}", flush=True)
        bar = tqdm(total=steps, initial=resumed or 0, desc=description, unit="upd",
                   dynamic_ncols=True)

    class Jsonl(JsonlSink):
        def log(self, step: int, metrics: Mapping[str, float]) -> None:
            super().log(step, metrics)
            if bar is not None and "repr/ranking_accuracy" in metrics:
                bar.write(
                    f"step {step}: ranking accuracy {metrics['repr/ranking_accuracy']:.3f}"
                    f"{action_ranking_text(metrics)}, "
                    f"held-out loss {metrics['repr/heldout_loss']:.4g}")

    jsonl = Jsonl(directory / "metrics.jsonl", resume_step=resumed)
    try:
        yield (MultiSink(jsonl, sink) if sink is not None else jsonl,
               (lambda _: bar.update(1)) if bar else None)
    finally:
        jsonl.close()
        if bar:
            bar.close()


def load_representation(source: str | Path, obs_dim: int, act_dim: int,
                        device: torch.device | str = "cpu") -> Representation:
    """The artifact at ``source``, checked to take states of ``obs_dim`` and actions of
    ``act_dim`` features (FileNotFoundError, ValueError otherwise)."""
    representation = Representation.load(source, device)
    representation.check_fits(obs_dim, act_dim, source)
    return representation


def pretrain_into(directory: Path, data: ImitationData, config: RepresentationConfig,
                  seed: int, device: torch.device | str, sink: MetricSink | None = None,
                  log_every: int = 1000, checkpoint_every: int = 10_000,
                  progress: bool = False, description: str = "pre-training"
                  ) -> Representation:
    """The artifact :func:`pretrain` leaves in ``directory``, pre-trained now (or resumed
    from its checkpoint there), or the one already complete there if it was pre-trained
    with ``config`` and ``seed`` (a ValueError otherwise). Metrics go to
    ``directory/metrics.jsonl`` and ``sink``."""
    if (directory / META_FILE).exists():
        found = Representation.load(directory, device)
        if found.config != config or found.provenance.get("seed") != seed:
            raise ValueError(f"{directory} holds a representation pre-trained with other "
                             "settings than this run's; delete it or choose another run")
        return found
    with pretraining_output(directory, config.steps, description, progress,
                            sink) as (output, on_step):
        return pretrain(data, config, seed, device, sink=output, out=directory,
                        log_every=log_every, checkpoint_every=checkpoint_every,
                        on_step=on_step)
