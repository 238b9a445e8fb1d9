"""ValueDICE (Kostrikov, Nachum and Tompson, ICLR 2020), offline.

Sign convention: the paper's (and ReprValueDICE's) Q, which is minus the reference code's
nu. With x = gamma Q(s', a') - Q(s, a) and a' ~ pi(.|s'), a0 ~ pi(.|s0)::

    J(Q, pi) = log E_{D_E}[exp(x)] + (1 - gamma) E_{s0~D_E}[Q(s0, a0)]
    Q:  min  J + c_gp * GP(Q)          pi:  max  J - c_orth * R_orth(pi)

(:func:`reprdice.algos.dice.dice_objective`). The dual descends, the policy ascends; both
gradients are read from one graph and applied simultaneously with separate Adam optimisers
(Q: 1e-3, actor: 1e-5), as in the reference (``update_order="alternating"``: the dual
steps first and the policy steps on the updated Q, :func:`reprdice.algos.minmax.dice_step`).
``actor_average=d`` makes the policy an exponential moving average of the actor's weights
instead of its last iterate (:func:`reprdice.algos.minmax.average_into`).

As the reference: Q is a 256x256 ReLU MLP on (s, a) with orthogonal initialisation and no
output bias; initial states are the batch's expert states (``initial_states="next_states"``
takes its next states and reuses a', ``"starts"`` the demonstrations' first states,
``"telescoped"`` estimates the initial term as E[Q(s, a) - gamma Q(s', a')] over the
batch's transitions); the
actor is the reference's too (orthogonal initialisation, log-std squashed by tanh into
[-5, 2], :func:`reprdice.nets.reference_actor`); actions of the policy are reparameterised
samples; the gradient penalty (weight 10) is (||grad Q|| - 1)^2 at random
interpolates of expert and replay (s, a) and of expert and replay (s', a')
(``penalty_points="reference"``, :func:`reprdice.algos.dice.penalty_points`, the default of
both DICE learners, so that they are regularised on the same segments); the orthogonal
regulariser (1e-4) covers every layer of the actor; states are normalised with expert
statistics; a true termination leads to an absorbing state (bootstrapping is never masked).

Offline: the reference's replay buffer holds the policy's own online experience. Here
auxiliary data, when given, plays that role with mixture weight ``replay_weight`` (0.1, the
reference's default). Without auxiliary data the objective uses expert data only, and the
replay side of the gradient penalty is the same expert batch in a random order (pairs of
independent expert rows, with no extra network pass).

Deviations: the reference adds up to 10 absorbing-to-absorbing rows per terminated episode to
its online buffer; an offline episode here carries one (:meth:`EpisodeDataset.transitions`).
No entropy term (the reference computes the SAC temperature but never uses it in this loss).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch

from reprdice.algos.base import ImitationData, adam, seeded, torch_generator
from reprdice.algos.dice import action_anchor, dice_objective, gradient_penalty, penalty_points
from reprdice.algos.dice_options import DICEOptions
from reprdice.algos.minmax import MinMaxUpdate
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.config import option
from reprdice.nets import (autocast, make_actor, mlp, orthogonal_init_,
                           orthogonal_regularization)


@dataclass(frozen=True)
class ValueDICEConfig(DICEOptions):
    """ValueDICE's options: the shared DICE ones (:class:`reprdice.algos.dice_options.DICEOptions`)
    and its nu network's."""

    hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden layer widths of the Q (nu) network."""
    q_lr: float = option(1e-3, gt=0.0)
    """Adam learning rate of Q."""
    replay_weight: float = option(0.1, ge=0.0, le=1.0)
    """Mixture weight of auxiliary ("replay") data in the objective, when there is any."""


def q_network(obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> torch.nn.Sequential:
    """The reference's nu network: ReLU MLP on (s, a), orthogonal init, no output bias."""
    net = mlp(obs_dim + act_dim, hidden, 0)
    net.append(torch.nn.Linear(hidden[-1], 1, bias=False))
    return orthogonal_init_(net)


