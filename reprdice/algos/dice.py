"""The pieces ValueDICE, ReprValueDICE and DemoDICE share: the stable log-mean-exp, the
ValueDICE objective in the paper's Q convention, the gradient penalty, and the simultaneous
min-max step.

Sign convention (paper eq. 13, ValueDICE with nu = -Q)::

    J(Q, pi) = log E_{(s,a)~D_E}[exp(gamma Q(s', a') - Q(s, a))] + (1 - gamma) E_{s0, a0~pi}[Q(s0, a0)]
    a' ~ pi(.|s'),   solved as   max_pi min_Q J.

The dual (Q's parameters) descends J, the policy ascends it. The exp term is computed as a
log-mean-exp (logsumexp minus log B): its gradient is the softmax-weighted average that the
ValueDICE code calls the "weighted softmax", and it cannot overflow.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from reprdice.algos.base import choice_field
from reprdice.nets import PRECISIONS, TanhGaussianActor, check_precision
from reprdice.policies import ActorPolicy

# Added to input gradients before their norm, as in the ValueDICE code: keeps the norm's
# own gradient finite where the input gradient is exactly zero.
GRAD_EPS = float(torch.finfo(torch.float32).eps)


INITIAL_STATES = ("states", "next_states", "starts", "telescoped")


def check_initial_states(choice: str) -> None:
    """``states``: s0 are the batch's expert states (ValueDICE's choice). ``next_states``: s0
    are the batch's expert next states, so a0 is the policy action a' already drawn there and
    the policy-side work (actor, Q at policy pairs) halves; the next-state marginal of the
    expert data differs from its state marginal only at the ends of episodes. ``starts``: s0
    are the demonstrations' first states (the DICE objective's own initial distribution, as
    DemoDICE samples it). With ``states`` an episode's first state is never an s', so the
    actor learns its action there from the (1 - gamma)-weighted initial term alone, one
    batch row in N; ``starts`` puts the whole initial term on it.

    ``telescoped``: the initial term is estimated over the batch's expert transitions as
    E_D[Q(s, a) - gamma Q(s', a')] with a ~ pi(.|s), a' ~ pi(.|s') (a' the exp term's draw),
    which is (1 - gamma) E_{p0}[Q(s0, a0)] for the one initial distribution p0 under which
    the data's state distribution is exactly the discounted occupancy of its transitions,
    p0 = (d_D - gamma P d_D) / (1 - gamma). Sampling s0 from the expert states (``states``)
    gives each middle state of an episode the same (1 - gamma) / N weight, but not its ends:
    an episode's first state is never an s', so there Q(s, a_E) is pushed up with weight 1 / N
    and Q(s, pi(s)) down with only (1 - gamma) / N, and its last s' is pushed down and never
    up. Telescoped, the ends balance too: with pi the expert, J = log E exp(x) - E[x] >= 0,
    zero exactly when x is constant, where the dual's gradient vanishes, so the expert is an
    equilibrium of finite demonstrations, not only of their stationary limit. Same work as
    ``states``; the replay regularisation's initial term is ValueDICE's telescoped form too."""
    if choice not in INITIAL_STATES:
        raise ValueError(f"initial_states must be one of {', '.join(INITIAL_STATES)}, got {choice!r}")


UPDATE_ORDERS = ("simultaneous", "alternating")


def check_update_order(order: str) -> None:
    """``simultaneous``: the dual and the policy step on gradients read from one graph (the
    ValueDICE reference). ``alternating``: the dual steps first; the policy then steps on
    the objective re-evaluated with the updated dual, at the same sampled actions (the
    ReprValueDICE paper's Algorithm 1, "alternatively"). Alternating costs a second forward
    and backward pass of Q and the actor, without the gradient penalty.
    """
    if order not in UPDATE_ORDERS:
        raise ValueError(f"update_order must be one of {', '.join(UPDATE_ORDERS)}, got {order!r}")


def check_dual_steps(dual_steps: int) -> None:
    """Dual steps per update: the first on the update's batch, each further one on a batch
    of its own, drawn in the update; the policy steps once, on the last dual step's batch.
    More than one keeps the dual nearer its best response to the current policy (WGAN's
    several critic steps per generator step), at that many times the dual's work. With one,
    the actor's last iterate cycles (``benchmarks/dice_toy.py``). Measured with ValueDICE
    at the small budget, 3 seeds (benchmarks/results/2026-12-14/session12.md): 3 raise the
    late level from 61.7 to 76.7 on Hopper and from 40.2 to 49.6 on HalfCheetah, and lower
    the held-out action error on both (0.0137 to 0.0105, 0.0247 to 0.0230)."""
    if dual_steps < 1:
        raise ValueError(f"dual_steps must be >= 1, got {dual_steps}")


def check_actor_average(decay: float) -> None:
    """0: the policy is the actor's last iterate (the reference). d in (0, 1): the policy is
    an exponential moving average of the actor's weights with decay d (Polyak averaging,
    :func:`average_into`). In a min-max game the averaged iterate settles where the last
    one cycles, and the DICE actors' last iterates cycle (``benchmarks/dice_toy.py``).
    Measured at the small budget, 3 seeds (benchmarks/results/2026-12-14/session12.md):
    0.999 lifts Hopper's late level from 61.7 to 80.3 (ValueDICE) and 58.6 to 75.4
    (ReprValueDICE) by removing its collapses, but lowers HalfCheetah's (40.2 to 34.4,
    53.9 to 41.2), whose scores climb late in 10k updates, where a 1000-update average
    lags."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"actor_average must be in [0, 1) (0: no averaging), got {decay}")


