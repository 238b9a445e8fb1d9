"""Feature sources for the inspector's 3-D projection, and the projection itself: PCA of
the features of expert, auxiliary and policy states, saved beside a job's rollouts.

A source maps (states, actions) to feature vectors. The representation the paper learns,
phi(s, a), is the source to show once a run has one; until then (and for algorithms that
learn none) the policy's own actor trunk, the state features its action head reads, is the
stand-in. Sources are looked up by name in ``FEATURE_SOURCES`` so a new one plugs in
without touching the projection code.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from reprdice.algos.representation_artifact import META_FILE
from reprdice.evaluation.recording import Rollout
from reprdice.training.loop import INLINE_REPRESENTATION

SOURCES = ("expert", "auxiliary", "policy")
POINTS_PER_DATASET = 1500


class FeatureSource(Protocol):
    name: str

    def features(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(N, obs_dim), (N, act_dim) -> (N, feature_dim)."""
        ...


class ActorTrunkFeatures:
    """The hidden layer the policy's action head reads: what the policy 'sees'."""

    name = "actor_trunk"

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    @torch.no_grad()
    def features(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        # The policy's own input transform (normaliser, absorbing flag) keeps the features
        # exactly those of acting.
        inputs = self.policy._inputs(observations)
        return self.policy.actor.trunk(inputs).cpu().numpy()


class RepresentationFeatures:
    """phi(s, a) of a pretrained representation artifact (``reprdice pretrain``).

    The artifact's networks read states normalised with its own statistics and carrying
    the absorbing indicator (0 for every real state), exactly as imitation runs feed them.
    """

    name = "representation"

    def __init__(self, representation: Any) -> None:
        self.representation = representation

    @torch.no_grad()
    def features(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
        states = np.concatenate([np.asarray(observations, np.float32),
                                 np.zeros((len(observations), 1), np.float32)], axis=1)
        inputs = torch.as_tensor(self.representation.normalizer(states))
        return self.representation.nets.phi(
            inputs, torch.as_tensor(np.asarray(actions, np.float32))).cpu().numpy()


def _representation_source(policy: Any, representation: str | None) -> FeatureSource | None:
    if not representation or not Path(representation).is_dir():
        return None
    try:
        from reprdice.algos.representation_artifact import Representation
    except ImportError:  # a library without pre-training
        return None
    return RepresentationFeatures(Representation.load(representation))


FEATURE_SOURCES: dict[str, Callable[[Any, str | None], FeatureSource | None]] = {
    "representation": _representation_source,
    "actor_trunk": lambda policy, _representation: ActorTrunkFeatures(policy)
    if hasattr(policy, "actor") else None,
}


def choose_source(policy: Any, representation: str | None,
                  order: tuple[str, ...] = ("representation", "actor_trunk")) -> FeatureSource | None:
    """The first source in ``order`` that applies to this policy and run."""
    for name in order:
        source = FEATURE_SOURCES[name](policy, representation)
        if source is not None:
            return source
    return None


def pca_3d(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projection onto the top three principal components, scaled to unit spread;
    returns (points (N, 3), explained variance ratio (3,))."""
    centred = features - features.mean(axis=0, keepdims=True)
    _, singular, components = np.linalg.svd(centred, full_matrices=False)
    top = components[:3]
    points = centred @ top.T
    if points.shape[1] < 3:
        points = np.pad(points, ((0, 0), (0, 3 - points.shape[1])))
    scale = np.abs(points).max() or 1.0
    variance = singular ** 2
    ratio = variance[:3] / variance.sum() if variance.sum() > 0 else np.zeros(3)
    return (points / scale).astype(np.float32), np.pad(ratio, (0, 3 - len(ratio)))


def _data_sources(policy_source: str) -> tuple[str | None, list[str], str | None, str | None]:
    """(expert dataset, auxiliary datasets, representation, task) of a run directory."""
    config_path = Path(policy_source) / "config.json"
    if not config_path.is_file():
        return None, [], None, None
    run = json.loads(config_path.read_text()).get("run", {})
    representation = run.get("representation")
    inline = Path(policy_source) / INLINE_REPRESENTATION
    if representation is None and (inline / META_FILE).is_file():  # pre-trained inline, finished
        representation = str(inline)
    return run.get("expert_dataset"), list(run.get("aux_datasets") or []), \
        representation, run.get("task")


def _sample_dataset(path: str, count: int, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    from reprdice.data import load_dataset

    if not path or not Path(path).is_file():
        return None
    dataset = load_dataset(path)
    # Observation rows with an action after them: the last state of an episode has none.
    ends = np.cumsum(dataset.episode_lengths + 1) - 1
    rows = np.setdiff1d(np.arange(len(dataset.observations)), ends)
    chosen = np.sort(np.random.default_rng(seed).choice(rows, min(count, len(rows)), replace=False))
    action_rows = chosen - np.searchsorted(ends, chosen)
    return dataset.observations[chosen], dataset.actions[action_rows]


def representation_summary(diagnostics: Mapping[str, float]) -> str:
    """The representation's held-out rankings as a few markdown lines: how well phi^T mu
    tells the next state from random ones (c) and the taken action from others (a: uniform,
    near the taken one at 5/20/50 %), and the swap test (b), over all held-out rows and,
    where the data has them, its auxiliary rows. "" for an artifact without them."""
    from reprdice.evaluation.ranking import ACTION_NOISE_LEVELS, ACTION_RANKINGS

    lines = []
    for prefix, label in (("", "held-out rows"), ("auxiliary_", "auxiliary rows")):
        state = diagnostics.get(f"repr/{prefix}ranking_accuracy")
        if state is None:
            continue
        actions = [diagnostics.get(f"repr/{prefix}{name}") for name in ACTION_RANKINGS]
        names = ["uniform", *(f"{round(100 * level)} %" for level in ACTION_NOISE_LEVELS)]
        parts = [f"{name} {value:.2f}" for name, value in zip(names, actions) if value is not None]
        line = f"{label}: next state {state:.2f}"
        if parts:
            line += " · action " + ", ".join(parts)
        swap = diagnostics.get(f"repr/{prefix}swap_accuracy")
        if swap is not None:
            line += f" · swap test {swap:.2f}"
        lines.append(line)
    if not lines:
        return ""
    return "**phi(s,a) ranks** (0.5 is chance)<br>" + "<br>".join(lines)


def project_features(policy: Any, policy_source: str, task: str, rollouts: list[Rollout],
                     path: Path, seed: int = 0) -> dict[str, Any] | None:
    """PCA of features of expert, auxiliary and policy states into ``path``; None when
    the policy offers no feature source (a shipped random policy)."""
    from reprdice.experts.collect import default_dataset_path

    expert_path, aux_paths, representation, _ = _data_sources(policy_source)
    source = choose_source(policy, representation)
    if source is None:
        return None
    if expert_path is None:
        shipped = default_dataset_path(task, "expert")
        expert_path = str(shipped) if shipped.exists() else None
    groups: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    expert = _sample_dataset(expert_path, POINTS_PER_DATASET, seed) if expert_path else None
    if expert is not None:
        groups.append((0, *expert, np.full(len(expert[0]), -1)))
    for aux_path in aux_paths:
        aux = _sample_dataset(aux_path, POINTS_PER_DATASET // max(1, len(aux_paths)), seed)
        if aux is not None:
            groups.append((1, *aux, np.full(len(aux[0]), -1)))
    for episode, rollout in enumerate(rollouts):
        steps = len(rollout.actions)
        # Frame f of episode e is encoded as e * 100000 + f, so the viewer can highlight it.
        groups.append((2, rollout.observations[:steps], rollout.actions,
                       episode * 100_000 + np.arange(steps)))
    features = np.concatenate([source.features(obs, act) for _, obs, act, _ in groups])
    points, explained = pca_3d(features)
    labels = np.concatenate([np.full(len(obs), code, np.int8) for code, obs, _, _ in groups])
    frames = np.concatenate([f for *_, f in groups]).astype(np.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    summary = (representation_summary(source.representation.diagnostics)
               if isinstance(source, RepresentationFeatures) else "")
    np.savez_compressed(path, points=points, source=labels, frame=frames,
                        source_names=np.array(SOURCES), feature_source=source.name,
                        explained_variance=explained, summary=np.array(summary))
    return {"path": str(path), "points": int(len(points)), "feature_source": source.name,
            "explained_variance": explained.tolist()}
