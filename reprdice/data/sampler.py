"""Seeded minibatch sampling of transitions, kept on the training device.

The whole table lives on the device as tensors and a batch is one ``index_select`` per
field, drawn with the sampler's own ``torch.Generator``: no data loader, no host copies
per step, and the same seed gives the same batches.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from reprdice.data.dataset import Transitions
from reprdice.data.normalizer import Normalizer


class Batch(NamedTuple):
    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_observations: torch.Tensor
    terminals: torch.Tensor


class TransitionSampler:
    """Uniform sampling with replacement from a (normalised) transition table."""

    def __init__(self, transitions: Transitions, normalizer: Normalizer, batch_size: int,
                 seed: int, device: torch.device | str = "cpu",
                 rows: np.ndarray | None = None) -> None:
        """``rows`` restricts sampling to a subset (e.g. BC drops absorbing-state rows)."""
        self.device = torch.device(device)
        keep = np.arange(len(transitions)) if rows is None else np.asarray(rows)
        if len(keep) == 0:
            raise ValueError("cannot sample from an empty set of transitions")

        def put(array: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.ascontiguousarray(array[keep]), device=self.device)

        self.table = Batch(
            observations=put(normalizer(transitions.observations)),
            actions=put(transitions.actions),
            rewards=put(transitions.rewards),
            next_observations=put(normalizer(transitions.next_observations)),
            terminals=put(transitions.terminals),
        )
        self.initial_observations = torch.as_tensor(
            normalizer(transitions.initial_observations), device=self.device)
        self.batch_size = batch_size
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def __len__(self) -> int:
        return len(self.table.actions)

    def sample(self, batch_size: int | None = None) -> Batch:
        return self.take(self.sample_index(batch_size))

    def sample_index(self, batch_size: int | None = None) -> torch.Tensor:
        """Row indices of a batch, for learners that keep per-row tables of their own
        (e.g. ReprValueDICE's precomputed features)."""
        n = batch_size or self.batch_size
        return torch.randint(len(self), (n,), generator=self.generator, device=self.device)

    def sample_start_index(self, batch_size: int, generator: torch.Generator) -> torch.Tensor:
        """Indices into :attr:`initial_observations` (the episodes' first states), drawn
        uniformly with the learner's own ``generator``: the sampler's stream stays as it is."""
        return torch.randint(len(self.initial_observations), (batch_size,), generator=generator,
                             device=self.device)

    def take(self, index: torch.Tensor) -> Batch:
        return Batch(*(field.index_select(0, index) for field in self.table))

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])


def counterfactual_table(transitions: Transitions, rows: np.ndarray, normalizer: Normalizer,
                         device: torch.device
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """The data's counterfactuals of ``rows``: (actions (R, K, act_dim), normalised next
    states (R, K, obs_dim), valid (R,) bool), NaN replaced by 0 where a row has none; None
    for data without them."""
    if transitions.counterfactual_next_observations is None:
        return None
    valid = transitions.has_counterfactuals[rows]
    actions = np.nan_to_num(transitions.counterfactual_actions[rows])
    following = np.nan_to_num(normalizer(transitions.counterfactual_next_observations[rows]))
    return tuple(torch.as_tensor(np.ascontiguousarray(a), device=device)
                 for a in (actions, following.astype(np.float32), valid))