def average_into(average: nn.Module, current: nn.Module, decay: float, updates: int) -> None:
    """average <- d average + (1 - d) current, parameter by parameter, with
    d = min(decay, (1 + updates) / (10 + updates)): the early averages follow the actor
    instead of holding on to its initialisation (TensorFlow's ExponentialMovingAverage
    with num_updates)."""
    d = min(decay, (1.0 + updates) / (10.0 + updates))
    with torch.no_grad():
        for kept, new in zip(average.parameters(), current.parameters()):
            kept.lerp_(new, 1.0 - d)


def check_bc_weight(weight: float) -> None:
    """0: the actor ascends the DICE objective alone (the papers). w > 0: its step also
    descends w * :func:`action_anchor`, the squared error of its deterministic action on the
    batch's expert pairs, a behaviour-cloning anchor that is not part of ValueDICE or
    ReprValueDICE. Why one exists: on go2-trot the DICE actors fit the demonstrations 40x
    worse than BC (action MSE 2.0-2.8e-4 against 5.7e-6), and about 70% of that error is a
    response to sensor noise the demonstrator does not have
    (benchmarks/results/2026-12-14/session16.md); the anchor pulls the actor's input
    gradient towards the demonstrator's, which the critic's action gradient pins down only
    loosely. The anchor is computed, and logged as ``action_anchor``, in the passes that
    step the policy only (with ``update_order="alternating"`` the logged metrics are the
    dual pass's, so it is not logged there)."""
    if not weight >= 0:
        raise ValueError(f"bc_weight must be >= 0 (0: no anchor), got {weight}")


def action_anchor(actor: TanhGaussianActor, observations: torch.Tensor,
                  actions: torch.Tensor) -> torch.Tensor:
    """mean over the real rows and action coordinates of (tanh(mean(s)) - a)^2: the actor's
    deterministic action against the expert's, the quantity ``eval/action_mse_demos``
    reports. Rows whose state is the absorbing state (indicator, the last coordinate, 1)
    are left out: no decision is taken there and their action is a uniform draw. Zero when
    the batch has no real row."""
    real = (observations[:, -1] < 0.5).to(actions.dtype)
    squared = (actor.deterministic(observations).float() - actions).pow(2).mean(-1)
    return (squared * real).sum() / real.sum().clamp_min(1.0)


