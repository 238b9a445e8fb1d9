"""Dynamics-representation pre-training, the maths (paper Sec. 5.1, eqs. repr_learning and
practical_repr_learning): the config, the loss and one learner update. The loop that runs
it, checkpoints and resumes is :func:`reprdice.training.pretraining.pretrain`; the trained
phi, mu become a :class:`reprdice.algos.representation_artifact.Representation`.

phi(s, a), mu(s') in R^k are trained so that phi(s,a)^T mu(s') ~ P(s'|s,a) / p_n(s'). On a
batch of B transitions (s_i, a_i, s'_i) ~ D and B negative states s_n,j ~ p_n, the loss
minimised is::

    J = -2 mean_i phi_i^T mu(s'_i)
        + mean_{i,j} (phi_i^T mu(s_n,j))^2
        + lambda mean_i (log max(eps, mean_j phi_i^T mu(s_n,j)))^2

Sign convention: J is minimised; phi^T mu is a non-negative density-ratio estimate, pushed
up on true next states (first term) and down on negatives (second).

- p_n is the expert state distribution, as in the paper (``negatives="expert"``), or all
  states of D (``negatives="all"``, not in the paper): with auxiliary data, phi^T mu
  estimates P(s'|s,a) / p_n(s'), which has no bound where auxiliary next states lie off
  the expert states' support.
- Every in-batch pair (the B x B matrix) estimates the second term and the inner mean of
  the third, a lower-variance estimator than one negative per row.
- The log term is the paper's: the log of the mean over negatives of phi^T mu, pushing
  E_{p_n}[phi(s,a)^T mu(s_n)] (which should be 1 for a density ratio) towards 1. Deviation
  from reference code of the same group, which sometimes applies it to the positive pair,
  log(phi_i^T mu(s'_i))^2: that is a different regulariser and is not used here. The floor
  eps only guards log(0).
- phi and mu have non-negative (softplus) heads (:class:`reprdice.nets.FeatureHead`; ``signed_phi`` gives phi a plain linear head),
  so phi^T mu >= 0 everywhere.
- When the batch's own next states are draws from p_n (D is the expert data and
  p_n = expert, or p_n = all states), the other rows' mu(s'_j) are the negatives, with the
  diagonal (the positive pairs) left out so that every pair is independent. This saves one
  of the three network passes. (The next-state marginal of D differs from its state marginal
  only by the first and last state of each episode.)
- States are normalised with statistics of D and carry the absorbing indicator: ReprValueDICE
  evaluates Q, hence phi and mu, on absorbing states.
- The held-out diagnostics (:mod:`reprdice.evaluation.ranking`) are computed on a seeded
  fraction of D that is never trained on, over all of it and, with auxiliary data, over
  its expert and auxiliary rows apart.
- Counterfactual negatives (``counterfactual_weight`` beta > 0, not in the paper): the
  next states s~'_k that perturbed actions a~_k lead to from the row's own s, from the
  data (a simulator's) or from a one-step model fitted alongside; the loss adds
  beta mean_i mean_k (phi_i^T mu(s~'_ik))^2 (:mod:`reprdice.algos.counterfactuals`), the
  same quadratic form as the negatives' term, at exactly the states that tell a from a~.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from reprdice.algos.base import ImitationData, adam, seeded, torch_generator
from reprdice.algos.counterfactuals import (ExtraNegatives, OneStepModel,
                                            counterfactual_pairs_term, counterfactual_term,
                                            real_transition_rows, temporal_neighbours)
from reprdice.config import option
from reprdice.data import Normalizer, Transitions, TransitionSampler, counterfactual_table
from reprdice.evaluation.ranking import HeldOutRankings
from reprdice.nets import PRECISIONS, DynamicsRepresentation, autocast

NEGATIVE_SOURCES = ("expert", "all")
EXPERT_NEGATIVES_WITH_AUXILIARY_DATA = (
    "negatives='expert' with auxiliary data: phi^T mu has no bound at auxiliary next states "
    "off the expert states' support; negatives='all' keeps it finite")


@dataclass(frozen=True)
class RepresentationConfig(ExtraNegatives):
    feature_dim: int = option(1024, ge=1, le=65_536)
    """k, the dimension of phi(s,a) and mu(s')."""
    hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden layer widths of the phi and mu networks."""
    lr: float = option(3e-4, gt=0.0)
    """Adam learning rate of phi and mu."""
    batch_size: int = option(256, ge=2, le=65_536)
    """Transitions (and negatives) per update; at least 2, as the negatives are the other
    rows."""
    log_reg: float = option(1.0, ge=0.0)
    """lambda, weight of the log-mean regulariser."""
    log_floor: float = option(1e-6, gt=0.0)
    """Floor of the mean over negatives before its log (guards log 0 only)."""
    negatives: str = option("expert", choices=NEGATIVE_SOURCES)
    """Noise distribution p_n of the negatives: expert states (the paper's) or all states
    (bounded where auxiliary next states lie off the expert states' support)."""
    in_batch_negatives: bool = True
    """Use the batch's own next states as negatives where they are draws from p_n."""
    steps: int = option(50_000, ge=0, le=10**9)
    """Gradient updates (0: the untrained phi, mu, an ablation's control)."""
    holdout_fraction: float = option(0.05, gt=0.0, lt=1.0)
    """Fraction of transitions held out for the diagnostics."""
    ranking_states: int = option(256, ge=1, le=65_536)
    """Random states each held-out transition is ranked against."""
    precision: str = option("float32", choices=PRECISIONS)
    """Matrix products in float32 or bfloat16 (faster on CPUs with AMX and on GPUs)."""
    signed_phi: bool = False
    """phi(s, a) with a linear head instead of the softplus, features of either sign (mu
    stays non-negative, as ReprValueDICE's log term needs); phi^T mu may then be negative.
    Not in the paper."""


def representation_loss(phi: torch.Tensor, mu_next: torch.Tensor,
                        mu_negative: torch.Tensor | None, log_reg: float,
                        log_floor: float = 1e-6, product_scale: float = 1.0
                        ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The practical pre-training loss (module docstring); returns (loss, metrics).

    ``phi``: (B, k) features of (s_i, a_i); ``mu_next``: (B, k) of s'_i; ``mu_negative``:
    (N, k) of independent negatives, or None to use the other rows of ``mu_next``. Every
    product phi^T mu is multiplied by ``product_scale``: features may come unscaled, and the
    scale is then applied to (B, B) products instead of (B, k) features.
    """
    # .float(): under bfloat16 autocast the products come out in bfloat16; reduce in float32.
    if mu_negative is None:
        gram = (phi @ mu_next.T).float() * product_scale
        positive = gram.diagonal()
        b = gram.shape[0]
        negative_sq = (gram.pow(2).sum() - positive.pow(2).sum()) / (b * (b - 1))
        negative_mean = (gram.sum(1) - positive) / (b - 1)
    else:
        positive = (phi * mu_next).float().sum(-1) * product_scale
        gram = (phi @ mu_negative.T).float() * product_scale
        negative_sq = gram.pow(2).mean()
        negative_mean = gram.mean(1)
    log_term = torch.log(negative_mean.clamp_min(log_floor)).pow(2).mean()
    contrastive = -2.0 * positive.mean() + negative_sq
    loss = contrastive + log_reg * log_term
    return loss, {"repr/loss": loss.detach(), "repr/contrastive": contrastive.detach(),
                  "repr/log_term": log_term.detach(), "repr/positive": positive.mean().detach(),
                  "repr/negative_mean": negative_mean.mean().detach()}


class RepresentationLearner:
    """Holds phi, mu, their optimiser and samplers; one ``update`` is one gradient step."""

    def __init__(self, config: RepresentationConfig, transitions: Transitions,
                 negative_states: np.ndarray, reuse_next_states: bool, seed: int,
                 device: torch.device, expert_rows: int | None = None) -> None:
        """``expert_rows``: the first rows of ``transitions`` that are expert data, the rest
        auxiliary (None: a single source); the diagnostics are then also reported per source."""
        self.config, self.device = config, torch.device(device)
        self.normalizer = Normalizer.fit(transitions.observations, absorbing=True)
        rng = np.random.default_rng([seed, 1])
        order = rng.permutation(len(transitions))
        n_holdout = int(round(config.holdout_fraction * len(transitions)))
        n_holdout = min(max(n_holdout, 1 if config.holdout_fraction > 0 else 0),
                        len(transitions) - 2, 1024)
        held_out, train_rows = order[:max(n_holdout, 0)], np.sort(order[max(n_holdout, 0):])
        self.sampler = TransitionSampler(transitions, self.normalizer, config.batch_size,
                                         seed, self.device, rows=train_rows)
        self.reuse_next_states = reuse_next_states and config.in_batch_negatives
        self.negative_states = torch.as_tensor(self.normalizer(negative_states), device=self.device)
        self.negative_generator = torch_generator(seed, 2, self.device)
        self.counterfactuals = counterfactual_table(transitions, train_rows, self.normalizer,
                                                    self.device)
        from_data = config.counterfactual_weight > 0 and config.counterfactual_source == "data"
        if from_data and self.counterfactuals is None:
            raise ValueError("counterfactual_weight > 0 with counterfactual_source='data' needs "
                             "data collected with counterfactuals (reprdice collect "
                             "--counterfactuals K); counterfactual_source='model' needs none")
        self.temporal = None
        if config.temporal_weight > 0:
            self.temporal = tuple(torch.as_tensor(a, device=self.device) for a in
                                  temporal_neighbours(transitions, train_rows, config.temporal_window))
        # Drawn after the split from rng, so the split and the held-out draws stay as before.
        self.held_out = (HeldOutRankings(transitions, held_out, negative_states,
                                         config.ranking_states, self.normalizer, rng,
                                         self.device, expert_rows) if len(held_out) else None)
        obs_dim, act_dim = transitions.observations.shape[1], transitions.actions.shape[1]
        with seeded(seed):
            self.nets = DynamicsRepresentation(obs_dim, act_dim, config.feature_dim,
                                               config.hidden, config.signed_phi).to(self.device)
            # The one-step model of the "model" counterfactual source, trained alongside.
            self.model = (OneStepModel(obs_dim, act_dim, config.hidden).to(self.device)
                          if config.counterfactual_weight > 0
                          and config.counterfactual_source == "model" else None)
        parameters = [*self.nets.parameters(),
                      *(self.model.parameters() if self.model is not None else ())]
        self.optimizer = adam(parameters, lr=config.lr)
        self.counterfactual_generator = torch_generator(seed, 3, self.device)

    def next_batch(self) -> tuple[Any, torch.Tensor | None, tuple[torch.Tensor, torch.Tensor] | None]:
        """The batch, its negatives (None: the other rows' next states) and, with
        ``counterfactual_weight``, its rows' counterfactual next states and validity."""
        index = self.sampler.sample_index()
        batch = self.sampler.take(index)
        counterfactual = None
        # (next states (B, K, obs_dim), valid (B,), actions (B, K, act_dim)) of the rows.
        if self.model is not None:
            others, following = self.model.counterfactuals(
                batch.observations, batch.actions, self.config.counterfactual_count,
                self.config.counterfactual_noise, self.counterfactual_generator)
            counterfactual = (following, real_transition_rows(batch.observations, batch.terminals),
                              others)
        elif self.config.counterfactual_weight > 0:
            others, following, valid = self.counterfactuals
            counterfactual = tuple(t.index_select(0, index) for t in (following, valid, others))
        if self.temporal is not None:
            near, valid = (table.index_select(0, index) for table in self.temporal)
            states = self.sampler.table.next_observations.index_select(0, near.reshape(-1))
            counterfactual = (counterfactual, (states.reshape(*near.shape, -1), valid))
        else:
            counterfactual = (counterfactual, None)
        if self.reuse_next_states:
            return batch, None, counterfactual
        negatives = torch.randint(len(self.negative_states), (self.config.batch_size,),
                                  generator=self.negative_generator, device=self.device)
        return batch, self.negative_states.index_select(0, negatives), counterfactual

    def update(self, batch: tuple[Any, torch.Tensor | None, Any]) -> dict[str, torch.Tensor]:
        transitions, negatives, (counterfactual, temporal) = batch
        phi_head, mu_head = self.nets.phi_net, self.nets.mu_net
        scale = phi_head.scale * mu_head.scale
        with autocast(self.config.precision, self.device):
            phi = phi_head.unscaled(torch.cat([transitions.observations, transitions.actions], -1))
            # One mu pass over next states, negatives and counterfactual next states
            # together: fewer, larger matmuls.
            parts = [transitions.next_observations]
            if negatives is not None:
                parts.append(negatives)
            extra = [(name, pair[0], pair[1], weight) for name, pair, weight in (
                ("counterfactual", counterfactual, self.config.counterfactual_weight),
                ("temporal", temporal, self.config.temporal_weight)) if pair is not None]
            parts += [states.reshape(-1, states.shape[-1]) for _, states, _, _ in extra]
            mu_all = mu_head.unscaled(torch.cat(parts) if len(parts) > 1 else parts[0])
            mu_next, mu_all = mu_all[:len(phi)], mu_all[len(phi):]
            mu_negative = None
            if negatives is not None:
                mu_negative, mu_all = mu_all[:len(negatives)], mu_all[len(negatives):]
            loss, metrics = representation_loss(phi, mu_next, mu_negative, self.config.log_reg,
                                                self.config.log_floor, product_scale=scale)
            for name, states, valid, weight in extra:
                count = states.shape[0] * states.shape[1]
                mu_extra = mu_all[:count].reshape(*states.shape[:2], -1)
                mu_all = mu_all[count:]
                if name == "counterfactual" and self.config.counterfactual_pairs:
                    others = counterfactual[2]
                    repeated = transitions.observations[:, None].expand(-1, others.shape[1], -1)
                    phi_other = phi_head.unscaled(torch.cat([repeated, others], -1))
                    term, term_metrics = counterfactual_pairs_term(
                        phi, phi_other, mu_next, mu_extra, valid, scale)
                else:
                    term, term_metrics = counterfactual_term(phi, mu_extra, valid, scale, name)
                loss = loss + weight * term
                metrics.update(term_metrics, **{"repr/loss": loss.detach()})
        if self.model is not None:
            # The model's own least squares; its counterfactuals above carry no gradient.
            model_loss = self.model.loss(transitions.observations, transitions.actions,
                                         transitions.next_observations, counterfactual[1])
            loss = loss + model_loss
            metrics["repr/model_mse"] = model_loss.detach()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return metrics

    @torch.no_grad()
    def diagnostics(self) -> dict[str, torch.Tensor]:
        """Held-out ranking accuracy and loss (negatives: the random p_n states)."""
        if self.held_out is None:
            return {}
        held = self.held_out
        loss, _ = representation_loss(
            self.nets.phi(held.observations, held.actions), self.nets.mu(held.next_observations),
            self.nets.mu(held.random_states), self.config.log_reg, self.config.log_floor)
        return {"repr/heldout_loss": loss, **held(self.nets)}

    def state_dict(self) -> dict[str, Any]:
        return {"nets": self.nets.state_dict(), "optimizer": self.optimizer.state_dict(),
                "sampler": self.sampler.state_dict(),
                "negative_generator": self.negative_generator.get_state(),
                "model": self.model.state_dict() if self.model is not None else None,
                "counterfactual_generator": self.counterfactual_generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.nets.load_state_dict(state["nets"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.sampler.load_state_dict(state["sampler"])
        self.negative_generator.set_state(state["negative_generator"])
        if self.model is not None:
            self.model.load_state_dict(state["model"])
            self.counterfactual_generator.set_state(state["counterfactual_generator"])


def make_learner(data: ImitationData, config: RepresentationConfig, seed: int,
                 device: torch.device | str) -> RepresentationLearner:
    """Transitions of all data (expert and auxiliary), negatives from p_n."""
    everything = data.all_episodes().transitions(absorbing=True)
    if config.negatives == "expert":
        if data.auxiliary is not None:
            warnings.warn(EXPERT_NEGATIVES_WITH_AUXILIARY_DATA, UserWarning, stacklevel=3)
        negatives = data.expert.transitions(absorbing=True).observations
    else:
        negatives = everything.observations
    reuse = config.negatives == "all" or data.auxiliary is None
    expert_rows = len(data.expert.transitions(absorbing=True)) if data.auxiliary is not None else None
    return RepresentationLearner(config, everything, negatives, reuse, seed,
                                 torch.device(device), expert_rows)
