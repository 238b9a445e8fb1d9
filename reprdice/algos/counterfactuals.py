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

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from reprdice.config import Config, OptionError, option
from reprdice.data import Transitions
from reprdice.nets import mlp

COUNTERFACTUAL_SOURCES = ("data", "model")


@dataclass(frozen=True)
class ExtraNegatives(Config):
    """The representation config's options for negatives beyond the paper's random states
    (:class:`reprdice.algos.representation.RepresentationConfig` inherits them); all off
    by default."""

    temporal_weight: float = option(0.0, ge=0.0)
    """Weight of temporally near negatives: the same quadratic form at the next states of
    the rows t-w .. t+w of row t's episode (``temporal_window`` w); 0 leaves them out (the
    paper's loss). Not in the paper."""
    temporal_window: int = option(3, ge=1, le=100)
    """w, the rows either side of a row whose next states are its temporal negatives."""
    counterfactual_weight: float = option(0.0, ge=0.0)
    """beta: weight of the counterfactual negatives, beta mean_k (phi(s,a)^T mu(s~'_k))^2
    per row over next states s~'_k that perturbed actions lead to from the row's state; 0
    leaves them out (the paper's loss). Not in the paper: this product's extension."""
    counterfactual_source: str = option("data", choices=COUNTERFACTUAL_SOURCES)
    """Where s~'_k come from: the data's (a simulator's, recorded by collect
    --counterfactuals K), or a one-step model g(s, a) fitted on the same transitions
    alongside phi and mu, s~' = g(s, a~) (no simulator needed)."""
    counterfactual_pairs: bool = False
    """Also take each counterfactual (s, a~_k, s~'_k) as a positive pair, every other
    pairing of a row's actions and next states as a negative (instead of the negatives
    alone): phi must explain each counterfactual next state by its own action. Not in the
    paper."""
    counterfactual_count: int = option(4, ge=1, le=64)
    """K, counterfactual actions per row with the model source."""
    counterfactual_noise: tuple[float, float] = option((0.2, 0.5), item_ge=0.0)
    """The model source's perturbations a~ = clip(a + sigma 2 eps, -1, 1): sigma uniform in
    (low, high), as a share of the action box's width."""

    def __post_init__(self) -> None:
        super().__post_init__()
        low, high = self.counterfactual_noise
        if low > high:
            raise OptionError("counterfactual_noise", f"low {low} is above high {high}")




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


def counterfactual_pairs_term(phi: torch.Tensor, phi_counterfactual: torch.Tensor,
                              mu_next: torch.Tensor, mu_counterfactual: torch.Tensor,
                              valid: torch.Tensor, product_scale: float = 1.0
                              ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The counterfactuals as pairs: per valid row, over its K + 1 actions (a, a~_1..a~_K)
    and the next states they led to (s', s~'_1..s~'_K), with M_jl = phi(s, a_j)^T mu(s'_l)::

        P = -2 mean_{k >= 1} M_kk + mean_{j != l} M_jl^2

    (the matched pair (a, s') is the main loss's positive already). Every counterfactual
    next state is then a positive for its own action and a negative for the others, so
    phi^T mu cannot just be pushed down on states off the data: it has to tell the actions
    apart. ``phi``, ``mu_next``: (B, k); ``phi_counterfactual``, ``mu_counterfactual``:
    (B, K, k); ``valid``: (B,) bool. Returns (P averaged over the valid rows, metrics)."""
    phis = torch.cat([phi[:, None], phi_counterfactual], 1)
    mus = torch.cat([mu_next[:, None], mu_counterfactual], 1)
    scores = torch.einsum("bjk,blk->bjl", phis, mus).float() * product_scale
    groups = scores.shape[1]
    diagonal = scores.diagonal(dim1=1, dim2=2)
    off_squares = (scores.pow(2).sum((1, 2)) - diagonal.pow(2).sum(1)) / (groups * (groups - 1))
    per_row = -2.0 * diagonal[:, 1:].mean(1) + off_squares
    weights = valid.to(per_row.dtype)
    count = weights.sum().clamp_min(1.0)
    term = (per_row * weights).sum() / count
    return term, {"repr/counterfactual_term": term.detach(),
                  "repr/counterfactual_positive": ((diagonal[:, 1:].mean(1) * weights).sum()
                                                   / count).detach()}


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
                        noise: tuple[float, float], generator: torch.Generator
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`perturb`'s (B, count, act_dim) actions and the (B, count, obs_dim) next
        states the model predicts under them."""
        others = perturb(actions, count, noise, generator)
        states = observations[:, None, :].expand(-1, count, -1)
        return others, self(states, others)