def check_decay_steps(decay_steps: int) -> None:
    if decay_steps < 0:
        raise ValueError(f"actor_lr_decay_steps must be >= 0 (0: constant), got {decay_steps}")


def check_penalty_target(target_norm: float) -> None:
    """The DICE gradient penalty's target norm: 1 gives (||g|| - 1)^2, the reference's
    (WGAN-GP); 0 gives ||g||^2, zero-centred, the form that lets a GAN-like min-max converge
    to its equilibrium (Mescheder, Geiger and Nowozin 2018), where the optimal Q is flat.

    Measured at 0 (benchmarks/results/2026-12-14/session10.md): small-budget Hopper, 3
    seeds, the DICE actors fit the expert worse (held-out action MSE ValueDICE 0.0195,
    ReprValueDICE 0.0234, against 0.0133 and 0.0144 at 1); ValueDICE on go2-trot (30k
    updates, seed 0) stops falling (0.15 falls per episode, against 0.95) because it stands
    instead of trotting (foot air time 1.5%, stock 34%). So the default stays 1.

    Any target in between gives Q that slope. The Q gaps between the expert's and the
    policy's actions scale with it, and so does the spread of the exp term's weights, which
    starve the states where the policy is worst of the actor's step
    (``benchmarks/critic_probe.py``). Measured at 0.1 with ``initial_states="telescoped"``
    (benchmarks/results/2026-12-14/session14.md), ValueDICE, small budget, 3 seeds:
    - Hopper: late level 78.5 (73.2 at 1);
    - Walker2d: held-out action error 0.0690 (0.0823 at 1), but it still falls;
    - on Walker2d's start transient (step 5) the actor's error falls to 0.028 in 10k
      updates, where at 1 it stays at 0.94-1.04.
    """
    if not target_norm >= 0:
        raise ValueError(f"gradient_penalty_target must be >= 0, got {target_norm}")


@dataclass(frozen=True)
class DICEOptions:
    """The options ValueDICE's and ReprValueDICE's configs share: the discount, the actor and
    its step, the gradient penalty, and how an update samples and steps. Each learner's
    config adds its own critic's fields."""

    gamma: float = 0.99
    """Discount."""
    actor_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor."""
    actor_lr: float = 1e-5
    """Adam learning rate of the actor."""
    actor_lr_decay_steps: int = 0
    """0: the actor's learning rate stays ``actor_lr`` (the reference). N > 0: it falls from
    ``actor_lr`` to 0 along a half cosine over the first N updates (:func:`decayed_lr`); set
    N to the run's updates."""
    actor_average: float = 0.0
    """0: the policy is the actor's last iterate (the reference); d in (0, 1): an exponential
    moving average of the actor's weights with decay d, e.g. 0.999
    (:func:`check_actor_average`)."""
    gradient_penalty: float = 10.0
    """Weight of the gradient penalty on the critic."""
    gradient_penalty_target: float = 1.0
    """Input-gradient norm the penalty pulls towards: 1 (the reference's WGAN-GP), 0
    (zero-centred) or a slope in between such as 0.1 (:func:`check_penalty_target`)."""
    orthogonal_reg: float = 1e-4
    """Weight of the orthogonal regulariser on the actor."""
    reference_actor: bool = True
    """The ValueDICE reference's actor (:func:`reprdice.nets.reference_actor`: orthogonal
    initialisation, log-std squashed by tanh, initial std 0.22); False: PyTorch's default
    initialisation and a clamped log-std (initial std 1), this project's actor before
    session 5."""
    batch_size: int = 256
    """Expert transitions per update (ValueDICE draws as many replay ones when it has
    auxiliary data)."""
    precision: str = choice_field("float32", PRECISIONS)
    """Matrix products in float32 or bfloat16 (faster on CPUs with AMX and on GPUs)."""
    initial_states: str = choice_field("states", INITIAL_STATES)
    """s0: the batch's expert states (the reference), its next states reusing a' (half the
    policy work), ``starts``, the demonstrations' first states, or ``telescoped``, the
    batch's states with the initial term telescoped over its transitions
    (:func:`check_initial_states`)."""
    update_order: str = choice_field("simultaneous", UPDATE_ORDERS)
    """Dual and policy steps from one graph (ValueDICE's reference) or alternating, the
    dual first, as the paper's Algorithm 1 (:func:`check_update_order`)."""
    dual_steps: int = 1
    """Dual steps per update, on batches of their own; the policy steps once
    (:func:`check_dual_steps`)."""
    bc_weight: float = 0.0
    """0: the papers' actor objective. w > 0 adds w times the squared error of the actor's
    deterministic action on the expert batch to the actor's loss, a behaviour-cloning
    anchor outside both papers (:func:`check_bc_weight`)."""

    def __post_init__(self) -> None:
        check_precision(self.precision)
        check_bc_weight(self.bc_weight)
        check_initial_states(self.initial_states)
        check_update_order(self.update_order)
        check_dual_steps(self.dual_steps)
        check_decay_steps(self.actor_lr_decay_steps)
        check_actor_average(self.actor_average)
        check_penalty_target(self.gradient_penalty_target)


