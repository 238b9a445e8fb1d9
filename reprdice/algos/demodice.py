"""DemoDICE (Kim, Seo, Lee, Jeon, Yang, Yang and Kim, ICLR 2022): offline imitation from a
few expert demonstrations plus imperfect data, by KL-regularised stationary-distribution
matching.

With D_E the expert transitions, D_U = D_E + auxiliary transitions and alpha the weight of the
KL(d || d_U) regulariser, three parts learn simultaneously, each from its own loss:

1. Discriminator c(s,a) = sigmoid(logit(s,a)): max E_{D_E}[log c] + E_{D_U}[log(1 - c)] with a
   gradient penalty (weight 10, (||grad logit|| - 1)^2 at interpolates of expert/union and of
   union/union pairs). Its optimum gives the reward r(s,a) = logit = log d_E(s,a)/d_U(s,a).
2. nu(s), a state-value network (paper eq. 9, in its log-sum-exp form)::

       min_nu (1 + alpha) log E_{D_U}[exp(A_nu / (1 + alpha))] + (1 - gamma) E_{s0}[nu(s0)]
       A_nu(s, a, s') = r(s, a) + gamma nu(s') - nu(s)

   plus a small gradient penalty (weight 1e-4, mean ||grad nu||^2 at interpolates of expert
   and union states) as the reference code.
   Initial states s0: the first state of every episode of D_U.
3. The policy by weighted behaviour cloning on D_U (paper eq. 12)::

       min_pi -E_{D_U}[w(s,a) log pi(a|s)],   w = exp(A_nu / (1 + alpha)) / mean(exp(...))

   with w from the current nu and r, without gradient (normalised over the batch).

Sign convention: nu descends its loss; nothing here is a min-max, the discriminator and nu
are fitted, the policy follows their weights. Absorbing states as ValueDICE (the union's
terminations lead to an absorbing state); the policy loss skips absorbing-state rows (no
decision is taken there). States are normalised with union statistics.

Deviations and reference bugs: the log-mean-exp differs from the reference's log-sum-exp by the
constant log B (same gradients); some public ports apply BCE-with-logits to the sigmoid output
(a double sigmoid) — the discriminator here is trained on logits.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from reprdice.algos.base import ImitationData, adam, seeded, torch_generator
from reprdice.algos.dice import gradient_penalty, interpolate, log_mean_exp
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.nets import TanhGaussianActor, mlp
from reprdice.config import Config, option
from reprdice.policies import ActorPolicy


@dataclass(frozen=True)
class DemoDICEConfig(Config):
    gamma: float = option(0.99, gt=0.0, lt=1.0)
    """Discount."""
    alpha: float = option(0.05, gt=0.0)
    """Weight of the KL regulariser towards the union data (non_expert_regularization - 1)."""
    hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden widths of the discriminator, nu and the actor."""
    critic_lr: float = option(3e-4, gt=0.0)
    """Adam learning rate of the discriminator and nu."""
    actor_lr: float = option(3e-5, gt=0.0)
    """Adam learning rate of the actor."""
    discriminator_penalty: float = option(10.0, ge=0.0)
    """Gradient-penalty weight on the discriminator."""
    nu_penalty: float = option(1e-4, ge=0.0)
    """Gradient-penalty weight on nu."""
    batch_size: int = option(256, ge=1, le=65_536)
    """Expert and union transitions per update (each)."""


