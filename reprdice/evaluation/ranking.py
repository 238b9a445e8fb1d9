"""Ranking diagnostics of a dynamics representation phi(s, a), mu(s'), on held-out
transitions.

- State ranking accuracy: the fraction of (i, r) with
  phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_i)^T mu(s_r) over random states s_r ~ p_n (0.5 is
  chance).
- Action ranking accuracies: the fraction of (i, r) with
  phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_r)^T mu(s'_i), ties counting half (a phi that ignores
  the action scores 0.5), over actions a_r drawn uniformly in the data's action box
  (``action_ranking_accuracy``) and over a_i plus Gaussian noise of std
  :data:`LOCAL_ACTION_NOISE` of the box's width (``local_action_ranking_accuracy``).

MuJoCo's dynamics are deterministic, so a model that knew them would score 1 on all three.
ReprValueDICE's phi^T omega can prefer one action to a nearby one only as far as phi tells
them apart; on a single expert's data, where the action is a function of the state, nothing
in the pre-training loss asks it to, and the action rankings measure how far it does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from reprdice.nets import DynamicsRepresentation

RANDOM_ACTIONS = 16  # other actions each held-out transition is ranked against
LOCAL_ACTION_NOISE = 0.05  # std of the local action ranking's noise, as a share of the box's width


@torch.no_grad()
def ranking_accuracy(nets: DynamicsRepresentation, observations: torch.Tensor,
                     actions: torch.Tensor, next_observations: torch.Tensor,
                     random_states: torch.Tensor) -> torch.Tensor:
    """Fraction of (i, r) where phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_i)^T mu(s_r)."""
    phi = nets.phi(observations, actions)
    true_scores = (phi * nets.mu(next_observations)).sum(-1, keepdim=True)
    random_scores = phi @ nets.mu(random_states).T
    return (true_scores > random_scores).float().mean()


@torch.no_grad()
def action_ranking_accuracy(nets: DynamicsRepresentation, observations: torch.Tensor,
                            actions: torch.Tensor, next_observations: torch.Tensor,
                            other_actions: torch.Tensor) -> torch.Tensor:
    """Fraction of (i, r) where phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_r)^T mu(s'_i), ties half:
    0.5 when phi ignores the action, 1 when the taken action always explains s' best.
    ``other_actions`` is (R, act_dim), the same R actions for every row, or (R, N, act_dim),
    R actions of each row's own."""
    mu_next = nets.mu(next_observations)
    true_scores = (nets.phi(observations, actions) * mu_next).sum(-1)
    wins = torch.zeros((), device=observations.device)
    for other in other_actions:  # one (N, k) pass per draw, not one (N * R, k)
        scores = (nets.phi(observations, other.expand_as(actions)) * mu_next).sum(-1)
        wins = (wins + (true_scores > scores).float().mean()
                + 0.5 * (true_scores == scores).float().mean())
    return wins / len(other_actions)


def action_ranking_text(diagnostics: Mapping[str, Any]) -> str:
    """The action rankings as a progress line's suffix, " (of actions U, near the taken one L)";
    "" when ``diagnostics`` has none (artifacts saved before they were logged)."""
    if "repr/action_ranking_accuracy" not in diagnostics:
        return ""
    return (f" (of actions {float(diagnostics['repr/action_ranking_accuracy']):.3f}, near the "
            f"taken one {float(diagnostics['repr/local_action_ranking_accuracy']):.3f})")


def ranking_actions(actions: np.ndarray, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The other actions of the two action rankings of ``actions`` (N, act_dim): R uniform
    draws in their box, (R, act_dim), and R noisy copies of them clipped to it, (R, N, act_dim)."""
    low, high = actions.min(0), actions.max(0)
    uniform = rng.uniform(low, high, size=(RANDOM_ACTIONS, len(low)))
    noise = rng.normal(size=(RANDOM_ACTIONS, *actions.shape)) * (LOCAL_ACTION_NOISE * (high - low))
    return uniform.astype(np.float32), np.clip(actions + noise, low, high).astype(np.float32)