def decayed_lr(base_lr: float, update: int, decay_steps: int) -> float:
    """The actor's learning rate at ``update`` (counted from 0): ``base_lr`` when
    ``decay_steps`` is 0, else ``base_lr`` falling along a half cosine to 0 at update
    ``decay_steps`` and 0 after it.

    Why: the actor's gradient comes through a Q that is itself being learned, so near the
    expert its direction is mostly noise and a constant step leaves the policy at an error
    floor that grows with the step (at 1e-4 the DICE actors fit worse than at 1e-5, sessions 5
    and 8). A decaying step approaches fast and then settles (stochastic approximation's
    Robbins-Monro condition). ValueDICE's reference keeps the step constant.

    Measured at the small budget (benchmarks/results/2026-12-13/session9.md): from 1e-4,
    both DICE actors' held-out action MSE is 13-26% lower than at a constant 1e-5 on all
    four MuJoCo tasks, but the scores are not higher, so the default stays constant.
    """
    if decay_steps <= 0:
        return base_lr
    progress = min(update / decay_steps, 1.0)
    return base_lr * 0.5 * (1.0 + math.cos(math.pi * progress))


def schedule_lr(optimizer: torch.optim.Optimizer, base_lr: float, update: int,
                decay_steps: int) -> None:
    """Give ``optimizer`` its :func:`decayed_lr` for ``update`` (nothing to do when
    ``decay_steps`` is 0: it keeps ``base_lr``)."""
    if decay_steps:
        for group in optimizer.param_groups:
            group["lr"] = decayed_lr(base_lr, update, decay_steps)


def log_mean_exp(values: torch.Tensor, log_weights: torch.Tensor | None = None) -> torch.Tensor:
    """log sum_i w_i exp(x_i) with weights summing to one (uniform when None), stably."""
    if log_weights is None:
        return torch.logsumexp(values, 0) - math.log(values.shape[0])
    return torch.logsumexp(values + log_weights, 0)


