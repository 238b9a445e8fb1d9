"""The min-max update of the DICE learners (ValueDICE, ReprValueDICE): one step of both
players, in either order, and the actor's learning-rate schedule and averaging.

The dual (Q's parameters) descends J + c_gp GP, the policy descends -J + c_orth R_orth
(:mod:`reprdice.algos.dice`). Each parameter group's gradient is read from the graph with
``torch.autograd.grad``, so no step touches the other group's ``.grad``.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from torch import nn

from reprdice.policies import ActorPolicy

# losses(dual, policy) -> (J, weighted dual penalty or None, weighted policy penalty, metrics):
# the DICE objective of one batch, built for the dual's step, the policy's step, or both.
DiceLosses = Callable[[bool, bool], tuple[torch.Tensor, torch.Tensor | None, torch.Tensor,
                                          dict[str, torch.Tensor]]]


def average_into(average: nn.Module, current: nn.Module, decay: float, updates: int) -> None:
    """average <- d average + (1 - d) current, parameter by parameter, with
    d = min(decay, (1 + updates) / (10 + updates)): the early averages follow the actor
    instead of holding on to its initialisation (TensorFlow's ExponentialMovingAverage
    with num_updates)."""
    d = min(decay, (1.0 + updates) / (10.0 + updates))
    with torch.no_grad():
        for kept, new in zip(average.parameters(), current.parameters()):
            kept.lerp_(new, 1.0 - d)


def decayed_lr(base_lr: float, update: int, decay_steps: int) -> float:
    """The actor's learning rate at ``update`` (counted from 0): ``base_lr`` when
    ``decay_steps`` is 0, else ``base_lr`` falling along a half cosine to 0 at update
    ``decay_steps`` and 0 after it.

    The actor's gradient comes through a Q that is itself being learned, so a decaying step
    approaches fast and then settles (stochastic approximation's Robbins-Monro condition).
    ValueDICE's reference keeps the step constant.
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


def dice_step(update_order: str, losses: DiceLosses, dual_params: Sequence[nn.Parameter],
              policy_params: Sequence[nn.Parameter], dual_optimizer: torch.optim.Optimizer,
              policy_optimizer: torch.optim.Optimizer, generator: torch.Generator,
              earlier_dual_steps: Sequence[DiceLosses] = ()) -> dict[str, torch.Tensor]:
    """One update of a DICE min-max in ``update_order``; returns the metrics of the (last)
    dual pass.

    Simultaneous: one pass, :func:`minmax_step`. Alternating: the dual descends
    J + dual penalty; then ``losses`` runs again with ``generator`` rewound (the same action
    noise, so the same actions) and the updated dual, and the policy descends
    -J + policy penalty. The dual pass builds no graph through the policy, the policy pass
    none for the gradient penalty. ``earlier_dual_steps`` (other batches' losses) are
    dual-only steps made first, in order.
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
    ``dual_optimizer``, ``actor``, ``actor_optimizer``, ``noise``, ``updates``,
    ``next_batch()`` and a config with ``update_order``, ``dual_steps``, ``actor_lr``,
    ``actor_lr_decay_steps`` and ``actor_average``, ``normalizer`` and ``device``. The
    learner calls :meth:`_start_averaging` once its actor is built; :meth:`policy` acts with
    :meth:`acting_actor`.
    """

    averaged_actor: nn.Module | None = None

    def _start_averaging(self) -> None:
        """The averaged actor, a copy of the actor that no optimiser sees; None without
        averaging."""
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
