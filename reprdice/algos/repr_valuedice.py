"""ReprValueDICE (Ma, Dai, Ren, Wang and Li): ValueDICE with its dual variable in the space
of pre-trained dynamics representations (paper Sec. 5.2, eqs. 13 and 17).

    Q(s, a) = f_xi(s, a) + phi(s, a)^T omega - log(mu(s)^T theta + 1 - gamma)

phi and mu are frozen (:mod:`reprdice.algos.representation`); omega, theta, xi and the policy
learn. Sign convention and objective are ValueDICE's in the paper's Q convention
(:func:`reprdice.algos.dice.dice_objective`)::

    max_pi min_{omega, theta, xi}  log E_{D_E}[exp(gamma Q(s', a') - Q(s, a))] + (1 - gamma) E[Q(s0, a0)]

with a' ~ pi(.|s'), a0 ~ pi(.|s0), initial states s0 the batch's expert states (the paper,
after ValueDICE Sec. 5.2; ``initial_states="next_states"`` takes the batch's expert next
states and reuses a', ``"starts"`` the demonstrations' first states, with mu of them
tabled once as the rest, ``"telescoped"`` the batch's states with the initial term
E[Q(s, a) - gamma Q(s', a')] over its transitions; see
:func:`reprdice.algos.dice.check_initial_states`). The dual step
adds c_gp * GP(f_xi), the policy step c_orth * R_orth(pi); both gradients come from one graph,
applied simultaneously with separate Adam optimisers (dual 1e-3, actor 1e-5, ValueDICE's).
The paper's Algorithm 1 alternates them: ``update_order="alternating"`` steps the dual
first and the policy on the updated Q (:func:`reprdice.algos.dice.dice_step`);
``actor_average=d`` makes the policy an exponential moving average of the actor's weights
(:func:`reprdice.algos.dice.check_actor_average`).

- Positivity by construction: mu has a softplus head (mu >= 0) and theta = softplus(theta_raw)
  >= 0, so mu(s)^T theta + 1 - gamma >= 1 - gamma > 0 for every parameter value; nothing is
  clamped, so no gradient is cut.
- theta starts as a constant vector with mean_{s~D_E} mu(s)^T theta = gamma: the log argument
  estimates d^pi(s)/d^E(s), which is 1 when the policy is the expert (paper eq. 15).
- The gradient penalty applies to the input gradient of f_xi + phi^T omega, at interpolates
  of expert (s, a) and policy (s', a') pairs (real versus generated, as in WGAN-GP), the way
  ValueDICE penalises its whole nu. The authors' code penalises f_xi alone (it evaluates phi
  at the interpolates under no_grad, where it changes nothing); ``penalize_features=False``
  does that, without the wasted pass. Measured on one expert trajectory (session-3 ablation,
  benchmarks/results/2026-12-13/session3.md, ``benchmarks/penalty_ablation.py``): with f_xi
  alone penalised, omega's norm grows without bound (25-30 after 40k updates) and 4 of 6
  runs ended at 0 (HalfCheetah seed 0 fell from 87 to 0 after 30k updates, Walker2d seeds
  0 and 1 never rose; the seed-2 runs ended at 60 and 71); penalising the sum keeps omega's
  norm near 1-3 and none of 6 ended at 0. phi's part of the input gradient is written out
  (:func:`reprdice.algos.dice.relu_mlp_input_gradient`).
- Speed: phi(s, a), mu(s) and mu(s') of every expert row are computed once (they are frozen);
  per step only their projections on omega and theta are taken. Only phi at the policy's pairs
  (s', a'), (s0, a0) is new: one pass, whose gradient flows to the actions only, with phi's
  1/sqrt(k) folded into omega and the softplus head's product with omega differentiated by
  hand (:func:`reprdice.nets.softplus_projection`). The feature penalty adds one pass of phi
  at the B interpolates (0.83x the updates/s of f_xi alone: 46.1 against 55.8, float32,
  1 thread, benchmarks/speed.py, session 17). f_xi sees its 3B rows in one pass, the actor
  its 2B rows in one pass; no value leaves the device during an update.
- The representation is an artifact (``representation=DIR``) or is pre-trained inline on the
  expert and auxiliary data. The training loop runs the inline pre-training before the first
  update (:meth:`ReprValueDICE.pretrain_inline`) into ``RUN/representation``, where it
  checkpoints, logs its metrics and leaves its artifact, reusable like any other; a run
  interrupted during it resumes it, and a resumed run restores the representation from its
  own checkpoint instead of training it again.
- The actor and f_xi see states normalised by the expert data's statistics, as ValueDICE's
  and BC's do (``normalizer="representation"``: by the representation's, those of all its
  pre-training data); phi and mu are re-based to those inputs, so either way they compute
  the features they were trained to. States carry the absorbing indicator; the imitation
  stage uses expert data only.
- The actor is ValueDICE's reference actor (:func:`reprdice.nets.reference_actor`:
  orthogonal initialisation, log-std squashed by tanh, initial std 0.22);
  ``reference_actor=False`` is PyTorch's default initialisation with a clamped log-std
  (initial std 1, orthogonal regulariser ~650 instead of ~11, though its gradient stays
  1/50 of the objective's either way: HalfCheetah, first 300 updates).
- ``precision="bfloat16"`` runs the network passes' matrix products in bfloat16 (AMX on
  recent x86 CPUs, tensor cores on GPUs); Q is assembled and the objective reduced in float32.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from torch import nn

from reprdice.algos.base import ImitationData, adam, choice_field, seeded, torch_generator
from reprdice.algos.dice import (DICEOptions, MinMaxUpdate, action_anchor, dice_objective,
                                 gradient_norm_penalty, input_gradient, interpolate,
                                 relu_mlp_input_gradient)
from reprdice.algos.representation import (META_FILE, NEGATIVE_SOURCES, Representation,
                                           RepresentationConfig, pretrain)
from reprdice.algos.valuedice import q_network
from reprdice.data import Batch, Normalizer, TransitionSampler
from reprdice.nets import (PRECISIONS, DynamicsRepresentation, autocast, make_actor,
                           orthogonal_regularization)

# Rows of the feature tables computed per forward pass when they are built.
_TABLE_CHUNK = 4096
NORMALIZERS = ("representation", "expert")


@dataclass(frozen=True)
class ReprValueDICEConfig(DICEOptions):
    """ReprValueDICE's options: the shared DICE ones (:class:`reprdice.algos.dice.DICEOptions`),
    its critic's, and those of pre-training when it runs inline."""

    f_hidden: tuple[int, ...] = field(default=(256, 256), metadata={"may_be_empty": True})
    """Hidden layer widths of f_xi, the free part of Q. Empty, ``()``, leaves it out:
    Q = phi(s,a)^T omega - log(mu(s)^T theta + 1 - gamma), all of its action dependence in
    the representation's span (the paper's Q before its practical f_xi, eq. 13), the
    control that says how much of the imitation phi carries."""
    dual_lr: float = 1e-3
    """Adam learning rate of omega, theta and xi."""
    penalize_features: bool = True
    """Gradient penalty on f_xi + phi^T omega (the whole learnable (s, a) part of Q); False
    penalises f_xi alone, as the authors' code does."""
    normalizer: str = choice_field("expert", NORMALIZERS)
    """Statistics the actor and f_xi normalise states with: the expert data's (ValueDICE's
    and BC's) or the representation's (all its pre-training data). phi and mu are re-based
    to the same inputs exactly (:meth:`Representation.rebased`), so they compute the same
    features either way. On expert data alone the two are the same statistics. With
    auxiliary data they are not: HalfCheetah + 40 medium episodes (small budget, 3 seeds)
    ended at 7.7 +- 1.0 on the representation's statistics, whose body-pitch spread is 11x
    the expert's (the medium policies flip), and at 57.9 +- 11.2 on the expert's."""
    repr_feature_dim: int = 1024
    """Inline pre-training: k."""
    repr_hidden: tuple[int, ...] = (256, 256)
    """Inline pre-training: hidden widths of phi and mu."""
    repr_steps: int = 20_000
    """Inline pre-training: updates."""
    repr_lr: float = 3e-4
    """Inline pre-training: learning rate."""
    repr_log_reg: float = 1.0
    """Inline pre-training: lambda of the log regulariser."""
    repr_negatives: str = choice_field("expert", NEGATIVE_SOURCES)
    """Inline pre-training: negatives from expert states or all states."""
    repr_batch_size: int = 256
    """Inline pre-training: batch size."""
    repr_precision: str = choice_field("float32", PRECISIONS)
    """Inline pre-training: float32 or bfloat16 matrix products."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.normalizer not in NORMALIZERS:
            raise ValueError(f"normalizer must be one of {', '.join(NORMALIZERS)}, "
                             f"got {self.normalizer!r}")
        if not self.f_hidden and not self.penalize_features:
            raise ValueError("f_hidden=() leaves only phi^T omega to penalise: "
                             "penalize_features must be True")
        self.representation_config  # validates the inline pre-training fields now, not at step 1

    @property
    def representation_config(self) -> RepresentationConfig:
        names = {f.name for f in fields(RepresentationConfig)}
        return RepresentationConfig(**{f.name[5:]: getattr(self, f.name) for f in fields(self)
                                       if f.name.startswith("repr_") and f.name[5:] in names})


def log_argument(mu: torch.Tensor, theta_raw: torch.Tensor, gamma: float) -> torch.Tensor:
    """mu(s)^T softplus(theta_raw) + 1 - gamma, >= 1 - gamma whenever mu >= 0."""
    return mu @ nn.functional.softplus(theta_raw) + (1.0 - gamma)


def repr_q(f_values: torch.Tensor, phi_omega: torch.Tensor,
           log_arg: torch.Tensor) -> torch.Tensor:
    """Q = f_xi(s,a) + phi(s,a)^T omega - log(mu(s)^T theta + 1 - gamma) (paper eq. 17), from
    its parts: f_xi(s,a), phi(s,a)^T omega and the :func:`log_argument`."""
    return f_values + phi_omega - torch.log(log_arg)


def _inverse_softplus(value: torch.Tensor) -> torch.Tensor:
    return value + torch.log(-torch.expm1(-value))


@dataclass
class _FeatureTables:
    """phi(s,a) of every expert row and mu of its states and next states, computed once.

    The update needs only phi^T omega and mu^T theta of the batch's rows. Tables of more
    rows than a batch gather those rows and project them; smaller ones project whole.
    (Projecting a whole table reads all of it, forward and backward: at one 1000-step
    demonstration, k = 1024 and batch 256, gathering made the update 3% faster.)
    """

    phi: torch.Tensor  # (N, k)
    mu_both: torch.Tensor  # (2N, k): mu(s) of every row, then mu(s')
    mu_start: torch.Tensor  # (E, k): mu of every demonstration's first state
    gather_above: int

    @property
    def mu(self) -> torch.Tensor:
        return self.mu_both[:len(self.phi)]

    @property
    def mu_next(self) -> torch.Tensor:
        return self.mu_both[len(self.phi):]

    def project(self, index: torch.Tensor, omega: torch.Tensor, theta: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """phi(s,a)^T omega, mu(s)^T theta, mu(s')^T theta of the batch's rows."""
        n = len(self.phi)
        if n <= self.gather_above:
            mu_theta = self.mu_both @ theta
            return (self.phi @ omega).index_select(0, index), mu_theta[:n][index], mu_theta[n:][index]
        return (self.phi.index_select(0, index) @ omega,
                self.mu.index_select(0, index) @ theta, self.mu_next.index_select(0, index) @ theta)


class ReprValueDICE(MinMaxUpdate):
    def __init__(self, config: ReprValueDICEConfig, data: ImitationData,
                 representation: Representation | None, seed: int, device: torch.device,
                 representation_source: str | None = None) -> None:
        self.config, self.data, self.seed, self.device = config, data, seed, device
        self.representation_source = representation_source
        expert_transitions = data.expert.transitions(absorbing=True)
        feature_dim = config.repr_feature_dim if representation is None else representation.feature_dim
        if config.normalizer == "expert":
            self.normalizer = Normalizer.fit(expert_transitions.observations, absorbing=True)
        elif representation is None:  # inline pre-training fits the same statistics
            everything = data.all_episodes().transitions(absorbing=True)
            self.normalizer = Normalizer.fit(everything.observations, absorbing=True)
        else:
            self.normalizer = representation.normalizer
        self.expert = TransitionSampler(expert_transitions, self.normalizer,
                                        config.batch_size, seed, device)
        obs_dim = self.expert.table.observations.shape[1]
        with seeded(seed):
            self.actor = make_actor(obs_dim, data.act_dim, config.actor_hidden,
                                    config.reference_actor).to(device)
            # None: Q has no free part (f_hidden=()), f_xi = 0.
            self.f = (q_network(obs_dim, data.act_dim, config.f_hidden).to(device)
                      if config.f_hidden else None)
        self.omega = nn.Parameter(torch.zeros(feature_dim, device=device))
        self.theta_raw = nn.Parameter(torch.zeros(feature_dim, device=device))
        self.dual_optimizer = adam(self.dual_parameters(), lr=config.dual_lr)
        self.actor_optimizer = adam(self.actor.parameters(), lr=config.actor_lr)
        self.noise = torch_generator(seed, 10, device)
        self.updates = 0  # updates made, for the actor's learning-rate schedule
        self._start_averaging()
        self.representation: Representation | None = None
        self.features: DynamicsRepresentation | None = None  # phi, mu on self.normalizer's inputs
        self.tables: _FeatureTables | None = None
        if representation is not None:
            self._attach(representation)

    @classmethod
    def from_data(cls, data: ImitationData, config: ReprValueDICEConfig, seed: int,
                  device: torch.device, representation: str | None = None) -> "ReprValueDICE":
        loaded = None
        if representation is not None:
            loaded = Representation.load(representation, device)
            loaded.check_fits(data.obs_dim, data.act_dim, representation)
        return cls(config, data, loaded, seed, device, representation_source=representation)

    # ------------------------------------------------------------------ representation
    @property
    def pretrains_inline(self) -> bool:
        """True while this learner has no representation yet: it pre-trains one itself
        (at :meth:`pretrain_inline`, or else at its first update)."""
        return self.representation is None

    def pretrain_inline(self, out: str | Path | None = None, sink: Any | None = None,
                        log_every: int = 1000, checkpoint_every: int = 10_000,
                        on_step: Callable[[int], None] | None = None) -> None:
        """Pre-train the inline representation now (nothing to do when there is one).

        With ``out`` it is :func:`pretrain`'s: checkpointed there and resumed from there,
        and ``out`` holds the artifact afterwards; an artifact already complete in ``out``
        (a run stopped after its pre-training, before its first checkpoint) is loaded
        instead, if it was pre-trained with this config and seed.
        """
        if self.representation is not None:
            return
        config = self.config.representation_config
        if out is not None and (Path(out) / META_FILE).exists():
            found = Representation.load(out, self.device)
            if found.config != config or found.provenance.get("seed") != self.seed:
                raise ValueError(f"{out} holds a representation pre-trained with other "
                                 "settings than this run's; delete it or choose another run")
            self._attach(found)
            return
        self._attach(pretrain(self.data, config, self.seed, self.device, sink=sink, out=out,
                              log_every=log_every, checkpoint_every=checkpoint_every,
                              on_step=on_step))

    def _ensure_representation(self) -> None:
        self.pretrain_inline()

    @torch.no_grad()
    def _attach(self, representation: Representation) -> None:
        self.representation = representation
        nets = self.features = representation.rebased(self.normalizer)
        table = self.expert.table
        chunks = [(table.observations[i:i + _TABLE_CHUNK], table.actions[i:i + _TABLE_CHUNK],
                   table.next_observations[i:i + _TABLE_CHUNK])
                  for i in range(0, len(table.actions), _TABLE_CHUNK)]
        self.tables = _FeatureTables(
            phi=torch.cat([nets.phi(s, a) for s, a, _ in chunks]),
            mu_both=torch.cat([nets.mu(s) for s, _, _ in chunks]
                              + [nets.mu(s_next) for _, _, s_next in chunks]),
            mu_start=nets.mu(self.expert.initial_observations),
            gather_above=self.config.batch_size)
        mean_mu = self.tables.mu.sum(-1).mean().clamp_min(1e-12)
        self.theta_raw.copy_(_inverse_softplus(torch.full_like(self.theta_raw,
                                                               self.config.gamma) / mean_mu))

    # ------------------------------------------------------------------ learner protocol
    def next_batch(self) -> tuple[torch.Tensor, Batch, torch.Tensor | None]:
        """Row indices, their rows and, with ``initial_states="starts"``, which
        demonstration's first state each s0 is."""
        self._ensure_representation()
        index = self.expert.sample_index()
        starts = None
        if self.config.initial_states == "starts":
            starts = self.expert.sample_start_index(len(index), self.noise)
        return index, self.expert.take(index), starts

    def update(self, batch: tuple[torch.Tensor, Batch, torch.Tensor | None]
               ) -> dict[str, torch.Tensor]:
        self._ensure_representation()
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
        self._ensure_representation()
        return self._phi_omega(torch.cat([observations, actions], -1))

    def q_values(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q(s, a) of eq. 17, (N,), at states normalised as the actor's (absorbing
        indicator last): what the update computes from its tables, evaluated anywhere."""
        self._ensure_representation()
        pairs = torch.cat([observations, actions], -1)
        log_arg = log_argument(self.features.mu(observations), self.theta_raw, self.config.gamma)
        return repr_q(self._f_values(pairs), self._phi_omega(pairs), log_arg)

    def _f_values(self, pairs: torch.Tensor) -> torch.Tensor:
        """f_xi(s, a), (N,), float32; zeros when Q has no free part."""
        if self.f is None:
            return pairs.new_zeros(len(pairs), dtype=torch.float32)
        return self.f(pairs).float().squeeze(-1)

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
                points = interpolate(expert_pairs, policy_pairs[:n].detach(), self.noise)
                gradient = (input_gradient(self.f, points) if self.f is not None
                            else torch.zeros_like(points))
                if c.penalize_features:
                    # d/dx softplus(z(x))^T w = (sigmoid(z) * w) dz/dx, with w = omega / sqrt(k).
                    omega_scaled = self.omega * phi_head.scale
                    gradient = gradient + relu_mlp_input_gradient(
                        phi_head.body, points.detach(), lambda z: torch.sigmoid(z) * omega_scaled)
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

    def inline_representation(self) -> Representation | None:
        """The representation this learner pre-trained itself, or None when it reuses an
        artifact; the training loop saves it with the run (``representation/``)."""
        if self.representation_source is not None:
            return None
        self._ensure_representation()
        return self.representation

    def state_dict(self) -> dict[str, Any]:
        self._ensure_representation()
        state = {"config": asdict(self.config), "actor": self.actor.state_dict(),
                 "f": self.f.state_dict() if self.f is not None else None,
                 "omega": self.omega.detach().clone(),
                 "theta_raw": self.theta_raw.detach().clone(),
                 "dual_optimizer": self.dual_optimizer.state_dict(),
                 "actor_optimizer": self.actor_optimizer.state_dict(),
                 "expert_sampler": self.expert.state_dict(), "noise": self.noise.get_state(),
                 "normalizer": self.normalizer.state_dict(), "updates": self.updates,
                 **self._averaging_state()}
        if self.representation_source is None:  # inline: the checkpoint must carry it
            state["representation"] = self.representation.to_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "representation" in state and self.representation is None:
            self._attach(Representation.from_state(state["representation"], self.device))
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