class ValueDICE(MinMaxUpdate):
    def __init__(self, config: ValueDICEConfig, normalizer: Normalizer,
                 expert: TransitionSampler, replay: TransitionSampler | None,
                 obs_dim: int, act_dim: int, seed: int, device: torch.device) -> None:
        self.config, self.normalizer, self.device = config, normalizer, device
        self.expert, self.replay = expert, replay
        with seeded(seed):
            self.actor = make_actor(obs_dim, act_dim, config.actor_hidden,
                                    config.reference_actor).to(device)
            self.q = q_network(obs_dim, act_dim, config.hidden).to(device)
        self.q_optimizer = adam(self.q.parameters(), lr=config.q_lr)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.noise = torch_generator(seed, 10, device)
        self.updates = 0  # updates made, for the actor's learning-rate schedule
        self._start_averaging()

    @classmethod
    def from_data(cls, data: ImitationData, config: ValueDICEConfig, seed: int,
                  device: torch.device) -> "ValueDICE":
        expert = data.expert.transitions(absorbing=True)
        normalizer = Normalizer.fit(expert.observations, absorbing=True)
        expert_sampler = TransitionSampler(expert, normalizer, config.batch_size, seed, device)
        replay_sampler = None
        if data.auxiliary is not None and config.replay_weight > 0:
            replay_sampler = TransitionSampler(data.auxiliary.transitions(absorbing=True),
                                               normalizer, config.batch_size, seed + 1, device)
        return cls(config, normalizer, expert_sampler, replay_sampler,
                   expert.observations.shape[1], data.act_dim, seed, device)

    def next_batch(self) -> tuple[Batch, Batch | None, torch.Tensor | None]:
        starts = None
        if self.config.initial_states == "starts":
            index = self.expert.sample_start_index(self.config.batch_size, self.noise)
            starts = self.expert.initial_observations.index_select(0, index)
        return (self.expert.sample(), self.replay.sample() if self.replay is not None else None,
                starts)

    @property
    def dual_optimizer(self) -> torch.optim.Optimizer:
        return self.q_optimizer

    def q_values(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """nu(s, a) = Q(s, a), (N,), at normalised states (absorbing indicator last)."""
        return self.q(torch.cat([observations, actions], -1)).squeeze(-1)

    def dual_parameters(self) -> list[torch.nn.Parameter]:
        return list(self.q.parameters())

    def _losses(self, batch: tuple[Batch, Batch | None, torch.Tensor | None], dual: bool,
                policy: bool
                ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, dict[str, torch.Tensor]]:
        """J, the weighted gradient penalty (when ``dual``), the weighted orthogonal
        regulariser and the metrics; the actions carry the actor's gradient when ``policy``."""
        expert, replay, starts = batch
        c, n = self.config, len(expert.actions)
        s, a, s_next = expert.observations, expert.actions, expert.next_observations
        s0 = starts if starts is not None else s
        with autocast(c.precision, self.device):
            # Policy actions at the expert's next states, at the initial states (the batch's
            # own states, as the reference, unless they are its next states) and at the
            # replay's next states: one actor pass, then one Q pass over every pair.
            reuse = c.initial_states == "next_states"
            actor_inputs = ([s_next] + ([] if reuse else [s0])
                            + ([replay.next_observations] if replay is not None else []))
            with torch.set_grad_enabled(policy):
                actions = self.actor.sample(torch.cat(actor_inputs), generator=self.noise)[0].float()
            actions = list(actions.split(n))
            pairs = [torch.cat([s, a], -1), torch.cat([s_next, actions.pop(0)], -1)]
            if not reuse:
                pairs.append(torch.cat([s0, actions.pop(0)], -1))
            if replay is not None:
                pairs += [torch.cat([replay.observations, replay.actions], -1),
                          torch.cat([replay.next_observations, actions.pop(0)], -1)]
            q_values = list(self.q(torch.cat(pairs)).float().squeeze(-1).split(n))
            if reuse:  # Q(s0, a0) is Q(s', a')
                q_values.insert(2, q_values[1])
                pairs.insert(2, pairs[1])
            penalty = None
            if dual:
                points = penalty_points(
                    pairs[0], pairs[1].detach(), c.penalty_points, self.noise,
                    *((pairs[3], pairs[4].detach()) if replay is not None else ()))
                penalty = gradient_penalty(self.q, points, c.gradient_penalty_target).float()
            with torch.set_grad_enabled(policy):
                orthogonal = orthogonal_regularization(self.actor).float()
                # Only a pass that steps the policy needs it (not the dual-only ones).
                anchor = action_anchor(self.actor, s, a) if c.bc_weight and policy else None
        q_replay = q_values[3:] if replay is not None else (None, None)
        telescoped = q_values[1] if c.initial_states == "telescoped" else None
        objective, metrics = dice_objective(*q_values[:3], c.gamma, *q_replay,
                                            replay_weight=c.replay_weight,
                                            q_initial_next=telescoped)
        metrics["valuedice/orthogonal_reg"] = orthogonal.detach()
        policy_penalty = c.orthogonal_reg * orthogonal
        if anchor is not None:
            metrics["valuedice/action_anchor"] = anchor.detach()
            policy_penalty = policy_penalty + c.bc_weight * anchor
        if penalty is not None:
            metrics.update({"valuedice/dual_loss": (objective + c.gradient_penalty * penalty).detach(),
                            "valuedice/gradient_penalty": penalty.detach()})
            penalty = c.gradient_penalty * penalty
        return objective, penalty, policy_penalty, metrics

    def state_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "actor": self.actor.state_dict(),
                "q": self.q.state_dict(), "q_optimizer": self.q_optimizer.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "expert_sampler": self.expert.state_dict(),
                "replay_sampler": self.replay.state_dict() if self.replay is not None else None,
                "noise": self.noise.get_state(), "normalizer": self.normalizer.state_dict(),
                "updates": self.updates, **self._averaging_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.q.load_state_dict(state["q"])
        self.q_optimizer.load_state_dict(state["q_optimizer"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.expert.load_state_dict(state["expert_sampler"])
        if self.replay is not None:
            self.replay.load_state_dict(state["replay_sampler"])
        self.noise.set_state(state["noise"])
        self.updates = int(state.get("updates", 0))  # absent from older checkpoints
        self._load_averaging_state(state)
