"""Dynamics-representation pre-training (paper Sec. 5.1, eqs. 14 and 16).

phi(s, a), mu(s') in R^k are trained so that phi(s,a)^T mu(s') ~ P(s'|s,a) / p_n(s'). On a
batch of B transitions (s_i, a_i, s'_i) ~ D and B negative states s_n,j ~ p_n, the loss
minimised is::

    J = -2 mean_i phi_i^T mu(s'_i)
        + mean_{i,j} (phi_i^T mu(s_n,j))^2
        + lambda mean_i (log max(eps, mean_j phi_i^T mu(s_n,j)))^2

- p_n is the expert state distribution, as in the paper (``negatives="expert"``), or all
  states of D (``negatives="all"``), which matters once auxiliary data is large.
- Every in-batch pair (the B x B matrix) estimates the second term and the inner mean of
  the third, a lower-variance estimator than one negative per row.
- The log term is the paper's: the log of the mean over negatives of phi^T mu, pushing
  E_{p_n}[phi(s,a)^T mu(s_n)] (which should be 1 for a density ratio) towards 1. Reference
  code of the same group sometimes applies it to the positive pair, log(phi_i^T mu(s'_i))^2;
  that is a different regulariser and is not used here. The floor eps only guards log(0).
- phi and mu have non-negative (softplus) heads (:class:`reprdice.nets.PositiveFeatures`),
  so phi^T mu >= 0 everywhere.
- When the batch's own next states are draws from p_n (D is the expert data and
  p_n = expert, or p_n = all states), the other rows' mu(s'_j) are the negatives, with the
  diagonal (the positive pairs) left out so that every pair is independent. This saves one
  of the three network passes. (The next-state marginal of D differs from its state marginal
  only by the first and last state of each episode.)
- States are normalised with statistics of D and carry the absorbing indicator: ReprValueDICE
  evaluates Q, hence phi and mu, on absorbing states.

Diagnostics on held-out transitions (a seeded fraction of D never trained on): ranking
accuracy, the fraction of (i, r) with phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_i)^T mu(s_r) over
random states s_r ~ p_n (0.5 is chance), and the held-out loss. The action ranking
accuracies ask the same of the action: the fraction of (i, r) with
phi(s_i,a_i)^T mu(s'_i) > phi(s_i,a_r)^T mu(s'_i), ties counting half (a phi that ignores
the action scores 0.5), over actions a_r drawn uniformly in the data's action box
(``action_ranking_accuracy``) and over a_i plus Gaussian noise of std
``LOCAL_ACTION_NOISE`` of the box's width (``local_action_ranking_accuracy``). MuJoCo's
dynamics are deterministic, so a model that knew them would score 1 on both. ReprValueDICE's
phi^T omega can prefer one action to a nearby one only as far as phi tells them apart. On
a single expert's data, where the action is a function of the state, nothing in the loss
asks it to. Measured on one demonstration (k = 256, 5k updates): Walker2d 0.63 and 0.50,
Hopper 0.79 and 0.55, while states rank at 0.99 (benchmarks/results/2026-12-18/session25.md).

A trained representation is saved as an artifact directory (:class:`Representation`):
``weights.pt`` (tensors only) and ``representation.json`` (format, k, network sizes, the
normaliser, the config, data provenance, diagnostics, and the sha256 of the weights).
Each file is written atomically and the JSON last, so a directory with a JSON is complete.
While :func:`pretrain` runs, the directory holds its ``checkpoint.pt``, from which an
interrupted pre-training resumes.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reprdice.algos.base import (ImitationData, adam, choice_field, config_from_dict, seeded,
                                 torch_generator)
from reprdice.data import Normalizer, Transitions, TransitionSampler
from reprdice.data.io import atomic_write
from reprdice.nets import (PRECISIONS, DynamicsRepresentation, autocast, check_precision,
                           flush_denormals)

ARTIFACT_FORMAT = "reprdice-representation-v1"
WEIGHTS_FILE, META_FILE = "weights.pt", "representation.json"
CHECKPOINT_FILE = "checkpoint.pt"  # of an interrupted pre-training (pretrain(out=...))
NEGATIVE_SOURCES = ("expert", "all")
RANDOM_ACTIONS = 16  # other actions each held-out transition is ranked against
LOCAL_ACTION_NOISE = 0.05  # std of the local action ranking's noise, as a share of the box's width
# |held-out loss| beyond which a saved representation is reported as diverged on load. Healthy
# ones measured here: -41 to -144 (MuJoCo, k = 256-1024); diverged ones: -2.3e11 (HalfCheetah
# + medium) and -1.9e12 (go2-walk), both with expert negatives and auxiliary data.
DIVERGED_HELDOUT_LOSS = 1e6
EXPERT_NEGATIVES_WITH_AUXILIARY_DATA = (
    "negatives='expert' with auxiliary data: phi^T mu has no bound at auxiliary next states "
    "off the expert states' support (measured: 1e11 on HalfCheetah + 40 medium episodes, "
    "3.5e8 on go2-walk); negatives='all' is the choice that stays finite")


@dataclass(frozen=True)
class RepresentationConfig:
    feature_dim: int = 1024
    """k, the dimension of phi(s,a) and mu(s')."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the phi and mu networks."""
    lr: float = 3e-4
    """Adam learning rate of phi and mu."""
    batch_size: int = 256
    """Transitions (and negatives) per update."""
    log_reg: float = 1.0
    """lambda, weight of the log-mean regulariser."""
    log_floor: float = 1e-6
    """Floor of the mean over negatives before its log (guards log 0 only)."""
    negatives: str = choice_field("expert", NEGATIVE_SOURCES)
    """Noise distribution p_n of the negatives: expert states (the paper's) or all states.

    phi^T mu estimates P(s'|s,a) / p_n(s'), which has no bound where auxiliary next states
    lie off the expert states' support. Measured on go2-walk (17 expert episodes on the
    "real" dynamics, 180 simulator episodes, k = 1024): with expert negatives the positive
    pairs' phi^T mu reached 3.5e8 after 3k updates; with all states, 38."""
    in_batch_negatives: bool = True
    """Use the batch's own next states as negatives where they are draws from p_n."""
    steps: int = 50_000
    """Gradient updates."""
    holdout_fraction: float = 0.05
    """Fraction of transitions held out for the diagnostics."""
    ranking_states: int = 256
    """Random states each held-out transition is ranked against."""
    precision: str = choice_field("float32", PRECISIONS)
    """Matrix products in float32 or bfloat16 (faster on CPUs with AMX and on GPUs)."""

    def __post_init__(self) -> None:
        check_precision(self.precision)
        if self.batch_size < 2:
            raise ValueError("batch_size must be at least 2 (negatives are the other rows)")
        if self.steps < 0:
            raise ValueError(f"steps must be at least 0 (0: untrained phi, mu, a control), "
                             f"got {self.steps}")
        if self.negatives not in NEGATIVE_SOURCES:
            raise ValueError(f"negatives must be one of {', '.join(NEGATIVE_SOURCES)}, "
                             f"got {self.negatives!r}")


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


class RepresentationLearner:
    """Holds phi, mu, their optimiser and samplers; one ``update`` is one gradient step."""

    def __init__(self, config: RepresentationConfig, transitions: Transitions,
                 negative_states: np.ndarray, reuse_next_states: bool, seed: int,
                 device: torch.device) -> None:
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
        self.held_out = None
        if len(held_out):
            norm = self.normalizer
            ranking = rng.choice(len(negative_states), size=config.ranking_states)
            self.held_out = tuple(torch.as_tensor(a, device=self.device) for a in (
                norm(transitions.observations[held_out]), transitions.actions[held_out],
                norm(transitions.next_observations[held_out]), norm(negative_states[ranking])))
            # Drawn after everything else from rng, so the split and the states stay as before.
            self.ranking_actions = tuple(
                torch.as_tensor(a, device=self.device)
                for a in ranking_actions(transitions.actions[held_out], rng))
        obs_dim, act_dim = transitions.observations.shape[1], transitions.actions.shape[1]
        with seeded(seed):
            self.nets = DynamicsRepresentation(obs_dim, act_dim, config.feature_dim,
                                               config.hidden).to(self.device)
        self.optimizer = adam(self.nets.parameters(), lr=config.lr)

    def next_batch(self) -> tuple[Any, torch.Tensor | None]:
        batch = self.sampler.sample()
        if self.reuse_next_states:
            return batch, None
        index = torch.randint(len(self.negative_states), (self.config.batch_size,),
                              generator=self.negative_generator, device=self.device)
        return batch, self.negative_states.index_select(0, index)

    def update(self, batch: tuple[Any, torch.Tensor | None]) -> dict[str, torch.Tensor]:
        transitions, negatives = batch
        phi_head, mu_head = self.nets.phi_net, self.nets.mu_net
        with autocast(self.config.precision, self.device):
            phi = phi_head.unscaled(torch.cat([transitions.observations, transitions.actions], -1))
            if negatives is None:
                mu_next, mu_negative = mu_head.unscaled(transitions.next_observations), None
            else:
                # One pass over next states and negatives together: fewer, larger matmuls.
                mu_all = mu_head.unscaled(torch.cat([transitions.next_observations, negatives]))
                mu_next, mu_negative = mu_all.split(len(negatives))
            loss, metrics = representation_loss(phi, mu_next, mu_negative, self.config.log_reg,
                                                self.config.log_floor,
                                                product_scale=phi_head.scale * mu_head.scale)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return metrics

    @torch.no_grad()
    def diagnostics(self) -> dict[str, torch.Tensor]:
        """Held-out ranking accuracy and loss (negatives: the random p_n states)."""
        if self.held_out is None:
            return {}
        obs, act, next_obs, random_states = self.held_out
        loss, _ = representation_loss(self.nets.phi(obs, act), self.nets.mu(next_obs),
                                      self.nets.mu(random_states), self.config.log_reg,
                                      self.config.log_floor)
        return {"repr/heldout_loss": loss,
                "repr/ranking_accuracy": ranking_accuracy(self.nets, *self.held_out),
                **{f"repr/{name}action_ranking_accuracy": action_ranking_accuracy(
                    self.nets, obs, act, next_obs, others)
                   for name, others in zip(("", "local_"), self.ranking_actions)}}

    def state_dict(self) -> dict[str, Any]:
        return {"nets": self.nets.state_dict(), "optimizer": self.optimizer.state_dict(),
                "sampler": self.sampler.state_dict(),
                "negative_generator": self.negative_generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.nets.load_state_dict(state["nets"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.sampler.load_state_dict(state["sampler"])
        self.negative_generator.set_state(state["negative_generator"])


@dataclass
class Representation:
    """A pre-trained phi, mu with the normaliser of their inputs and where they came from."""

    nets: DynamicsRepresentation
    normalizer: Normalizer
    config: RepresentationConfig
    provenance: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, float] = field(default_factory=dict)

    @property
    def feature_dim(self) -> int:
        return self.nets.feature_dim

    @torch.no_grad()
    def rebased(self, normalizer: Normalizer) -> DynamicsRepresentation:
        """phi and mu as functions of states normalised by ``normalizer`` instead of this
        representation's own normaliser: the same functions of the raw state, exactly.

        With x = (s - m_new) / s_new the representation's input is x * (s_new / s_own) +
        (m_new - m_own) / s_own, an affine map per state coordinate that the first layer of
        each network absorbs (W' = W diag(c), b' = b + W d); actions pass unchanged.
        """
        own, obs_dim = self.normalizer, self.nets.obs_dim
        if normalizer.dim != obs_dim:
            raise ValueError(f"normaliser of {normalizer.dim} coordinates for a representation "
                             f"of {obs_dim}-coordinate states")
        device = next(self.nets.parameters()).device
        scale = torch.as_tensor(normalizer.std / own.std, device=device)
        shift = torch.as_tensor((normalizer.mean - own.mean) / own.std, device=device)
        nets = copy.deepcopy(self.nets)
        for net in (nets.phi_net, nets.mu_net):
            first = net.body[0]
            state_weight = first.weight[:, :obs_dim]
            first.bias += state_weight @ shift
            state_weight *= scale
        return nets

    def to_state(self) -> dict[str, Any]:
        """Everything in plain tensors, lists and dicts (``torch.load(weights_only=True)``)."""
        return {"format": ARTIFACT_FORMAT, "networks": self.nets.config(), "absorbing": True,
                "normalizer": self.normalizer.state_dict(), "config": asdict(self.config),
                "provenance": self.provenance, "diagnostics": self.diagnostics,
                "weights": {k: v.detach().cpu() for k, v in self.nets.state_dict().items()}}

    @classmethod
    def from_state(cls, state: dict[str, Any], device: torch.device | str = "cpu") -> "Representation":
        if state.get("format") != ARTIFACT_FORMAT:
            raise ValueError(f"unknown representation format {state.get('format')!r}")
        nets = DynamicsRepresentation(**state["networks"])
        nets.load_state_dict(state["weights"])
        for parameter in nets.parameters():
            parameter.requires_grad_(False)
        return cls(nets.to(device).eval(), Normalizer.from_state_dict(state["normalizer"]),
                   config_from_dict(RepresentationConfig, state["config"]),
                   state.get("provenance", {}), state.get("diagnostics", {}))

    def save(self, directory: str | Path) -> Path:
        """Write the artifact directory: weights first, then the JSON that names them."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = self.to_state()
        weights = state.pop("weights")
        atomic_write(directory / WEIGHTS_FILE, lambda p: torch.save(weights, p))
        state["weights_sha256"] = hashlib.sha256((directory / WEIGHTS_FILE).read_bytes()).hexdigest()
        atomic_write(directory / META_FILE, lambda p: p.write_text(json.dumps(state, indent=2)))
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: torch.device | str = "cpu") -> "Representation":
        directory = Path(directory)
        meta_path, weights_path = directory / META_FILE, directory / WEIGHTS_FILE
        if not meta_path.is_file() or not weights_path.is_file():
            raise FileNotFoundError(f"{directory}: not a representation artifact "
                                    f"(needs {META_FILE} and {WEIGHTS_FILE})")
        state = json.loads(meta_path.read_text())
        if hashlib.sha256(weights_path.read_bytes()).hexdigest() != state.get("weights_sha256"):
            raise ValueError(f"{directory}: {WEIGHTS_FILE} does not match {META_FILE}")
        state["weights"] = torch.load(weights_path, map_location="cpu", weights_only=True)
        try:
            representation = cls.from_state(state, device)
        except ValueError as error:
            raise ValueError(f"{directory}: {error}") from None
        heldout = representation.diagnostics.get("repr/heldout_loss")
        if heldout is not None and not -DIVERGED_HELDOUT_LOSS < heldout < DIVERGED_HELDOUT_LOSS:
            warnings.warn(f"{directory}: held-out loss {heldout:.3g}, so its pre-training most "
                          f"likely diverged (negatives={representation.config.negatives!r}; "
                          "see RepresentationConfig.negatives)", UserWarning, stacklevel=2)
        return representation

    def check_fits(self, obs_dim: int, act_dim: int, source: str | Path = "") -> None:
        """Raise ValueError unless phi(s, a) and mu(s') take this task's states and actions."""
        # States carry the absorbing indicator as one more coordinate.
        expected, found = (obs_dim + 1, act_dim), (self.nets.obs_dim, self.nets.act_dim)
        if found != expected:
            raise ValueError(f"{source}: representation of (obs_dim+1, act_dim) = {found}, "
                             f"but the data has {expected}")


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
    return RepresentationLearner(config, everything, negatives, reuse, seed, torch.device(device))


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
             device: torch.device | str = "cpu", sink: Any | None = None,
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
