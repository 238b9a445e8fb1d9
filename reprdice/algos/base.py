"""What the training loop needs from an algorithm, and the data every imitation run shares.

An algorithm ("learner") owns its networks, optimisers and samplers and exposes
``next_batch()``, ``update(batch) -> metrics`` (metrics as 0-d tensors, turned into floats
only at log time), ``policy()`` and a ``state_dict`` that resumes it exactly.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from reprdice import envs
from reprdice.data import EpisodeDataset, DatasetError, concatenate, load_dataset
from reprdice.policies import ActorPolicy


class Learner(Protocol):
    def next_batch(self) -> Any: ...

    def update(self, batch: Any) -> dict[str, torch.Tensor]: ...

    def policy(self) -> ActorPolicy: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class ImitationData:
    """The expert demonstrations of a run and the auxiliary data it may use."""

    task: str
    expert: EpisodeDataset
    auxiliary: EpisodeDataset | None = None
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)
    held_out: EpisodeDataset | None = None
    """Expert episodes that the run does not imitate, for diagnostics only (how close the
    policy's actions come to the expert's on states it never trained on); no learner reads
    them."""

    @property
    def obs_dim(self) -> int:
        return self.expert.obs_dim

    @property
    def act_dim(self) -> int:
        return self.expert.act_dim

    def all_episodes(self) -> EpisodeDataset:
        """Expert and auxiliary episodes together (expert first)."""
        if self.auxiliary is None:
            return self.expert
        return concatenate([self.expert, self.auxiliary])


def check_fits_task(dataset: EpisodeDataset, task: str, source: str) -> None:
    spec = envs.get_spec(task)
    if dataset.obs_dim != spec.obs_dim:
        raise DatasetError(f"{source}: observations have {dataset.obs_dim} features but task "
                           f"{task} expects {spec.obs_dim}")
    if dataset.act_dim != spec.act_dim:
        raise DatasetError(f"{source}: actions have {dataset.act_dim} features but task "
                           f"{task} expects {spec.act_dim}")
    recorded = dataset.metadata.get("task")
    if recorded not in (None, task):
        raise DatasetError(f"{source}: dataset was recorded on task {recorded!r}, not {task!r}")


HELD_OUT_EPISODES = 10
"""At most this many expert episodes after the imitated ones are kept as held-out data."""


def load_imitation_data(task: str, expert_episodes: int, expert_dataset: str | None = None,
                        aux_datasets: tuple[str, ...] = (), progress: bool = False,
                        env_options: dict[str, Any] | None = None) -> ImitationData:
    """The first ``expert_episodes`` episodes of the expert data, plus auxiliary datasets.

    Without ``expert_dataset`` the shipped expert data of ``task`` is used (generated on
    first use, with ``env_options``: the Go2's dynamics). Taking the first episodes, not a random draw, keeps every algorithm of a
    comparison on the same demonstrations. Up to :data:`HELD_OUT_EPISODES` of the episodes
    that follow them become :attr:`ImitationData.held_out`.
    """
    if expert_dataset is None:
        from reprdice.experts.collect import ensure_dataset
        expert_path = str(ensure_dataset(task, "expert", progress=progress,
                                         env_options=env_options))
    else:
        expert_path = str(expert_dataset)
    full = load_dataset(expert_path)
    check_fits_task(full, task, expert_path)
    expert = full.take_episodes(expert_episodes)
    held_out_count = min(HELD_OUT_EPISODES, full.num_episodes - expert_episodes)
    held_out = (full.select(range(expert_episodes, expert_episodes + held_out_count))
                if held_out_count > 0 else None)
    auxiliary_sets = []
    for path in aux_datasets:
        aux = load_dataset(path)
        check_fits_task(aux, task, str(path))
        auxiliary_sets.append(aux)
    auxiliary = concatenate(auxiliary_sets) if auxiliary_sets else None
    provenance = {
        "expert_dataset": expert_path,
        "expert_episodes": expert_episodes,
        "expert_transitions": expert.num_transitions,
        "expert_returns": [float(r) for r in expert.episode_returns],
        "held_out_expert_episodes": held_out_count,
        "aux_datasets": [str(p) for p in aux_datasets],
        "aux_transitions": auxiliary.num_transitions if auxiliary else 0,
    }
    return ImitationData(task, expert, auxiliary, provenance, held_out)


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run a block (network initialisation) under a fixed seed without touching the
    caller's global torch RNG state."""
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


def adam(params: Any, lr: float, **kwargs: Any) -> torch.optim.Adam:
    """Adam with the fused kernel: one pass over all parameters instead of several small ops
    per tensor, which matters for these small networks on CPU."""
    return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)


def torch_generator(seed: int, stream: int, device: torch.device | str = "cpu") -> torch.Generator:
    """An independent, reproducible torch stream (``stream`` numbers the uses of one seed)."""
    generator = torch.Generator(device=device)
    generator.manual_seed(int(np.random.SeedSequence([seed, stream]).generate_state(1)[0]))
    return generator


def to_numpy_rng_seed(seed: int, stream: int) -> np.random.Generator:
    """Independent, reproducible numpy streams derived from one run seed."""
    return np.random.default_rng([seed, stream])
