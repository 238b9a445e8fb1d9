"""DWBC, discriminator-weighted behaviour cloning (Xu, Zhan, Yin and Qin, ICML 2022).

D_E are the expert transitions, D_O the auxiliary (unlabelled) ones. A discriminator
d(s, a, log pi(a|s)) in (0, 1) separates expert from non-expert pairs by positive-unlabelled
learning, eta being the assumed share of expert-like pairs (paper eq. 6)::

    min_d  eta E_E[-log d] + E_O[-log(1 - d)] - eta E_E[-log(1 - d)]

and the policy is behaviour cloning re-weighted by d (paper eq. 8, d without gradient)::

    min_pi  alpha E_E[-log pi] - E_E[-log pi * eta / (d (1 - d))] + E_O[-log pi / (1 - d)]

With d clipped to [0.1, 0.9] and alpha = 7.5, eta = 0.5 every weight is positive. log pi as
an input of d is the paper's "cooperation": the discriminator sees how well the current
policy explains each pair (as an input only; it passes no gradient into the policy).
Sign convention: both parts descend their losses; there is no min-max.

Deviations from the reference code, and its bugs:
- ``main_setting_demodice.py`` passes its ``--no_pu`` flag as the ``pu_learning`` argument, so
  PU learning runs only when asked to be off. Here ``pu_learning=True`` means PU learning (the
  paper's method); False is the plain expert-versus-auxiliary classifier.
- The reference adds 1 to the expert weight and subtracts 1 from the D_O weight of the policy
  loss and zeroes the D_O weight where d < 0.5; the paper's weights are used here.
- d is clipped to [0.1, 0.9] in both losses as in the reference: the PU loss is unbounded
  below otherwise (its last term rewards d -> 1 on expert pairs without limit).
- The reference embeds (s, a) and the per-dimension log pi in separate 128-unit layers; here
  one MLP reads (s, a, log pi) with log pi summed over action dimensions.
- Like BC, no absorbing states: DWBC only clones actions. States are normalised with the
  statistics of D_E and D_O together.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from reprdice.algos.base import ImitationData, adam, seeded
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.nets import TanhGaussianActor, mlp
from reprdice.config import Config, option
from reprdice.policies import ActorPolicy


@dataclass(frozen=True)
class DWBCConfig(Config):
    alpha: float = option(7.5, ge=0.0)
    """Weight of plain behaviour cloning on the expert data."""
    eta: float = option(0.5, gt=0.0, lt=1.0)
    """Class prior of expert-like pairs in the PU discriminator loss."""
    pu_learning: bool = True
    """Positive-unlabelled discriminator loss (the paper's); False: plain classifier."""
    d_clip: float = option(0.1, gt=0.0, lt=0.5)
    """d is clipped to [d_clip, 1 - d_clip]."""
    hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden widths of the actor and the discriminator."""
    actor_lr: float = option(1e-4, gt=0.0)
    """Adam learning rate of the actor."""
    actor_weight_decay: float = option(1e-3, ge=0.0)
    """Adam (L2) weight decay of the actor."""
    discriminator_lr: float = option(1e-4, gt=0.0)
    """Adam learning rate of the discriminator."""
    batch_size: int = option(256, ge=1, le=65_536)
    """Expert and auxiliary transitions per update (each)."""


def discriminator_loss(d_expert: torch.Tensor, d_other: torch.Tensor, eta: float,
                       pu_learning: bool) -> torch.Tensor:
    """PU loss of the module docstring (or the plain classifier) on clipped d values."""
    if pu_learning:
        return (eta * (-torch.log(d_expert)).mean() + (-torch.log(1 - d_other)).mean()
                - eta * (-torch.log(1 - d_expert)).mean())
    return (-torch.log(d_expert)).mean() + (-torch.log(1 - d_other)).mean()


def policy_loss(nll_expert: torch.Tensor, nll_other: torch.Tensor, d_expert: torch.Tensor,
                d_other: torch.Tensor, alpha: float, eta: float) -> torch.Tensor:
    """Paper eq. 8 with nll = -log pi(a|s) and d held fixed."""
    d_expert, d_other = d_expert.detach(), d_other.detach()
    return (alpha * nll_expert.mean() - (nll_expert * eta / (d_expert * (1 - d_expert))).mean()
            + (nll_other / (1 - d_other)).mean())


class DWBC:
    def __init__(self, config: DWBCConfig, normalizer: Normalizer, expert: TransitionSampler,
                 other: TransitionSampler, obs_dim: int, act_dim: int, seed: int,
                 device: torch.device) -> None:
        self.config, self.normalizer, self.device = config, normalizer, device
        self.expert, self.other = expert, other
        with seeded(seed):
            self.actor = TanhGaussianActor(obs_dim, act_dim, config.hidden).to(device)
            self.discriminator = mlp(obs_dim + act_dim + 1, config.hidden, 1).to(device)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr,
                                    weight_decay=config.actor_weight_decay)
        self.discriminator_optimizer = adam(self.discriminator.parameters(),
                                            lr=config.discriminator_lr)

    @classmethod
    def from_data(cls, data: ImitationData, config: DWBCConfig, seed: int,
                  device: torch.device) -> "DWBC":
        if data.auxiliary is None:
            raise ValueError("dwbc needs auxiliary data (--aux-dataset): its discriminator "
                             "separates expert from auxiliary pairs")
        expert = data.expert.transitions(absorbing=False)
        other = data.auxiliary.transitions(absorbing=False)
        normalizer = Normalizer.fit(np.concatenate([expert.observations, other.observations]))
        return cls(config, normalizer,
                   TransitionSampler(expert, normalizer, config.batch_size, seed, device),
                   TransitionSampler(other, normalizer, config.batch_size, seed + 1, device),
                   data.obs_dim, data.act_dim, seed, device)

    def next_batch(self) -> tuple[Batch, Batch]:
        return self.expert.sample(), self.other.sample()

    def update(self, batch: tuple[Batch, Batch]) -> dict[str, torch.Tensor]:
        expert, other = batch
        c, n = self.config, len(expert.actions)
        states = torch.cat([expert.observations, other.observations])
        actions = torch.cat([expert.actions, other.actions])
        log_prob = self.actor.log_prob(states, actions)
        d = torch.sigmoid(self.discriminator(
            torch.cat([states, actions, log_prob.detach()[:, None]], -1)).squeeze(-1))
        d = d.clamp(c.d_clip, 1.0 - c.d_clip)
        d_loss = discriminator_loss(d[:n], d[n:], c.eta, c.pu_learning)
        pi_loss = policy_loss(-log_prob[:n], -log_prob[n:], d[:n], d[n:], c.alpha, c.eta)
        # Disjoint parameters (d enters the policy loss detached): one backward pass.
        self.actor_optimizer.zero_grad(set_to_none=True)
        self.discriminator_optimizer.zero_grad(set_to_none=True)
        (d_loss + pi_loss).backward()
        self.actor_optimizer.step()
        self.discriminator_optimizer.step()
        return {"dwbc/discriminator_loss": d_loss.detach(), "dwbc/policy_loss": pi_loss.detach(),
                "dwbc/d_expert": d[:n].mean().detach(), "dwbc/d_auxiliary": d[n:].mean().detach(),
                "dwbc/expert_nll": -log_prob[:n].mean().detach()}

    def policy(self) -> ActorPolicy:
        return ActorPolicy(self.actor, self.normalizer, absorbing=False, device=self.device)

    def state_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "actor": self.actor.state_dict(),
                "discriminator": self.discriminator.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "discriminator_optimizer": self.discriminator_optimizer.state_dict(),
                "expert_sampler": self.expert.state_dict(), "other_sampler": self.other.state_dict(),
                "normalizer": self.normalizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("actor", "discriminator", "actor_optimizer", "discriminator_optimizer"):
            getattr(self, name).load_state_dict(state[name])
        self.expert.load_state_dict(state["expert_sampler"])
        self.other.load_state_dict(state["other_sampler"])
