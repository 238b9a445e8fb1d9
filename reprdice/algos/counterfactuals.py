"""Counterfactual negatives for the representation's pre-training (not in the paper): the
next states that other actions would have led to from a row's own state, and the loss term
that pushes phi(s, a)^T mu down at them.

For a row (s, a, s') and counterfactual next states s~'_k (from s under perturbed actions
a~_k), the term added to the pre-training loss at weight beta is::

    C = mean_{valid rows i} mean_k (phi(s_i, a_i)^T mu(s~'_ik))^2

the loss's own quadratic form (its negatives' term) at exactly the states that tell a from
a~. Sign convention: minimised with the loss, so phi^T mu is pushed down there. The
minimiser of the loss becomes P(s'|s,a) / (p_n(s') + beta q(s'|s)), with q the distribution
of the counterfactual next states: still a density ratio, shrunk where other actions from
the same s lead.

Sources of s~':

- ``"data"``: the simulator's, recorded by ``reprdice collect --counterfactuals K``
  (:mod:`reprdice.experts.collect`), for data from a simulator;
- ``"model"``: a one-step model g(s, a) of the next state (:class:`OneStepModel`), fitted
  by least squares on the same transitions while phi, mu train, gives s~' = g(s, a~) under
  fresh perturbed actions each update; no simulator needed. The model's errors are
  negatives too, so phi^T mu may learn to tell the model's states from real ones; the
  diagnostics' swap test with the simulator's own counterfactuals says whether it did.

- temporally near negatives (:func:`temporal_neighbours`, their own weight): the next
  states of the same episode's rows t-w .. t+w, states the system passes near s' that the
  row's own (s, a) did not lead to.

Rows without counterfactuals (absorbing rows, terminal transitions, data without them) are
left out of C.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from reprdice.data import Transitions
from reprdice.nets import mlp


def counterfactual_term(phi: torch.Tensor, mu_counterfactual: torch.Tensor,
                        valid: torch.Tensor, product_scale: float = 1.0,
                        name: str = "counterfactual"
                        ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """C of the module docstring; returns (C, metrics ``repr/{name}_term`` and
    ``repr/{name}_mean``, the mean phi^T mu at the negatives).

    ``phi``: (B, k); ``mu_counterfactual``: (B, K, k); ``valid``: (B,) bool, the rows that
    have counterfactuals, or (B, K), each negative apart (C is then the mean over the valid
    pairs). Every product is multiplied by ``product_scale`` (features may come unscaled).
    Zero when nothing is valid.
    """
    scores = torch.einsum("bk,bjk->bj", phi, mu_counterfactual).float() * product_scale
    weights = valid.to(scores.dtype)
    if weights.dim() == 1:
        weights = weights[:, None].expand_as(scores)
    count = weights.sum().clamp_min(1.0)
    term = (scores.pow(2) * weights).sum() / count
    return term, {f"repr/{name}_term": term.detach(),
                  f"repr/{name}_mean": ((scores * weights).sum() / count).detach()}


def temporal_neighbours(transitions: Transitions, rows: np.ndarray, window: int
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Temporally near negatives of each of ``rows`` (sorted rows of ``transitions``, the
    ones trained on): the positions in ``rows`` of the rows t-window .. t+window (t itself
    left out) of the same episode, (R, 2 window) int64, and which exist, (R, 2 window) bool.
    A neighbour exists when it is a trained row of the same episode and both it and row t
    go from a real state to a real state (their next states are then states the system
    passes through near s', not the absorbing state)."""
    if transitions.episodes is None:
        raise ValueError("temporal negatives need the rows' episodes")
    n = len(transitions)
    position = np.full(n, -1, np.int64)
    position[rows] = np.arange(len(rows))
    real = ((transitions.observations[:, -1] < 0.5) & (transitions.terminals < 0.5)
            if transitions.absorbing else transitions.terminals < 0.5)
    offsets = np.array([d for d in range(-window, window + 1) if d], np.int64)
    others = rows[:, None] + offsets[None, :]
    inside = (others >= 0) & (others < n)
    others = np.clip(others, 0, n - 1)
    valid = (inside & (transitions.episodes[others] == transitions.episodes[rows][:, None])
             & (position[others] >= 0) & real[others] & real[rows][:, None])
    return np.where(valid, position[others], 0), valid


def perturb(actions: torch.Tensor, count: int, noise: tuple[float, float],
            generator: torch.Generator) -> torch.Tensor:
    """(B, count, act_dim) perturbations clip(a + sigma 2 eps, -1, 1) of ``actions``
    (B, act_dim) in [-1, 1], eps ~ N(0, I), sigma ~ U(noise) per draw: the noise std as a
    share of the action box's width, as collection draws them."""
    shape = (len(actions), count)
    sigma = noise[0] + (noise[1] - noise[0]) * torch.rand(
        (*shape, 1), generator=generator, device=actions.device)
    eps = torch.randn((*shape, actions.shape[1]), generator=generator, device=actions.device)
    return (actions[:, None, :] + sigma * 2.0 * eps).clamp(-1.0, 1.0)


def real_transition_rows(observations: torch.Tensor, terminals: torch.Tensor) -> torch.Tensor:
    """(B,) bool: rows from a real state (absorbing indicator, the last coordinate, 0) whose
    next state is real too (not terminal): where counterfactuals exist."""
    return (observations[:, -1] < 0.5) & (terminals < 0.5)


class OneStepModel(nn.Module):
    """g(s, a) = s + MLP(s, a): the next state's real coordinates in normalised units (the
    absorbing indicator, states' last coordinate, stays 0: counterfactual next states are
    real states)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, obs_dim - 1)

    def forward(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(..., obs_dim) next states of (..., obs_dim) states and (..., act_dim) actions."""
        delta = self.net(torch.cat([observations, actions], -1))
        following = observations[..., :-1] + delta
        return torch.cat([following, torch.zeros_like(following[..., :1])], -1)

    def loss(self, observations: torch.Tensor, actions: torch.Tensor,
             next_observations: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Mean squared error of g on the ``valid`` rows (zero when there are none)."""
        error = (self(observations, actions) - next_observations)[..., :-1].pow(2).mean(-1)
        weights = valid.to(error.dtype)
        return (error * weights).sum() / weights.sum().clamp_min(1.0)

    @torch.no_grad()
    def counterfactuals(self, observations: torch.Tensor, actions: torch.Tensor, count: int,
                        noise: tuple[float, float], generator: torch.Generator) -> torch.Tensor:
        """(B, count, obs_dim) predicted next states under :func:`perturb`'s actions."""
        others = perturb(actions, count, noise, generator)
        states = observations[:, None, :].expand(-1, count, -1)
        return self(states, others)
