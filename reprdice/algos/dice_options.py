"""The options ValueDICE and ReprValueDICE share (:class:`DICEOptions`).

Each option's docstring says what it does; its bounds and choices are declared with it
(:func:`reprdice.config.option`). What the objective and the update compute is in
:mod:`reprdice.algos.dice` and :mod:`reprdice.algos.minmax`.
"""

from __future__ import annotations

from dataclasses import dataclass

from reprdice.algos.dice import PENALTY_POINTS
from reprdice.config import Config, option
from reprdice.nets import PRECISIONS

INITIAL_STATES = ("states", "next_states", "starts", "telescoped")
UPDATE_ORDERS = ("simultaneous", "alternating")


@dataclass(frozen=True)
class DICEOptions(Config):
    """The options ValueDICE's and ReprValueDICE's configs share: the discount, the actor and
    its step, the gradient penalty, and how an update samples and steps. Each learner's
    config adds its own critic's fields."""

    gamma: float = option(0.99, gt=0.0, lt=1.0)
    """Discount."""
    actor_hidden: tuple[int, ...] = option((256, 256), min_items=1, item_ge=1)
    """Hidden layer widths of the actor."""
    actor_lr: float = option(1e-5, gt=0.0)
    """Adam learning rate of the actor."""
    actor_lr_decay_steps: int = option(0, ge=0)
    """0: the actor's learning rate stays actor_lr (the reference). N > 0: it falls from
    actor_lr to 0 along a half cosine over the first N updates."""
    actor_average: float = option(0.0, ge=0.0, lt=1.0)
    """0: the policy is the actor's last iterate (the reference); d in (0, 1): an exponential
    moving average of the actor's weights with decay d."""
    gradient_penalty: float = option(10.0, ge=0.0)
    """Weight of the gradient penalty on the critic."""
    gradient_penalty_target: float = option(1.0, ge=0.0)
    """Input-gradient norm t the penalty (||g|| - t)^2 pulls towards: 1 (the reference's
    WGAN-GP), 0 (zero-centred) or a slope in between."""
    penalty_points: str = option("reference", choices=PENALTY_POINTS)
    """Where the gradient penalty is taken: interpolates of expert (s, a) with other expert
    (or replay) pairs and of policy (s', a') with other policy pairs (ValueDICE's reference
    code), or of each expert (s, a) with the policy's (s', a') of its row."""
    orthogonal_reg: float = option(1e-4, ge=0.0)
    """Weight of the orthogonal regulariser on the actor."""
    reference_actor: bool = True
    """The ValueDICE reference's actor (orthogonal initialisation, log-std squashed by tanh,
    initial std 0.22); False: PyTorch's default initialisation and a clamped log-std."""
    batch_size: int = option(256, ge=1, le=65_536)
    """Expert transitions per update (ValueDICE draws as many replay ones when it has
    auxiliary data)."""
    precision: str = option("float32", choices=PRECISIONS)
    """Matrix products in float32 or bfloat16 (faster on CPUs with AMX and on GPUs)."""
    initial_states: str = option("states", choices=INITIAL_STATES)
    """Initial states s0 of the objective: the batch's expert states (ValueDICE's choice),
    its expert next states reusing the action a' already drawn there, the demonstrations'
    first states, or the batch's transitions with the initial term telescoped to
    E[Q(s, a) - gamma Q(s', a')]."""
    update_order: str = option("simultaneous", choices=UPDATE_ORDERS)
    """Dual and policy steps on gradients read from one graph (the ValueDICE reference), or
    alternating: the dual first, then the policy on the objective re-evaluated with the
    updated dual at the same sampled actions (the paper's Algorithm 1)."""
    dual_steps: int = option(1, ge=1, le=100)
    """Dual steps per update, the first on the update's batch, each further one on a batch
    of its own; the policy steps once, on the last dual step's batch."""
    bc_weight: float = option(0.0, ge=0.0)
    """0: the papers' actor objective. w > 0 adds w times the squared error of the actor's
    deterministic action on the expert batch to the actor's loss."""
