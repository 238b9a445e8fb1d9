"""The maths ValueDICE, ReprValueDICE and DemoDICE share: the stable log-mean-exp, the
DICE objective in the paper's Q convention, the gradient penalty on written-out input
gradients, and the actor's behaviour-cloning anchor.

Objective as implemented (ValueDICE, Kostrikov, Nachum and Tompson 2020; the ReprValueDICE
paper's eq. il_dual_valuedice), with x = gamma Q(s', a') - Q(s, a), a' ~ pi(.|s'),
a0 ~ pi(.|s0)::

    J(Q, pi) = log E_{(s,a)~D_E}[exp(x)] + (1 - gamma) E_{s0, a0~pi}[Q(s0, a0)]
    solved as   max_pi min_Q J.

Sign convention: the paper's Q, which is minus the ValueDICE code's nu. The dual (Q's
parameters) descends J, the policy ascends it (:mod:`reprdice.algos.minmax`).

The exp term is computed as a log-mean-exp (logsumexp minus log B): its gradient is the
softmax-weighted average that the ValueDICE code calls the "weighted softmax", and it
cannot overflow.

Deviations:
- From the ReprValueDICE paper: its eq. il_dual_valuedice writes E[exp(x)] (f_* of the KL
  divergence); ValueDICE's log E[exp(x)] (the Donsker-Varadhan form) is used. A minimiser
  of the first (where E[exp(x)] = 1) minimises the second, which is invariant to adding a
  constant to Q, so the policy's gradient at the dual's optimum is the same.
- Not in either paper: the telescoped initial term of :func:`dice_objective`
  (``initial_states="telescoped"``) and :func:`action_anchor` (``bc_weight``), both off by
  default.
- From the ValueDICE code: the input gradient of a ReLU MLP is written out
  (:func:`relu_mlp_input_gradient`) instead of taken by double backward; it is the same
  value (ReLU's second derivative is zero almost everywhere).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn

from reprdice.nets import TanhGaussianActor

# Added to input gradients before their norm, as in the ValueDICE code: keeps the norm's
# own gradient finite where the input gradient is exactly zero.
GRAD_EPS = float(torch.finfo(torch.float32).eps)
PENALTY_POINTS = ("reference", "expert_policy")  # the schemes of penalty_points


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
    E[Q(s, a) - gamma Q(s', a')] instead of (1 - gamma) E[Q(s0, a0)]: it equals
    (1 - gamma) E_{p0}[Q(s0, a0)] for the initial distribution
    p0 = (d_D - gamma P d_D) / (1 - gamma) under which the data's state distribution is
    the discounted occupancy of its own transitions, so the ends of finite episodes
    balance too. With pi the expert, J = log E exp(x) - E[x] >= 0, zero exactly when x is
    constant, where the dual's gradient vanishes.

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


def penalty_points(data_pairs: torch.Tensor, policy_pairs: torch.Tensor, scheme: str,
                   generator: torch.Generator | None,
                   replay_pairs: torch.Tensor | None = None,
                   replay_policy_pairs: torch.Tensor | None = None) -> torch.Tensor:
    """Where the critic's gradient penalty is taken, (P, dim), for both DICE learners.

    ``data_pairs`` are the expert (s, a), ``policy_pairs`` the policy's (s', a' ~ pi(s')) of
    the same rows (detached by the caller). ``scheme`` (:data:`PENALTY_POINTS`):

    - ``"reference"`` (ValueDICE's code): each kind of pair interpolated with its replay
      counterpart, expert (s, a) with replay (s, a) and expert (s', a') with replay
      (s', a'), 2B points; without replay rows the counterpart is the same batch in a random
      order, i.e. pairs of independent expert rows and of independent policy pairs.
    - ``"expert_policy"``: expert (s, a) with the policy's (s', a') of the same row, B
      points, on the segments between the two distributions the objective compares (the
      WGAN-GP reading; replay rows are not used).
    """
    if scheme == "expert_policy":
        return interpolate(data_pairs, policy_pairs, generator)
    if scheme != "reference":
        raise ValueError(f"unknown penalty_points {scheme!r}; choose from {PENALTY_POINTS}")
    if replay_pairs is None:
        order = torch.randperm(len(data_pairs), generator=generator, device=data_pairs.device)
        replay_pairs, replay_policy_pairs = data_pairs[order], policy_pairs[order]
    return torch.cat([interpolate(data_pairs, replay_pairs, generator),
                      interpolate(policy_pairs, replay_policy_pairs, generator)])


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
    activations, hidden = [], inputs
    for linear in layers[:-1:2]:
        hidden = torch.relu(linear(hidden))
        activations.append(hidden.detach())  # only where each unit is active is read
    if head_gradient is None:
        gradient = layers[-1].weight.expand(len(inputs), -1)
    else:
        gradient = head_gradient(layers[-1](hidden)) @ layers[-1].weight
    for linear, active in zip(reversed(layers[:-1:2]), reversed(activations)):
        # ReLU's own backward (the gradient where the unit is active, 0 elsewhere), itself
        # differentiable in the gradient: one pass, where a float mask took a comparison, a
        # cast and a product.
        gradient = torch.ops.aten.threshold_backward(gradient, active, 0) @ linear.weight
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


def action_anchor(actor: TanhGaussianActor, observations: torch.Tensor,
                  actions: torch.Tensor) -> torch.Tensor:
    """mean over the real rows and action coordinates of (tanh(mean(s)) - a)^2: the actor's
    deterministic action against the expert's, the quantity ``eval/action_mse_demos``
    reports; the actor's loss adds it weighted by ``bc_weight``. Rows whose state is the
    absorbing state (indicator, the last coordinate, 1) are left out: no decision is taken
    there and their action is a uniform draw. Zero when the batch has no real row."""
    real = (observations[:, -1] < 0.5).to(actions.dtype)
    squared = (actor.deterministic(observations).float() - actions).pow(2).mean(-1)
    return (squared * real).sum() / real.sum().clamp_min(1.0)
