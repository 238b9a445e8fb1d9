"""Ranking diagnostics of a dynamics representation phi(s, a), mu(s'), on held-out
transitions: can phi(s,a)^T mu(s') tell the true next state from others, and the taken
action from others?

- (c) State ranking, ``ranking_accuracy``: the fraction of (i, r) with
  phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_i)^T mu(s_r) over random states s_r ~ p_n.
- (a) Action rankings, ``action_ranking_accuracy``: the fraction of (i, r) with
  phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_r)^T mu(s'_i), over actions a_r drawn uniformly in the
  data's action box and over a_i plus Gaussian noise whose std is 5 %, 20 % and 50 % of the
  box's width (:data:`ACTION_NOISE_LEVELS`), clipped to the box.
- (b) The swap test, ``swap_accuracy``, with a counterfactual pair from the simulator: from
  s, action a led to s' and a perturbed action a~ to s~'; the fraction of rows with
  phi(s,a)^T mu(s') + phi(s,a~)^T mu(s~') > phi(s,a)^T mu(s~') + phi(s,a~)^T mu(s').
  Unlike (a) it asks phi to explain the counterfactual next state too, so a phi that
  only learned "the taken action is likelier" does not pass it.

Ties count half everywhere, so chance is 0.5: a phi that ignores the action scores 0.5 on
(a) and (b). MuJoCo's dynamics are deterministic, so a model that knew them would score 1
on all of them.

ReprValueDICE's phi^T omega can prefer one action to a nearby one only as far as phi tells
them apart. On a single expert's data, where the action is a function of the state,
nothing in the pre-training loss asks it to, and the action rankings measure how far it does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import torch

from reprdice.data import Normalizer, Transitions, counterfactual_table

RANDOM_ACTIONS = 16  # other actions each held-out transition is ranked against
ACTION_NOISE_LEVELS = (0.05, 0.2, 0.5)  # stds of the local rankings' noise, shares of the box's width
# Diagnostic names of the action rankings: the uniform one, then one per noise level; the
# first two are the names the pre-training logged before the other levels were added.
ACTION_RANKINGS = ("action_ranking_accuracy", "local_action_ranking_accuracy",
                   "action_ranking_20", "action_ranking_50")


class Features(Protocol):
    """What the diagnostics need of a representation (a DynamicsRepresentation, or any pair
    of feature maps)."""

    def phi(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor: ...

    def mu(self, observations: torch.Tensor) -> torch.Tensor: ...


def _wins(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """Share of rows where first > second, ties counting half."""
    return (first > second).float().mean() + 0.5 * (first == second).float().mean()


@torch.no_grad()
def ranking_accuracy(nets: Features, observations: torch.Tensor,
                     actions: torch.Tensor, next_observations: torch.Tensor,
                     random_states: torch.Tensor) -> torch.Tensor:
    """(c): fraction of (i, r) where phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_i)^T mu(s_r)."""
    phi = nets.phi(observations, actions)
    true_scores = (phi * nets.mu(next_observations)).sum(-1, keepdim=True)
    random_scores = phi @ nets.mu(random_states).T
    return (true_scores > random_scores).float().mean()


@torch.no_grad()
def action_ranking_accuracy(nets: Features, observations: torch.Tensor,
                            actions: torch.Tensor, next_observations: torch.Tensor,
                            other_actions: torch.Tensor) -> torch.Tensor:
    """(a): fraction of (i, r) where phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_r)^T mu(s'_i), ties
    half: 0.5 when phi ignores the action, 1 when the taken action always explains s' best.
    ``other_actions`` is (R, act_dim), the same R actions for every row, or (R, N, act_dim),
    R actions of each row's own."""
    mu_next = nets.mu(next_observations)
    true_scores = (nets.phi(observations, actions) * mu_next).sum(-1)
    wins = torch.zeros((), device=observations.device)
    for other in other_actions:  # one (N, k) pass per draw, not one (N * R, k)
        scores = (nets.phi(observations, other.expand_as(actions)) * mu_next).sum(-1)
        wins = wins + _wins(true_scores, scores)
    return wins / len(other_actions)


@torch.no_grad()
def swap_accuracy(nets: Features, observations: torch.Tensor, actions: torch.Tensor,
                  next_observations: torch.Tensor, counterfactual_actions: torch.Tensor,
                  counterfactual_next_observations: torch.Tensor) -> torch.Tensor:
    """(b): the swap test over rows i and counterfactuals k ((N, K, act_dim) actions a~ and
    (N, K, obs_dim) the next states s~' they led to), ties half."""
    phi = nets.phi(observations, actions)
    mu_next = nets.mu(next_observations)
    true_taken = (phi * mu_next).sum(-1)
    wins = torch.zeros((), device=observations.device)
    for k in range(counterfactual_actions.shape[1]):
        phi_other = nets.phi(observations, counterfactual_actions[:, k])
        mu_other = nets.mu(counterfactual_next_observations[:, k])
        matched = true_taken + (phi_other * mu_other).sum(-1)
        swapped = (phi * mu_other).sum(-1) + (phi_other * mu_next).sum(-1)
        wins = wins + _wins(matched, swapped)
    return wins / counterfactual_actions.shape[1]


def ranking_actions(actions: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """The other actions of the action rankings of ``actions`` (N, act_dim), in the order of
    :data:`ACTION_RANKINGS`: R uniform draws in their box, (R, act_dim), then R noisy copies
    of them clipped to it at each of :data:`ACTION_NOISE_LEVELS`, (R, N, act_dim)."""
    low, high = actions.min(0), actions.max(0)
    drawn = [rng.uniform(low, high, size=(RANDOM_ACTIONS, len(low)))]
    for level in ACTION_NOISE_LEVELS:
        noise = rng.normal(size=(RANDOM_ACTIONS, *actions.shape)) * (level * (high - low))
        drawn.append(np.clip(actions + noise, low, high))
    return [array.astype(np.float32) for array in drawn]


@torch.no_grad()
def ranking_diagnostics(nets: Features, observations: torch.Tensor, actions: torch.Tensor,
                        next_observations: torch.Tensor, random_states: torch.Tensor,
                        other_actions: list[torch.Tensor],
                        prefix: str = "repr/") -> dict[str, torch.Tensor]:
    """(c) and every (a) of :func:`ranking_actions`' ``other_actions``, as
    ``{prefix}ranking_accuracy`` and ``{prefix}`` + each of :data:`ACTION_RANKINGS`."""
    out = {f"{prefix}ranking_accuracy": ranking_accuracy(nets, observations, actions,
                                                         next_observations, random_states)}
    for name, others in zip(ACTION_RANKINGS, other_actions):
        out[prefix + name] = action_ranking_accuracy(nets, observations, actions,
                                                     next_observations, others)
    return out


class HeldOutRankings:
    """The rankings of a pre-training's held-out rows, drawn once: their normalised
    (s, a, s'), random states from p_n, the other actions of every (a), the data's
    counterfactuals for (b) and, with ``expert_rows``, which rows are expert data.

    ``rng`` draws the random states, then the actions, in that order.
    """

    def __init__(self, transitions: Transitions, rows: np.ndarray, negative_states: np.ndarray,
                 random_state_count: int, normalizer: Normalizer, rng: np.random.Generator,
                 device: torch.device, expert_rows: int | None = None) -> None:
        chosen = rng.choice(len(negative_states), size=random_state_count)
        self.observations, self.actions, self.next_observations, self.random_states = (
            torch.as_tensor(a, device=device) for a in (
                normalizer(transitions.observations[rows]), transitions.actions[rows],
                normalizer(transitions.next_observations[rows]),
                normalizer(negative_states[chosen])))
        self.other_actions = [torch.as_tensor(a, device=device)
                              for a in ranking_actions(transitions.actions[rows], rng)]
        self.counterfactuals = counterfactual_table(transitions, rows, normalizer, device)
        everything = torch.ones(len(rows), dtype=torch.bool, device=device)
        self.sources = {"": everything}  # diagnostic name prefix -> rows
        if expert_rows is not None and 0 < expert_rows < len(transitions):
            is_expert = torch.as_tensor(rows < expert_rows, device=device)
            self.sources.update({"expert_": is_expert, "auxiliary_": ~is_expert})

    @torch.no_grad()
    def __call__(self, nets: Features) -> dict[str, torch.Tensor]:
        """``repr/{source}{name}`` for every source (all rows, and expert and auxiliary
        rows apart) and ranking; the swap test where rows have counterfactuals."""
        out: dict[str, torch.Tensor] = {}
        s, a, s_next = self.observations, self.actions, self.next_observations
        for prefix, rows in self.sources.items():
            if not rows.any():
                continue
            out.update(ranking_diagnostics(
                nets, s[rows], a[rows], s_next[rows], self.random_states,
                [others if others.dim() == 2 else others[:, rows] for others in self.other_actions],
                prefix=f"repr/{prefix}"))
            if self.counterfactuals is not None:
                cf_actions, cf_next, valid = self.counterfactuals
                keep = rows & valid  # the swap test needs a counterfactual pair
                if keep.any():
                    out[f"repr/{prefix}swap_accuracy"] = swap_accuracy(
                        nets, s[keep], a[keep], s_next[keep], cf_actions[keep], cf_next[keep])
        return out


def action_ranking_text(diagnostics: Mapping[str, Any]) -> str:
    """The action rankings as a progress line's suffix, " (of actions U, near the taken one
    at 5/20/50 %: A / B / C; swap test S)"; "" when ``diagnostics`` has none (artifacts
    saved before they were logged)."""
    if "repr/action_ranking_accuracy" not in diagnostics:
        return ""
    local = [diagnostics.get(f"repr/{name}") for name in ACTION_RANKINGS[1:]]
    levels = "/".join(f"{round(100 * level)}" for level, value
                      in zip(ACTION_NOISE_LEVELS, local) if value is not None)
    text = (f" (of actions {float(diagnostics['repr/action_ranking_accuracy']):.3f}, near the "
            f"taken one at {levels} %: "
            + " / ".join(f"{float(v):.3f}" for v in local if v is not None))
    if "repr/swap_accuracy" in diagnostics:
        text += f"; swap test {float(diagnostics['repr/swap_accuracy']):.3f}"
    return text + ")"
