"""ReprValueDICE (Ma, Dai, Ren, Wang and Li): ValueDICE with its dual variable in the space
of pre-trained dynamics representations (paper Sec. 5.2, eqs. il_dual_valuedice, q_params).

    Q(s, a) = f_xi(s, a) + phi(s, a)^T omega - log(mu(s)^T theta + 1 - gamma)

phi and mu are frozen, from the :class:`~reprdice.algos.representation_artifact.Representation`
the learner is given (the training loop loads it or pre-trains it first); omega, theta, xi
and the policy learn. Objective as implemented, with a' ~ pi(.|s'), a0 ~ pi(.|s0)
(:func:`reprdice.algos.dice.dice_objective`)::

    J = log E_{D_E}[exp(gamma Q(s', a') - Q(s, a))] + (1 - gamma) E_{s0~D_E}[Q(s0, a0)]
    dual (omega, theta, xi):  min J + c_gp GP(f_xi + phi^T omega)
    policy:                   max J - c_orth R_orth(pi)

Sign convention: the paper's Q (ValueDICE's nu is -Q); the dual descends J, the policy
ascends it (separate Adam optimisers: dual 1e-3, actor 1e-5). s0 are the batch's expert
states (the paper, after ValueDICE Sec. 5.2; other choices: ``initial_states``).

- Positivity by construction: mu >= 0 (softplus head; phi may be signed) and theta = softplus(theta_raw) >= 0,
  so mu(s)^T theta + 1 - gamma >= 1 - gamma > 0; nothing is clamped, no gradient is cut.
- theta starts as a constant vector with mean_{s~D_E} mu(s)^T theta = gamma: the log argument
  estimates d^pi(s)/d^E(s), which is 1 when the policy is the expert.
- The actor and f_xi see states normalised by the expert data's statistics, as ValueDICE's
  and BC's do (``normalizer="representation"``: by the representation's); phi and mu are
  re-based to those inputs, so either way they compute the features they were trained to.
  States carry the absorbing indicator; the imitation stage uses expert data only.
- phi and mu of every expert row are tabled once (:mod:`reprdice.algos.feature_tables`);
  per step phi is evaluated only at the policy's pairs (s', a'), (s0, a0).

Deviations from the paper and the authors' code:
- log E[exp(.)] in place of the paper's E[exp(.)] (:mod:`reprdice.algos.dice`).
- Both players step on gradients from one graph (ValueDICE's reference); the paper's
  Algorithm 1 alternates them, ``update_order="alternating"`` (:mod:`reprdice.algos.minmax`).
- The gradient penalty applies to the input gradient of f_xi + phi^T omega, the way
  ValueDICE penalises its whole nu, at the points ValueDICE's reference takes them
  (``penalty_points="reference"``: expert (s, a) with other expert pairs, policy (s', a')
  with other policy pairs, :func:`reprdice.algos.dice.penalty_points`), so that a
  ReprValueDICE-vs-ValueDICE comparison differs in Q alone; ``"expert_policy"`` takes them
  between each expert (s, a) and the policy's (s', a') of its row. The authors' code
  penalises f_xi alone (it evaluates phi at the interpolates under no_grad, where it changes
  nothing); ``penalize_features=False`` does that.
- Controls: ``f_input="state"`` gives f_xi the state alone, so Q's preference among actions
  lies in phi^T omega only; ``f_hidden=()`` leaves f_xi out (the paper's Q before its
  practical f_xi, which also drops the -log zeta(s, a) term that f_xi stands for). The
  actor is ValueDICE's reference actor (:func:`reprdice.nets.reference_actor`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from reprdice.algos.base import ImitationData, adam, seeded, torch_generator
from reprdice.algos.dice import (action_anchor, dice_objective, gradient_norm_penalty,
                                 input_gradient, penalty_points, relu_mlp_input_gradient)
from reprdice.algos.dice_options import DICEOptions
from reprdice.algos.feature_tables import FeatureTables
from reprdice.algos.minmax import MinMaxUpdate
from reprdice.algos.representation_artifact import Representation
from reprdice.algos.valuedice import q_network
from reprdice.config import OptionError, option
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.nets import autocast, make_actor, orthogonal_regularization

NORMALIZERS = ("representation", "expert")
F_INPUTS = ("state_action", "state")


@dataclass(frozen=True)
class ReprValueDICEConfig(DICEOptions):
    """ReprValueDICE's options: the shared DICE ones
    (:class:`reprdice.algos.dice_options.DICEOptions`) and its critic's. The representation
    it imitates on is pre-trained apart (``reprdice pretrain``, or the run's own
    pre-training with the run's ``representation_config``)."""

    f_hidden: tuple[int, ...] = option((256, 256), min_items=0, item_ge=1)
    """Hidden layer widths of f_xi, the free part of Q. Empty, (), leaves it out:
    Q = phi(s,a)^T omega - log(mu(s)^T theta + 1 - gamma), all of its action dependence in
    the representation's span."""
    f_input: str = option("state_action", choices=F_INPUTS)
    """What f_xi sees: (s, a), the paper's, or the state alone, a control that leaves all of
    Q's preference among actions to phi(s,a)^T omega while keeping a learned free term
    outside the representation's span."""
    dual_lr: float = option(1e-3, gt=0.0)
    """Adam learning rate of omega, theta and xi."""
    penalize_features: bool = True
    """Gradient penalty on f_xi + phi^T omega (the whole learnable (s, a) part of Q); False
    penalises f_xi alone, as the authors' code does."""
    normalizer: str = option("expert", choices=NORMALIZERS)
    """Statistics the actor and f_xi normalise states with: the expert data's (ValueDICE's
    and BC's) or the representation's (all its pre-training data); phi and mu compute the
    same features either way."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.f_hidden and not self.penalize_features:
            raise OptionError("penalize_features", "f_hidden=() leaves only phi^T omega to "
                                                   "penalise: penalize_features must be True")


def log_argument(mu: torch.Tensor, theta_raw: torch.Tensor, gamma: float) -> torch.Tensor:
    """mu(s)^T softplus(theta_raw) + 1 - gamma, >= 1 - gamma whenever mu >= 0."""
    return mu @ nn.functional.softplus(theta_raw) + (1.0 - gamma)


def repr_q(f_values: torch.Tensor, phi_omega: torch.Tensor,
           log_arg: torch.Tensor) -> torch.Tensor:
    """Q = f_xi(s,a) + phi(s,a)^T omega - log(mu(s)^T theta + 1 - gamma) (paper eq. q_params), from
    its parts: f_xi(s,a), phi(s,a)^T omega and the :func:`log_argument`."""
    return f_values + phi_omega - torch.log(log_arg)


def _inverse_softplus(value: torch.Tensor) -> torch.Tensor:
    return value + torch.log(-torch.expm1(-value))


class ReprValueDICE(MinMaxUpdate):
    """The learner: Q of eq. q_params on the frozen ``representation``, the actor, their
    optimisers and samplers (``next_batch``, ``update``, ``policy``, ``state_dict``)."""

    def __init__(self, config: ReprValueDICEConfig, data: ImitationData,
                 representation: Representation, seed: int, device: torch.device) -> None:
        self.config, self.device = config, device
        expert_transitions = data.expert.transitions(absorbing=True)
        if config.normalizer == "expert":
            self.normalizer = Normalizer.fit(expert_transitions.observations, absorbing=True)
        else:
            self.normalizer = representation.normalizer
        self.expert = TransitionSampler(expert_transitions, self.normalizer,
                                        config.batch_size, seed, device)
        obs_dim = self.expert.table.observations.shape[1]
        with seeded(seed):
            self.actor = make_actor(obs_dim, data.act_dim, config.actor_hidden,
                                    config.reference_actor).to(device)
            # None: Q has no free part (f_hidden=()), f_xi = 0.
            f_actions = data.act_dim if config.f_input == "state_action" else 0
            self.f = (q_network(obs_dim, f_actions, config.f_hidden).to(device)
                      if config.f_hidden else None)
        self.obs_dim = obs_dim
        self.omega = nn.Parameter(torch.zeros(representation.feature_dim, device=device))
        self.theta_raw = nn.Parameter(torch.zeros(representation.feature_dim, device=device))
        self.dual_optimizer = adam(self.dual_parameters(), lr=config.dual_lr)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.noise = torch_generator(seed, 10, device)
        self.updates = 0  # updates made, for the actor's learning-rate schedule
        self._start_averaging()
        self.representation = representation
        # phi and mu as functions of this learner's normalised states, tabled on its rows.
        self.features = representation.rebased(self.normalizer)
        self.tables = FeatureTables.build(self.features, self.expert.table,
                                          self.expert.initial_observations, config.batch_size)
        with torch.no_grad():  # mean_{s~D_E} mu(s)^T theta = gamma to start with
            mean_mu = self.tables.mu.sum(-1).mean().clamp_min(1e-12)
            self.theta_raw.copy_(_inverse_softplus(torch.full_like(self.theta_raw,
                                                                   config.gamma) / mean_mu))

    @classmethod
    def from_data(cls, data: ImitationData, config: ReprValueDICEConfig, seed: int,
                  device: torch.device, representation: Representation) -> "ReprValueDICE":
        return cls(config, data, representation, seed, device)

    # ------------------------------------------------------------------ learner protocol
    def next_batch(self) -> tuple[torch.Tensor, Batch, torch.Tensor | None]:
        """Row indices, their rows and, with ``initial_states="starts"``, which
        demonstration's first state each s0 is."""
        index = self.expert.sample_index()
        starts = None
        if self.config.initial_states == "starts":
            starts = self.expert.sample_start_index(len(index), self.noise)
        return index, self.expert.take(index), starts

    def update(self, batch: tuple[torch.Tensor, Batch, torch.Tensor | None]
               ) -> dict[str, torch.Tensor]:
        metrics = super().update(batch)
        metrics["reprvaluedice/omega_norm"] = self.omega.detach().norm()  # after the step
        return metrics

    def _phi_omega(self, pairs: torch.Tensor) -> torch.Tensor:
        # phi(s, a)^T omega with phi's 1/sqrt(k) folded into omega, never keeping the
        # (rows, k) features.
        phi_head = self.features.phi_net
        return phi_head.projected(pairs, self.omega * phi_head.scale)

    def feature_values(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """phi(s, a)^T omega, (N,): the part of Q that the representation carries."""
        return self._phi_omega(torch.cat([observations, actions], -1))

    def q_values(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q(s, a) of eq. q_params, (N,), at states normalised as the actor's (absorbing
        indicator last): what the update computes from its tables, evaluated anywhere."""
        pairs = torch.cat([observations, actions], -1)
        log_arg = log_argument(self.features.mu(observations), self.theta_raw, self.config.gamma)
        return repr_q(self._f_values(pairs), self._phi_omega(pairs), log_arg)

    def _f_inputs(self, pairs: torch.Tensor) -> torch.Tensor:
        # f_input="state": f_xi sees the state part of (s, a) only.
        return pairs[:, :self.obs_dim] if self.config.f_input == "state" else pairs

    def _f_values(self, pairs: torch.Tensor) -> torch.Tensor:
        """f_xi(s, a), (N,), float32; zeros when Q has no free part."""
        if self.f is None:
            return pairs.new_zeros(len(pairs), dtype=torch.float32)
        return self.f(self._f_inputs(pairs)).float().squeeze(-1)

    def _f_input_gradient(self, points: torch.Tensor) -> torch.Tensor:
        """grad_(s,a) f_xi at ``points``, (N, dim of (s, a)): zero in a where f_xi sees s only,
        zero everywhere without f_xi."""
        if self.f is None:
            return torch.zeros_like(points)
        gradient = input_gradient(self.f, self._f_inputs(points))
        if gradient.shape[-1] < points.shape[-1]:
            gradient = torch.cat([gradient, gradient.new_zeros(
                len(points), points.shape[-1] - gradient.shape[-1])], -1)
        return gradient

    def dual_parameters(self) -> list[nn.Parameter]:
        return [self.omega, self.theta_raw, *(self.f.parameters() if self.f is not None else ())]

    def _losses(self, batch: tuple[torch.Tensor, Batch, torch.Tensor | None], dual: bool,
                policy: bool
                ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, dict[str, torch.Tensor]]:
        """J, the weighted gradient penalty (when ``dual``), the weighted orthogonal
        regulariser and the metrics; the actions carry the actor's gradient when ``policy``."""
        index, expert, starts = batch
        c, n, tables = self.config, len(index), self.tables
        s, a, s_next = expert.observations, expert.actions, expert.next_observations
        reuse = c.initial_states == "next_states"
        s0 = s if starts is None else self.expert.initial_observations.index_select(0, starts)
        policy_states = s_next if reuse else torch.cat([s_next, s0])  # next, then initial states
        phi_head = self.features.phi_net
        with autocast(c.precision, self.device):
            with torch.set_grad_enabled(policy):
                actions, _ = self.actor.sample(policy_states, generator=self.noise)
                orthogonal = orthogonal_regularization(self.actor).float()
                # Only a pass that steps the policy needs it (not the dual-only ones).
                anchor = action_anchor(self.actor, s, a) if c.bc_weight and policy else None
            policy_pairs = torch.cat([policy_states, actions.float()], -1)
            expert_pairs = torch.cat([s, a], -1)
            f_values = self._f_values(torch.cat([expert_pairs, policy_pairs]))
            phi_omega_policy = self._phi_omega(policy_pairs)
            penalty = None
            if dual:
                points = penalty_points(expert_pairs, policy_pairs[:n].detach(),
                                        c.penalty_points, self.noise)
                gradient = self._f_input_gradient(points)
                if c.penalize_features:
                    # d/dx h(z(x))^T w = (h'(z) * w) dz/dx, with w = omega / sqrt(k) and h
                    # phi's head (softplus: h' = sigmoid).
                    omega_scaled = self.omega * phi_head.scale
                    gradient = gradient + relu_mlp_input_gradient(
                        phi_head.body, points.detach(),
                        lambda z: phi_head.head_gradient(z, omega_scaled))
                penalty = gradient_norm_penalty(gradient.float(), c.gradient_penalty_target)
        theta = nn.functional.softplus(self.theta_raw)
        phi_omega_expert, mu_theta, mu_theta_next = tables.project(index, self.omega, theta)
        # log_argument(mu, theta_raw, gamma), from the projections already made.
        arg_s, arg_next = mu_theta + (1.0 - c.gamma), mu_theta_next + (1.0 - c.gamma)
        arg_s0 = arg_s if starts is None else (tables.mu_start @ theta)[starts] + (1.0 - c.gamma)
        q_expert = repr_q(f_values[:n], phi_omega_expert, arg_s)
        q_next = repr_q(f_values[n:2 * n], phi_omega_policy[:n], arg_next)
        q_init = q_next if reuse else repr_q(f_values[2 * n:], phi_omega_policy[n:], arg_s0)
        objective, metrics = dice_objective(
            q_expert, q_next, q_init, c.gamma,
            q_initial_next=q_next if c.initial_states == "telescoped" else None)
        metrics.update({"reprvaluedice/orthogonal_reg": orthogonal.detach(),
                        "reprvaluedice/log_argument_min": arg_s.detach().min()})
        policy_penalty = c.orthogonal_reg * orthogonal
        if anchor is not None:
            metrics["reprvaluedice/action_anchor"] = anchor.detach()
            policy_penalty = policy_penalty + c.bc_weight * anchor
        if penalty is not None:
            metrics.update({
                "reprvaluedice/dual_loss": (objective + c.gradient_penalty * penalty).detach(),
                "reprvaluedice/gradient_penalty": penalty.detach()})
            penalty = c.gradient_penalty * penalty
        return objective, penalty, policy_penalty, metrics

    def state_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "actor": self.actor.state_dict(),
                "f": self.f.state_dict() if self.f is not None else None,
                "omega": self.omega.detach().clone(), "theta_raw": self.theta_raw.detach().clone(),
                "dual_optimizer": self.dual_optimizer.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "expert_sampler": self.expert.state_dict(), "noise": self.noise.get_state(),
                "normalizer": self.normalizer.state_dict(), "updates": self.updates,
                **self._averaging_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        if self.f is not None:
            self.f.load_state_dict(state["f"])
        with torch.no_grad():
            self.omega.copy_(state["omega"])
            self.theta_raw.copy_(state["theta_raw"])
        self.dual_optimizer.load_state_dict(state["dual_optimizer"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.expert.load_state_dict(state["expert_sampler"])
        self.noise.set_state(state["noise"])
        self.updates = int(state.get("updates", 0))  # absent from older checkpoints
        self._load_averaging_state(state)
