"""Behaviour cloning: maximum likelihood of the expert's actions under a tanh-Gaussian actor.

Objective (minimised)::

    L(pi) = -E_{(s,a)~D_E}[log pi(a|s)] + c_orth * R_orth(pi)

with R_orth the orthogonal regulariser of :func:`reprdice.nets.orthogonal_regularization`,
which ValueDICE found important with a single demonstration. Expert actions are clipped to
(-1 + 1e-5, 1 - 1e-5) before the atanh of the likelihood. Absorbing-state rows are never
used: nothing is decided there. States are normalised with statistics of the expert data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch

from reprdice.algos.base import ImitationData, seeded
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.nets import TanhGaussianActor, orthogonal_regularization
from reprdice.config import Config, option
from reprdice.policies import ActorPolicy


@dataclass(frozen=True)
class BCConfig(Config):
    hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden layer widths of the actor."""
    lr: float = option(1e-3, gt=0.0)
    """Adam learning rate of the actor."""
    orthogonal_reg: float = option(1e-4, ge=0.0)
    """Weight of the orthogonal regulariser on the actor's weights."""
    batch_size: int = option(256, ge=1, le=65_536)
    """Expert transitions per update."""
    weight_decay: float = option(0.0, ge=0.0)
    """L2 weight decay of Adam (added to the gradient), the regularised BC of Li et al.,
    "Rethinking ValueDice" (2022); 0 keeps the plain BC of the ValueDICE paper."""


def bc_loss(actor: TanhGaussianActor, observations: torch.Tensor, actions: torch.Tensor,
            orthogonal_reg: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Negative log-likelihood plus orthogonal regulariser; returns (loss, metrics)."""
    nll = -actor.log_prob(observations, actions).mean()
    reg = orthogonal_regularization(actor)
    loss = nll + orthogonal_reg * reg
    return loss, {"bc/nll": nll.detach(), "bc/orthogonal_reg": reg.detach(),
                  "bc/loss": loss.detach()}


class BC:
    def __init__(self, config: BCConfig, normalizer: Normalizer, sampler: TransitionSampler,
                 obs_dim: int, act_dim: int, seed: int, device: torch.device) -> None:
        self.config, self.normalizer, self.sampler, self.device = config, normalizer, sampler, device
        with seeded(seed):
            self.actor = TanhGaussianActor(obs_dim, act_dim, config.hidden).to(device)
        self.optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.lr,
                                          weight_decay=config.weight_decay)

    @classmethod
    def from_data(cls, data: ImitationData, config: BCConfig, seed: int,
                  device: torch.device) -> "BC":
        transitions = data.expert.transitions(absorbing=False)
        normalizer = Normalizer.fit(transitions.observations)
        sampler = TransitionSampler(transitions, normalizer, config.batch_size, seed, device)
        return cls(config, normalizer, sampler, data.obs_dim, data.act_dim, seed, device)

    def next_batch(self) -> Batch:
        return self.sampler.sample()

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        loss, metrics = bc_loss(self.actor, batch.observations, batch.actions,
                                self.config.orthogonal_reg)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return metrics

    def policy(self) -> ActorPolicy:
        return ActorPolicy(self.actor, self.normalizer, absorbing=False, device=self.device)

    def state_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "actor": self.actor.state_dict(),
                "optimizer": self.optimizer.state_dict(), "sampler": self.sampler.state_dict(),
                "normalizer": self.normalizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.sampler.load_state_dict(state["sampler"])