def dice_objective(q_expert: torch.Tensor, q_next: torch.Tensor, q_initial: torch.Tensor,
                   gamma: float, q_replay: torch.Tensor | None = None,
                   q_replay_next: torch.Tensor | None = None,
                   replay_weight: float = 0.0, q_initial_next: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """J(Q, pi) of the module docstring from Q values of one batch; returns (J, metrics).

    With ``q_initial_next`` (Q at the policy's pairs on the next states of the rows whose
    policy pairs gave ``q_initial``) the initial term is the telescoped
    E[Q(s, a) - gamma Q(s', a')] instead of (1 - gamma) E[Q(s0, a0)]
    (:func:`check_initial_states`, ``telescoped``).

    With replay rows and ``replay_weight`` w > 0 (ValueDICE's replay regularisation), the
    expert distribution is replaced by the mixture (1-w) D_E + w D_R in both terms::

        log[(1-w) E_E exp(x) + w E_R exp(x)] + (1-w)(1-gamma) E[Q(s0,a0)] + w E_R[Q(s,a) - gamma Q(s',a')]

    with x = gamma Q(s',a') - Q(s,a); the last term is the mixture's telescoped initial term.
    """
    expert_diff = gamma * q_next - q_expert
    if q_initial_next is None:
        initial = (1.0 - gamma) * q_initial.mean()
    else:
        initial = (q_initial - gamma * q_initial_next).mean()
    if q_replay is None or replay_weight <= 0.0:
        nonlinear = log_mean_exp(expert_diff)
        linear = initial
    else:
        replay_diff = gamma * q_replay_next - q_replay
        n_e, n_r = len(expert_diff), len(replay_diff)
        log_weights = torch.cat([
            torch.full((n_e,), math.log((1.0 - replay_weight) / n_e), device=q_expert.device),
            torch.full((n_r,), math.log(replay_weight / n_r), device=q_expert.device)])
        nonlinear = log_mean_exp(torch.cat([expert_diff, replay_diff]), log_weights)
        linear = (1.0 - replay_weight) * initial - replay_weight * replay_diff.mean()
    objective = nonlinear + linear
    return objective, {"dice/objective": objective.detach(), "dice/log_mean_exp": nonlinear.detach(),
                       "dice/initial_term": linear.detach(), "dice/q_expert": q_expert.mean().detach()}


def interpolate(first: torch.Tensor, second: torch.Tensor,
                generator: torch.Generator | None) -> torch.Tensor:
    """Row-wise random convex combinations u * first + (1 - u) * second, u ~ U(0, 1)."""
    u = torch.rand((first.shape[0], 1), generator=generator, device=first.device, dtype=first.dtype)
    return u * first + (1.0 - u) * second


def relu_mlp_input_gradient(net: nn.Sequential, inputs: torch.Tensor,
                            head_gradient: Callable[[torch.Tensor], torch.Tensor] | None = None
                            ) -> torch.Tensor:
    """grad_x of a ReLU MLP (Linear, ReLU, ..., Linear) composed with a scalar head, written out.

    Without ``head_gradient`` the net's own (single) output is the scalar. Otherwise the
    scalar is h(net(x)) and ``head_gradient(net(x))`` returns dh/d(net(x)), row by row (e.g.
    sigmoid(z) * w for h(z) = softplus(z)^T w).

    The chain W_1^T diag(m_1) ... W_L^T g with the ReLU masks m held constant is what double
    backward computes (ReLU's second derivative is zero almost everywhere), as an ordinary
    differentiable graph: fewer autograd nodes than a backward of a backward.
    """
    layers = list(net)
    masks, hidden = [], inputs
    for linear in layers[:-1:2]:
        pre = linear(hidden)
        masks.append((pre > 0).to(pre.dtype))  # a float mask multiplies ~5x faster than a bool
        hidden = pre.clamp_min(0)
    if head_gradient is None:
        gradient = layers[-1].weight.expand(len(inputs), -1)
    else:
        gradient = head_gradient(layers[-1](hidden)) @ layers[-1].weight
    for linear, mask in zip(reversed(layers[:-1:2]), reversed(masks)):
        gradient = (gradient * mask) @ linear.weight
    return gradient


def _is_scalar_relu_mlp(function: Callable) -> bool:
    if not isinstance(function, nn.Sequential) or len(function) % 2 == 0:
        return False
    layers = list(function)
    return (all(isinstance(m, nn.Linear) for m in layers[::2])
            and all(isinstance(m, nn.ReLU) for m in layers[1::2])
            and layers[-1].out_features == 1)


def input_gradient(function: Callable[[torch.Tensor], torch.Tensor],
                   points: torch.Tensor) -> torch.Tensor:
    """grad_x f(x) at ``points`` (detached), differentiable in f's parameters.

    For a scalar ReLU MLP it is written out (:func:`relu_mlp_input_gradient`); anything else
    goes through double backward.
    """
    points = points.detach()
    if _is_scalar_relu_mlp(function):
        return relu_mlp_input_gradient(function, points)
    points.requires_grad_(True)
    outputs = function(points)
    (gradient,) = torch.autograd.grad(outputs.sum(), points, create_graph=True)
    return gradient


def gradient_norm_penalty(gradient: torch.Tensor, target_norm: float | None = 1.0) -> torch.Tensor:
    """mean (||g|| - target)^2 over rows of input gradients g, or mean ||g||^2 when
    ``target_norm`` is None or 0 (the same value, without the norm's kink at g = 0)."""
    if not target_norm:
        return (gradient + GRAD_EPS).pow(2).sum(-1).mean()
    return ((gradient + GRAD_EPS).norm(dim=-1) - target_norm).pow(2).mean()


def gradient_penalty(function: Callable[[torch.Tensor], torch.Tensor], points: torch.Tensor,
                     target_norm: float | None = 1.0) -> torch.Tensor:
    """mean (||grad_x f(x)|| - 1)^2 at ``points`` (WGAN-GP, as ValueDICE), differentiable in
    f's parameters; ``target_norm=None`` gives mean ||grad_x f(x)||^2 (DemoDICE's nu)."""
    return gradient_norm_penalty(input_gradient(function, points), target_norm)


def descend(loss: torch.Tensor, params: Sequence[nn.Parameter],
            optimizer: torch.optim.Optimizer) -> None:
    """One optimiser step of ``params`` down ``loss``; no other parameter's gradient is
    computed or touched."""
    params = list(params)
    grads = torch.autograd.grad(loss, params, allow_unused=True)
    for param, grad in zip(params, grads):
        param.grad = grad
    optimizer.step()


@contextlib.contextmanager
def rewound(generator: torch.Generator, state: torch.Tensor) -> Iterator[None]:
    """Run the block with ``generator`` at an earlier ``state``, then put it back where it
    was: the block replays draws already made (the alternating update's policy pass redraws
    its dual pass's action noise) without changing the stream that follows it."""
    end = generator.get_state()
    generator.set_state(state)
    try:
        yield
    finally:
        generator.set_state(end)


# losses(dual, policy) -> (J, weighted dual penalty or None, weighted policy penalty, metrics):
# the DICE objective of one batch, built for the dual's step, the policy's step, or both.
DiceLosses = Callable[[bool, bool], tuple[torch.Tensor, torch.Tensor | None, torch.Tensor,
                                          dict[str, torch.Tensor]]]


def dice_step(update_order: str, losses: DiceLosses, dual_params: Sequence[nn.Parameter],
              policy_params: Sequence[nn.Parameter], dual_optimizer: torch.optim.Optimizer,
              policy_optimizer: torch.optim.Optimizer, generator: torch.Generator,
              earlier_dual_steps: Sequence[DiceLosses] = ()) -> dict[str, torch.Tensor]:
    """One update of a DICE min-max in ``update_order`` (:func:`check_update_order`);
    returns the metrics of the (last) dual pass.

    Simultaneous: one pass, :func:`minmax_step`. Alternating: the dual descends
    J + dual penalty; then ``losses`` runs again with ``generator`` rewound (the same action
    noise, so the same actions) and the updated dual, and the policy descends
    -J + policy penalty. The dual pass builds no graph through the policy, the policy pass
    none for the gradient penalty. ``earlier_dual_steps`` (other batches' losses) are
    dual-only steps made first, in order (:func:`check_dual_steps`).
    """
    for earlier in earlier_dual_steps:
        objective, dual_penalty, _, _ = earlier(True, False)
        descend(objective + dual_penalty, dual_params, dual_optimizer)
    if update_order == "simultaneous":
        objective, dual_penalty, policy_penalty, metrics = losses(True, True)
        minmax_step(objective, dual_penalty, policy_penalty, dual_params, policy_params,
                    dual_optimizer, policy_optimizer)
        return metrics
    start = generator.get_state()
    objective, dual_penalty, _, metrics = losses(True, False)
    descend(objective + dual_penalty, dual_params, dual_optimizer)
    with rewound(generator, start):
        objective, _, policy_penalty, _ = losses(False, True)
    descend(policy_penalty - objective, policy_params, policy_optimizer)
    return metrics


class MinMaxUpdate:
    """``update(batch)`` of a DICE learner, from the learner's ``_losses(batch, dual,
    policy)`` (a :data:`DiceLosses` once given its batch), ``dual_parameters()``,
    ``dual_optimizer``, ``actor``, ``actor_optimizer``, ``noise``, ``updates`` and a
    config with ``update_order``, ``dual_steps``, ``actor_lr``, ``actor_lr_decay_steps``
    and ``actor_average``, ``normalizer`` and ``device``. The learner calls
    :meth:`_start_averaging` once its actor is built; :meth:`policy` acts with
    :meth:`acting_actor`.
    """

    averaged_actor: nn.Module | None = None

    def _start_averaging(self) -> None:
        """The averaged actor (:func:`check_actor_average`), a copy of the actor that no
        optimiser sees; None without averaging."""
        self.averaged_actor = None
        if self.config.actor_average:
            self.averaged_actor = copy.deepcopy(self.actor).requires_grad_(False)

    def acting_actor(self) -> nn.Module:
        """The actor the policy acts with: the averaged one, or the last iterate."""
        return self.averaged_actor if self.averaged_actor is not None else self.actor

    def policy(self) -> ActorPolicy:
        return ActorPolicy(self.acting_actor(), self.normalizer, absorbing=True,
                           device=self.device)

    def _averaging_state(self) -> dict[str, Any]:
        if self.averaged_actor is None:
            return {}
        return {"averaged_actor": self.averaged_actor.state_dict()}

    def _load_averaging_state(self, state: dict[str, Any]) -> None:
        if self.averaged_actor is not None:
            self.averaged_actor.load_state_dict(state["averaged_actor"])

    def update(self, batch: Any) -> dict[str, torch.Tensor]:
        c = self.config
        schedule_lr(self.actor_optimizer, c.actor_lr, self.updates, c.actor_lr_decay_steps)
        self.updates += 1
        # dual_steps > 1: the dual's first steps on this batch and fresh ones, its last
        # step (and the policy's) on the last batch.
        batches = [batch] + [self.next_batch() for _ in range(c.dual_steps - 1)]
        losses = [functools.partial(self._losses, b) for b in batches]
        metrics = dice_step(c.update_order, losses[-1], self.dual_parameters(),
                            list(self.actor.parameters()), self.dual_optimizer,
                            self.actor_optimizer, self.noise, losses[:-1])
        if self.averaged_actor is not None:
            average_into(self.averaged_actor, self.actor, c.actor_average, self.updates - 1)
        return metrics


def minmax_step(objective: torch.Tensor, dual_penalty: torch.Tensor,
                policy_penalty: torch.Tensor, dual_params: Sequence[nn.Parameter],
                policy_params: Sequence[nn.Parameter], dual_optimizer: torch.optim.Optimizer,
                policy_optimizer: torch.optim.Optimizer) -> None:
    """One simultaneous step: the dual descends ``objective + dual_penalty``, the policy
    descends ``-objective + policy_penalty``.

    Both gradients come from one ``torch.autograd.grad`` call on the same graph: the dual
    penalty must not depend on the policy (its inputs are detached) and the policy penalty
    must not depend on the dual, so d(objective + dual_penalty - policy_penalty) read on the
    policy parameters is minus the policy's gradient.
    """
    dual_params, policy_params = list(dual_params), list(policy_params)
    grads = torch.autograd.grad(objective + dual_penalty - policy_penalty,
                                dual_params + policy_params, allow_unused=True)
    for param, grad in zip(dual_params, grads[:len(dual_params)]):
        param.grad = grad
    for param, grad in zip(policy_params, grads[len(dual_params):]):
        param.grad = None if grad is None else grad.neg()
    dual_optimizer.step()
    policy_optimizer.step()