def discriminator_loss(expert_logits: torch.Tensor, union_logits: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy: expert rows labelled 1, union rows 0."""
    bce = nn.functional.binary_cross_entropy_with_logits
    return (bce(expert_logits, torch.ones_like(expert_logits))
            + bce(union_logits, torch.zeros_like(union_logits)))


def nu_loss(advantage: torch.Tensor, nu_initial: torch.Tensor, alpha: float,
            gamma: float) -> torch.Tensor:
    """(1 + alpha) log E_U[exp(A / (1 + alpha))] + (1 - gamma) E[nu(s0)]."""
    scale = 1.0 + alpha
    return scale * log_mean_exp(advantage / scale) + (1.0 - gamma) * nu_initial.mean()


def policy_weights(advantage: torch.Tensor, alpha: float) -> torch.Tensor:
    """exp(A / (1 + alpha)) normalised to mean one over the batch, without gradient."""
    return torch.softmax(advantage.detach() / (1.0 + alpha), 0) * advantage.shape[0]


class DemoDICE:
    def __init__(self, config: DemoDICEConfig, normalizer: Normalizer, expert: TransitionSampler,
                 union: TransitionSampler, obs_dim: int, act_dim: int, seed: int,
                 device: torch.device) -> None:
        self.config, self.normalizer, self.device = config, normalizer, device
        self.expert, self.union = expert, union
        with seeded(seed):
            self.discriminator = mlp(obs_dim + act_dim, config.hidden, 1).to(device)
            self.nu = mlp(obs_dim, config.hidden, 1).to(device)
            self.actor = TanhGaussianActor(obs_dim, act_dim, config.hidden).to(device)
        self.discriminator_optimizer = adam(self.discriminator.parameters(), lr=config.critic_lr)
        self.nu_optimizer = adam(self.nu.parameters(), lr=config.critic_lr)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.noise = torch_generator(seed, 10, device)

    @classmethod
    def from_data(cls, data: ImitationData, config: DemoDICEConfig, seed: int,
                  device: torch.device) -> "DemoDICE":
        expert = data.expert.transitions(absorbing=True)
        union = data.all_episodes().transitions(absorbing=True)
        normalizer = Normalizer.fit(union.observations, absorbing=True)
        return cls(config, normalizer,
                   TransitionSampler(expert, normalizer, config.batch_size, seed, device),
                   TransitionSampler(union, normalizer, config.batch_size, seed + 1, device),
                   expert.observations.shape[1], data.act_dim, seed, device)

    def next_batch(self) -> tuple[Batch, Batch, torch.Tensor]:
        index = self.union.sample_start_index(self.config.batch_size, self.noise)
        return (self.expert.sample(), self.union.sample(),
                self.union.initial_observations.index_select(0, index))

    def update(self, batch: tuple[Batch, Batch, torch.Tensor]) -> dict[str, torch.Tensor]:
        expert, union, initial = batch
        c, n = self.config, len(union.actions)
        expert_pairs = torch.cat([expert.observations, expert.actions], -1)
        union_pairs = torch.cat([union.observations, union.actions], -1)
        logits = self.discriminator(torch.cat([expert_pairs, union_pairs])).squeeze(-1)
        shuffled = union_pairs[torch.randperm(n, generator=self.noise, device=self.device)]
        points = torch.cat([interpolate(expert_pairs, union_pairs, self.noise),
                            interpolate(union_pairs, shuffled, self.noise)])
        d_penalty = gradient_penalty(self.discriminator, points)
        d_loss = discriminator_loss(logits[:len(expert_pairs)], logits[len(expert_pairs):])
        reward = logits[len(expert_pairs):].detach()

        nu_values = self.nu(torch.cat([union.observations, union.next_observations,
                                       initial])).squeeze(-1)
        advantage = reward + c.gamma * nu_values[n:2 * n] - nu_values[:n]
        v_loss = nu_loss(advantage, nu_values[2 * n:], c.alpha, c.gamma)
        nu_points = interpolate(expert.observations, union.observations, self.noise)
        v_penalty = gradient_penalty(self.nu, nu_points, target_norm=None)

        weights = policy_weights(advantage, c.alpha)
        decision = (union.observations[:, -1] < 0.5).float()  # absorbing rows carry none
        log_prob = self.actor.log_prob(union.observations, union.actions)
        pi_loss = -(weights * decision * log_prob).sum() / decision.sum().clamp_min(1.0)

        # Three disjoint parameter sets, three losses: one backward pass for all of them.
        total = (d_loss + c.discriminator_penalty * d_penalty + v_loss
                 + c.nu_penalty * v_penalty + pi_loss)
        for optimizer in (self.discriminator_optimizer, self.nu_optimizer, self.actor_optimizer):
            optimizer.zero_grad(set_to_none=True)
        total.backward()
        for optimizer in (self.discriminator_optimizer, self.nu_optimizer, self.actor_optimizer):
            optimizer.step()
        return {"demodice/discriminator_loss": d_loss.detach(),
                "demodice/discriminator_total":
                    (d_loss + c.discriminator_penalty * d_penalty).detach(),
                "demodice/discriminator_penalty": d_penalty.detach(),
                "demodice/nu_loss": v_loss.detach(), "demodice/nu_penalty": v_penalty.detach(),
                "demodice/policy_loss": pi_loss.detach(), "demodice/weight_max": weights.max(),
                "demodice/expert_reward": logits[:len(expert_pairs)].mean().detach()}

    def policy(self) -> ActorPolicy:
        return ActorPolicy(self.actor, self.normalizer, absorbing=True, device=self.device)

    def state_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "discriminator": self.discriminator.state_dict(),
                "nu": self.nu.state_dict(), "actor": self.actor.state_dict(),
                "discriminator_optimizer": self.discriminator_optimizer.state_dict(),
                "nu_optimizer": self.nu_optimizer.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "expert_sampler": self.expert.state_dict(), "union_sampler": self.union.state_dict(),
                "noise": self.noise.get_state(), "normalizer": self.normalizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("discriminator", "nu", "actor", "discriminator_optimizer", "nu_optimizer",
                     "actor_optimizer"):
            getattr(self, name).load_state_dict(state[name])
        self.expert.load_state_dict(state["expert_sampler"])
        self.union.load_state_dict(state["union_sampler"])
        self.noise.set_state(state["noise"])
