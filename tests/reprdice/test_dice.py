"""The DICE objective and the min-max of ValueDICE and ReprValueDICE: closed-form values,
the signs of both players' steps on a case solved by hand, and the positivity of
ReprValueDICE's log argument whatever its parameters."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch
from torch import nn

from algo_support import build, run, tiny_data
from reprdice.algos.dice import (action_anchor, dice_objective, gradient_penalty, log_mean_exp,
                                 penalty_points)
from reprdice.algos.minmax import minmax_step
from reprdice.algos.repr_valuedice import (ReprValueDICE, ReprValueDICEConfig, log_argument,
                                           repr_q)
from reprdice.algos.representation import RepresentationConfig
from reprdice.algos.representation_artifact import Representation
from reprdice.data import Normalizer
from reprdice.nets import DynamicsRepresentation, TanhGaussianActor

GAMMA = 0.99
EXPERT_ACTION, POLICY_ACTION, LR = 0.2, 0.6, 0.1


def test_log_mean_exp_is_exact_and_does_not_overflow():
    assert log_mean_exp(torch.tensor([0.0, math.log(3.0)])).item() == pytest.approx(math.log(2.0))
    assert log_mean_exp(torch.tensor([1000.0, 1000.0])).item() == pytest.approx(1000.0)
    weights = torch.log(torch.tensor([0.25, 0.75]))
    value = log_mean_exp(torch.tensor([0.0, math.log(5.0)]), weights).item()
    assert value == pytest.approx(math.log(0.25 + 0.75 * 5.0))


def test_dice_objective_matches_hand_computation():
    q_expert, q_next, q_init = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0]), torch.tensor([3.0, 5.0])
    objective, _ = dice_objective(q_expert, q_next, q_init, gamma=0.5)
    # x = 0.5 q' - q = [-1, -1.5]; (1 - gamma) E[Q0] = 2.
    expected = math.log((math.exp(-1.0) + math.exp(-1.5)) / 2) + 2.0
    assert objective.item() == pytest.approx(expected, rel=1e-6)


def test_dice_objective_with_replay_mixes_both_terms():
    objective, _ = dice_objective(torch.tensor([1.0]), torch.tensor([0.0]), torch.tensor([3.0]),
                                  0.5, torch.tensor([2.0]), torch.tensor([2.0]), replay_weight=0.25)
    # expert x = -1, replay x = -1; linear 0.75 * 0.5 * 3 + 0.25 * (2 - 0.5 * 2).
    expected = math.log(0.75 * math.exp(-1) + 0.25 * math.exp(-1)) + 1.125 + 0.25
    assert objective.item() == pytest.approx(expected, rel=1e-6)


def test_telescoped_initial_term_matches_hand_computation():
    q_expert, q_next, q_init = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0]), torch.tensor([3.0, 5.0])
    objective, metrics = dice_objective(q_expert, q_next, q_init, gamma=0.5, q_initial_next=q_next)
    # x = [-1, -1.5]; E[Q(s, a) - gamma Q(s', a')] = ((3 - 0) + (5 - 0.5)) / 2 = 3.75.
    expected = math.log((math.exp(-1.0) + math.exp(-1.5)) / 2) + 3.75
    assert objective.item() == pytest.approx(expected, rel=1e-6)
    assert metrics["dice/initial_term"].item() == pytest.approx(3.75)


def test_telescoped_objective_is_zero_with_its_dual_at_rest_when_the_policy_is_the_expert():
    # The policy plays the expert's actions, so Q(s, pi(s)) = Q(s, a_E). With x = gamma Q' - Q
    # the same on every row, J = log E exp(x) - E[x] = 0 and dJ/dQ = 0 for every entry; the
    # reference's (1 - gamma) E[Q(s0, a0)] leaves a gradient at the same point.
    q_expert = torch.tensor([1.0, 2.0, 4.0], requires_grad=True)
    q_next = ((q_expert.detach() + 0.3) / GAMMA).requires_grad_(True)  # x = 0.3 on every row
    objective, _ = dice_objective(q_expert, q_next, q_expert, GAMMA, q_initial_next=q_next)
    assert objective.item() == pytest.approx(0.0, abs=1e-6)
    for grad in torch.autograd.grad(objective, [q_expert, q_next]):
        torch.testing.assert_close(grad, torch.zeros(3), atol=1e-6, rtol=0)
    reference, _ = dice_objective(q_expert, q_next, q_expert, GAMMA)
    (grad,) = torch.autograd.grad(reference, [q_expert])
    assert grad.abs().max().item() > 1e-3


def test_gradient_penalty_of_a_linear_function_is_its_norm_minus_one_squared():
    weights = torch.tensor([3.0, 4.0], requires_grad=True)
    penalty = gradient_penalty(lambda x: x @ weights, torch.randn(6, 2))
    assert penalty.item() == pytest.approx(16.0, rel=1e-5)  # (5 - 1)^2
    (grad,) = torch.autograd.grad(penalty, weights)
    torch.testing.assert_close(grad, 2 * 4.0 * weights.detach() / 5.0)


def test_one_graph_gives_both_players_the_gradients_of_separate_passes():
    torch.manual_seed(0)
    dual, policy = nn.Linear(3, 1), nn.Linear(2, 3)
    inputs = torch.randn(8, 2)

    def losses():
        q = dual(torch.tanh(policy(inputs))).squeeze(-1)
        objective = log_mean_exp(q) + 0.1 * q.mean()
        return objective, dual.weight.pow(2).sum(), policy.weight.abs().sum()

    objective, dual_pen, _ = losses()
    expected_dual = torch.autograd.grad(objective + dual_pen, list(dual.parameters()))
    objective, _, policy_pen = losses()
    expected_policy = torch.autograd.grad(-objective + policy_pen, list(policy.parameters()))
    sgd = [torch.optim.SGD(m.parameters(), lr=0.0) for m in (dual, policy)]
    minmax_step(*losses(), list(dual.parameters()), list(policy.parameters()), *sgd)
    for param, grad in zip([*dual.parameters(), *policy.parameters()],
                           [*expected_dual, *expected_policy]):
        torch.testing.assert_close(param.grad, grad)


class ActionLinearQ(nn.Module):
    """Q(s, a) = w * a_0 on the concatenated (s, a) input; ||grad Q|| = |w|."""

    def __init__(self, action_column: int, w: float) -> None:
        super().__init__()
        self.column, self.w = action_column, nn.Parameter(torch.tensor(w))

    def forward(self, pairs: torch.Tensor) -> torch.Tensor:
        return (self.w * pairs[:, self.column])[:, None]


def _hand_case(learner, q_module_name: str):
    """Expert actions all EXPERT_ACTION on the first coordinate; a (near) deterministic policy
    playing POLICY_ACTION; Q = w a_0 with w = -1, so the gradient penalty and the orthogonal
    regulariser are stationary. Then J = w (c - e): dJ/dw = c - e and dJ/dc = w."""
    table = learner.expert.table
    table.actions.zero_()
    table.actions[:, 0] = EXPERT_ACTION
    obs_dim = table.observations.shape[1]
    setattr(learner, q_module_name, ActionLinearQ(obs_dim, -1.0))
    actor = learner.actor
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor.mean.bias[0] = math.atanh(POLICY_ACTION)
        actor.log_std.bias.fill_(-5.0)  # std 0.007: nearly deterministic
    q_module = getattr(learner, q_module_name)
    return q_module, torch.optim.SGD(q_module.parameters(), lr=LR), torch.optim.SGD(actor.parameters(), lr=LR)


def _check_hand_case_step(q_module, actor, alternating: bool = False):
    # Dual descends: w <- w - lr (c - e). Policy ascends: b <- b + lr w (1 - c^2), with the
    # w the dual started from (simultaneous) or the w it just stepped to (alternating).
    w_after = -1.0 - LR * (POLICY_ACTION - EXPERT_ACTION)
    assert q_module.w.item() == pytest.approx(w_after, rel=2e-2)
    w_seen = w_after if alternating else -1.0
    expected_bias = math.atanh(POLICY_ACTION) + LR * w_seen * (1 - POLICY_ACTION ** 2)
    assert actor.mean.bias[0].item() == pytest.approx(expected_bias, rel=2e-2)
    assert actor.mean.bias[0].item() < math.atanh(POLICY_ACTION)  # towards the expert's action


@pytest.mark.parametrize("update_order", ["simultaneous", "alternating"])
@pytest.mark.parametrize("initial_states", ["states", "next_states", "starts", "telescoped"])
def test_valuedice_signs_on_a_case_solved_by_hand(initial_states, update_order):
    learner = build("valuedice", tiny_data(auxiliary=False), orthogonal_reg=0.0,
                    initial_states=initial_states, update_order=update_order)
    q_module, learner.q_optimizer, learner.actor_optimizer = _hand_case(learner, "q")
    run(learner, 1)
    _check_hand_case_step(q_module, learner.actor, alternating=update_order == "alternating")


def _representation(feature_dim: int = 8, obs_dim: int = 12) -> Representation:
    torch.manual_seed(0)
    nets = DynamicsRepresentation(obs_dim, 3, feature_dim, (16,))
    for p in nets.parameters():
        p.requires_grad_(False)
    return Representation(nets, Normalizer.identity(obs_dim), RepresentationConfig(feature_dim=feature_dim))


def _repr_learner(**overrides) -> ReprValueDICE:
    config = ReprValueDICEConfig(**{"actor_hidden": (16, 16), "f_hidden": (16, 16),
                                    "batch_size": 32, **overrides})
    return ReprValueDICE(config, tiny_data(auxiliary=False), _representation(), seed=0,
                         device=torch.device("cpu"))


def _dice_learner(name: str, **overrides):
    """A tiny ValueDICE or ReprValueDICE learner on expert data only."""
    if name == "reprdice":
        return _repr_learner(**overrides)
    return build("valuedice", tiny_data(auxiliary=False), **overrides)


@pytest.mark.parametrize("update_order", ["simultaneous", "alternating"])
@pytest.mark.parametrize("initial_states", ["states", "next_states", "starts", "telescoped"])
def test_reprvaluedice_signs_on_a_case_solved_by_hand(initial_states, update_order):
    # omega = 0 and a fixed theta: phi^T omega adds nothing, the log term does not depend on
    # actions and drops out of dJ/dw (the softmax weights sum to one), so the case is exact.
    learner = _repr_learner(orthogonal_reg=0.0, initial_states=initial_states,
                            update_order=update_order)
    q_module, _, learner.actor_optimizer = _hand_case(learner, "f")
    learner.dual_optimizer = torch.optim.SGD([*q_module.parameters()], lr=LR)
    run(learner, 1)
    _check_hand_case_step(q_module, learner.actor, alternating=update_order == "alternating")


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_starts_put_the_initial_term_on_the_demonstrations_first_states(name):
    learner = _dice_learner(name, initial_states="starts")
    setattr(learner, "q" if name == "valuedice" else "f", ActionLinearQ(0, 1.0))  # f = s_0
    batch = learner.next_batch()
    first_states = learner.expert.initial_observations
    if name == "valuedice":
        s0 = batch[2]
        q0 = s0[:, 0]
    else:  # omega starts at 0: Q(s0, a0) = f - log(mu(s0)^T theta + 1 - gamma)
        s0 = first_states[batch[2]]
        theta = nn.functional.softplus(learner.theta_raw.detach())
        mu0 = learner.features.mu(s0)
        q0 = s0[:, 0] - torch.log(mu0 @ theta + 1 - learner.config.gamma)
    # Every s0 is one of the first states (of several demonstrations), and all of them show.
    assert len(first_states) > 1 and len(s0) == learner.config.batch_size
    matches = (s0[:, None, :] == first_states[None]).all(-1)
    assert matches.sum(1).eq(1).all() and matches.any(0).all()
    metrics = learner.update(batch)
    expected = (1 - learner.config.gamma) * q0.mean()
    torch.testing.assert_close(metrics["dice/initial_term"], expected, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_telescoped_initial_term_is_read_over_the_batch_transitions(name):
    learner = _dice_learner(name, initial_states="telescoped")
    setattr(learner, "q" if name == "valuedice" else "f", ActionLinearQ(0, 1.0))  # f = s_0
    batch = learner.next_batch()
    expert = batch[0] if name == "valuedice" else batch[1]
    s, s_next, gamma = expert.observations, expert.next_observations, learner.config.gamma

    def q(states):
        if name == "valuedice":
            return states[:, 0]
        theta = nn.functional.softplus(learner.theta_raw.detach())  # omega starts at 0
        return states[:, 0] - torch.log(learner.features.mu(states) @ theta + 1 - gamma)

    metrics = learner.update(batch)
    expected = (q(s) - gamma * q(s_next)).mean()
    torch.testing.assert_close(metrics["dice/initial_term"], expected, rtol=1e-5, atol=1e-6)


def _dual_parameters(learner) -> list[torch.Tensor]:
    params = (list(learner.q.parameters()) if hasattr(learner, "q")
              else [learner.omega, learner.theta_raw, *learner.f.parameters()])
    return [p.detach().clone() for p in params]


def _dual_optimizer(learner) -> torch.optim.Optimizer:
    return learner.q_optimizer if hasattr(learner, "q") else learner.dual_optimizer


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_alternating_update_replays_the_actions_and_steps_the_policy_on_the_new_dual(name):
    with pytest.raises(ValueError, match="update_order: .* is not one of simultaneous, alternating"):
        _dice_learner(name, update_order="interleaved")
    learners = {order: _dice_learner(name, update_order=order)
                for order in ("simultaneous", "alternating")}
    # The dual's step is the same in both orders: same batch, same action noise.
    metrics = {order: learner.update(learner.next_batch()) for order, learner in learners.items()}
    for before, after in zip(*(_dual_parameters(learners[o]) for o in learners)):
        torch.testing.assert_close(before, after)
    prefix = "reprvaluedice" if name == "reprdice" else "valuedice"
    for key in ("dice/objective", f"{prefix}/gradient_penalty", f"{prefix}/dual_loss"):
        torch.testing.assert_close(metrics["simultaneous"][key], metrics["alternating"][key])
    # The policy's is not: it reads the updated dual...
    actors = [list(learners[o].actor.parameters()) for o in learners]
    assert not all(torch.equal(a, b) for a, b in zip(*actors))
    # ...and only that: with a dual that cannot move, the two orders are the same update,
    # so the policy pass replayed the dual pass's actions, and the noise stream goes on as
    # if it had drawn nothing.
    frozen = {order: _dice_learner(name, update_order=order) for order in learners}
    for learner in frozen.values():
        for group in _dual_optimizer(learner).param_groups:
            group["lr"] = 0.0
        run(learner, 3)
    for a, b in zip(*(f.actor.parameters() for f in frozen.values())):
        torch.testing.assert_close(a, b)
    assert torch.equal(*(f.noise.get_state() for f in frozen.values()))


@pytest.mark.parametrize("update_order", ["simultaneous", "alternating"])
@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_several_dual_steps_are_consecutive_dual_steps_on_consecutive_batches(name, update_order):
    with pytest.raises(ValueError, match="dual_steps: must be at least 1"):
        _dice_learner(name, dual_steps=0)
    # With a policy that cannot move, one update of 3 dual steps is 3 updates of one: the
    # same batches in the same order, the same noise, the same Adam steps of the dual.
    one, three = (_dice_learner(name, update_order=update_order, dual_steps=k) for k in (1, 3))
    for learner in (one, three):
        for group in learner.actor_optimizer.param_groups:
            group["lr"] = 0.0
    run(one, 3)
    run(three, 1)
    for a, b in zip(_dual_parameters(one), _dual_parameters(three)):
        torch.testing.assert_close(a, b)
    assert torch.equal(one.noise.get_state(), three.noise.get_state())
    # ...and the expert sampler has drawn 3 batches in both.
    for key, value in one.expert.state_dict().items():
        other = three.expert.state_dict()[key]
        assert torch.equal(value, other) if torch.is_tensor(value) else value == other, key


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_alternating_update_is_deterministic_and_resumes(name):
    first, second = (_dice_learner(name, update_order="alternating") for _ in range(2))
    assert run(first, 4) == run(second, 4)
    resumed = _dice_learner(name, update_order="alternating")
    # Through bytes, as a checkpoint goes: a state dict shares the optimisers' tensors.
    buffer = io.BytesIO()
    torch.save(first.state_dict(), buffer)
    buffer.seek(0)
    resumed.load_state_dict(torch.load(buffer, weights_only=False))
    assert run(resumed, 2) == run(first, 2)


def test_reprvaluedice_dual_descends_and_policy_ascends_its_objective():
    learner = _repr_learner(gradient_penalty=0.0, orthogonal_reg=0.0)
    batch = learner.next_batch()
    noise = learner.noise.get_state()  # every evaluation and update samples the same actions

    def objective() -> float:
        learner.noise.set_state(noise)
        index, expert, _ = batch
        n, t = len(index), learner.tables
        states = torch.cat([expert.next_observations, expert.observations])
        actions, _ = learner.actor.sample(states, generator=learner.noise)
        pairs = torch.cat([states, actions], -1)
        phi = learner.representation.nets.phi_net(pairs)
        f = learner.f(torch.cat([torch.cat([expert.observations, expert.actions], -1),
                                 pairs])).squeeze(-1)
        omega, theta_raw = learner.omega, learner.theta_raw
        q_e = repr_q(f[:n], t.phi[index] @ omega, log_argument(t.mu[index], theta_raw, GAMMA))
        q_n = repr_q(f[n:2 * n], phi[:n] @ omega, log_argument(t.mu_next[index], theta_raw, GAMMA))
        q_0 = repr_q(f[2 * n:], phi[n:] @ omega, log_argument(t.mu[index], theta_raw, GAMMA))
        learner.noise.set_state(noise)
        return dice_objective(q_e, q_n, q_0, GAMMA)[0].item()

    def step(dual_lr: float, actor_lr: float) -> None:
        learner.dual_optimizer.param_groups[0]["lr"] = dual_lr
        learner.actor_optimizer.param_groups[0]["lr"] = actor_lr
        learner.update(batch)

    before = objective()
    step(dual_lr=1e-3, actor_lr=0.0)
    after_dual = objective()
    assert after_dual < before  # the dual alone moved: J went down
    step(dual_lr=0.0, actor_lr=1e-3)
    assert objective() > after_dual  # the policy alone moved: J went up


def test_log_argument_stays_positive_under_adversarial_parameters():
    learner = _repr_learner()
    run(learner, 1)
    mu = learner.tables.mu
    floor = 1.0 - GAMMA
    with torch.no_grad():
        for theta in (-1e4, 0.0, 1e4):
            learner.theta_raw.fill_(theta)
            arg = log_argument(mu, learner.theta_raw, GAMMA)
            assert torch.all(arg >= floor) and torch.all(torch.isfinite(arg))
        learner.theta_raw.copy_(torch.randn_like(learner.theta_raw) * 1e3)
        learner.omega.copy_(torch.randn_like(learner.omega) * 1e3)
        assert torch.all(log_argument(mu, learner.theta_raw, GAMMA) >= floor)
        # A representation whose mu is zero everywhere still leaves 1 - gamma.
        zero_mu = torch.zeros_like(mu)
        torch.testing.assert_close(log_argument(zero_mu, learner.theta_raw, GAMMA),
                                   torch.full((len(mu),), floor))
    metrics = run(learner, 2)[-1]
    assert all(np.isfinite(v) for v in metrics.values())
    assert metrics["reprvaluedice/log_argument_min"] >= floor


def test_written_out_relu_gradient_penalty_equals_double_backward():
    torch.manual_seed(0)
    from reprdice.nets import mlp
    net = mlp(5, (16, 16), 1)
    points = torch.randn(32, 5)
    fast = gradient_penalty(net, points)
    reference = gradient_penalty(lambda x: net(x), points)  # not a Sequential: double backward
    torch.testing.assert_close(fast, reference)
    params = list(net.parameters())
    fast_grads = torch.autograd.grad(fast, params, allow_unused=True)
    reference_grads = torch.autograd.grad(gradient_penalty(lambda x: net(x), points), params,
                                          allow_unused=True)
    for param, a, b in zip(params, fast_grads, reference_grads):
        # Biases only move the ReLU masks: no gradient (None) or an exact zero.
        zero = torch.zeros_like(param)
        torch.testing.assert_close(zero if a is None else a, zero if b is None else b)
    squared = gradient_penalty(net, points, target_norm=None)
    torch.testing.assert_close(squared, gradient_penalty(lambda x: net(x), points, None))


def test_feature_table_projection_is_the_same_gathered_or_whole():
    learner = _repr_learner()
    run(learner, 1)
    tables, index = learner.tables, torch.tensor([0, 5, 5, 17])
    omega, theta = torch.randn_like(learner.omega), torch.rand_like(learner.omega)
    whole = tables.project(index, omega, theta)
    tables.gather_above = 0
    for a, b in zip(tables.project(index, omega, theta), whole):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(whole[1], tables.mu[index] @ theta)


@pytest.mark.parametrize("positive", [True, False])
def test_written_out_feature_gradient_equals_autograd(positive):
    # grad_x h(z(x))^T w for the feature heads (softplus, or the signed phi's identity),
    # and its derivative in w.
    torch.manual_seed(0)
    from reprdice.algos.dice import relu_mlp_input_gradient
    from reprdice.nets import FeatureHead
    features = FeatureHead(5, (16, 16), 32, positive=positive)
    points = torch.randn(7, 5, requires_grad=True)
    weights = torch.randn(32, requires_grad=True)
    (reference,) = torch.autograd.grad((features.unscaled(points) @ weights).sum(), points,
                                       create_graph=True)
    fast = relu_mlp_input_gradient(features.body, points.detach(),
                                   lambda z: features.head_gradient(z, weights))
    torch.testing.assert_close(features.projected(points, weights),
                               features.unscaled(points) @ weights)
    torch.testing.assert_close(fast, reference)
    (grad_fast,) = torch.autograd.grad(fast.norm(dim=-1).sum(), weights)
    (grad_reference,) = torch.autograd.grad(reference.norm(dim=-1).sum(), weights)
    torch.testing.assert_close(grad_fast, grad_reference)


def test_softplus_projection_matches_the_plain_expression():
    # Its hand-written backward against autograd's, in float64 (finite differences) and on
    # the features' own float32 pass (what ReprValueDICE replaced).
    from reprdice.nets import FeatureHead, softplus_projection
    torch.manual_seed(0)
    pre = (torch.randn(6, 9, dtype=torch.float64) * 4).requires_grad_()
    weights = torch.randn(9, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(softplus_projection, (pre, weights))
    features = FeatureHead(5, (16, 16), 32)
    points = torch.randn(7, 5, requires_grad=True)
    omega = torch.randn(32, requires_grad=True)
    fast = features.projected(points, omega)
    plain = features.unscaled(points) @ omega
    torch.testing.assert_close(fast, plain)
    for a, b in zip(torch.autograd.grad(fast.pow(2).sum(), (points, omega)),
                    torch.autograd.grad(plain.pow(2).sum(), (points, omega))):
        torch.testing.assert_close(a, b)


def test_feature_penalty_grows_with_omega_and_vanishes_with_it():
    # With omega = 0 the penalised function is f_xi alone, so both settings agree; once
    # omega is large, phi^T omega dominates the penalised gradient.
    plain = _repr_learner(penalize_features=False)
    penalised = _repr_learner(penalize_features=True)
    first_plain, first_penalised = run(plain, 1)[-1], run(penalised, 1)[-1]
    assert first_plain["reprvaluedice/gradient_penalty"] == pytest.approx(
        first_penalised["reprvaluedice/gradient_penalty"], rel=1e-5)
    omega = penalised.omega
    with torch.no_grad():
        omega.normal_(0.0, 50.0)
        plain.omega.copy_(omega)
    later_plain, later_penalised = run(plain, 1)[-1], run(penalised, 1)[-1]
    assert later_penalised["reprvaluedice/gradient_penalty"] > \
        later_plain["reprvaluedice/gradient_penalty"] + 1e-3


def test_reprvaluedice_without_a_free_part_keeps_q_in_the_representation_span():
    with pytest.raises(ValueError, match="penalize_features must be True"):
        _repr_learner(f_hidden=(), penalize_features=False)
    learner = _repr_learner(f_hidden=())
    assert learner.f is None
    assert learner.dual_parameters() == [learner.omega, learner.theta_raw]
    # omega starts at 0, so phi^T omega is flat in (s, a): the unit-slope penalty is exactly
    # (0 - 1)^2 at the first step, whatever the interpolates.
    first = run(learner, 1)[0]
    assert first["reprvaluedice/gradient_penalty"] == pytest.approx(1.0)
    later = run(learner, 20)
    assert all(np.isfinite(v) for m in later for v in m.values())
    assert learner.omega.detach().norm() > 0  # the dual moved through omega alone
    # Q is phi^T omega - log(mu^T theta + 1 - gamma) and nothing else, anywhere.
    torch.manual_seed(1)
    states = torch.randn(9, learner.expert.table.observations.shape[1])
    actions = torch.rand(9, 3) * 2 - 1
    with torch.no_grad():
        q = learner.q_values(states, actions)
        span = learner.feature_values(states, actions) - torch.log(
            log_argument(learner.features.mu(states), learner.theta_raw, GAMMA))
    torch.testing.assert_close(q, span)
    # A checkpoint without f_xi restores the same learner.
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    resumed = _repr_learner(f_hidden=())
    resumed.load_state_dict(torch.load(buffer, weights_only=False))
    with torch.no_grad():
        torch.testing.assert_close(resumed.q_values(states, actions), q)
    assert run(resumed, 2) == run(learner, 2)


def test_rebased_representation_computes_the_same_features_of_the_raw_state():
    # phi, mu re-based to another normaliser take states normalised by it and give what the
    # original gives on states normalised by its own (absorbing coordinate: mean 0, std 1).
    generator = np.random.default_rng(0)
    representation = _representation()
    own = Normalizer(np.append(generator.normal(size=11), 0.0).astype(np.float32),
                     np.append(generator.uniform(0.5, 2.0, 11), 1.0).astype(np.float32))
    other = Normalizer(np.append(generator.normal(size=11), 0.0).astype(np.float32),
                       np.append(generator.uniform(0.1, 3.0, 11), 1.0).astype(np.float32))
    representation.normalizer = own
    rebased = representation.rebased(other)
    raw = np.concatenate([generator.normal(size=(9, 11)) * 3, generator.integers(0, 2, (9, 1))],
                         1).astype(np.float32)
    actions = torch.as_tensor(generator.uniform(-1, 1, (9, 3)), dtype=torch.float32)
    torch.testing.assert_close(rebased.phi(torch.as_tensor(other(raw)), actions),
                               representation.nets.phi(torch.as_tensor(own(raw)), actions))
    torch.testing.assert_close(rebased.mu(torch.as_tensor(other(raw))),
                               representation.nets.mu(torch.as_tensor(own(raw))))
    # The original is untouched, and a normaliser of the wrong size is refused.
    assert not torch.equal(rebased.phi_net.body[0].weight, representation.nets.phi_net.body[0].weight)
    with pytest.raises(ValueError, match="coordinate"):
        representation.rebased(Normalizer.identity(5))


def test_expert_normalizer_gives_the_imitation_networks_expert_statistics_and_same_features():
    representation = _representation()
    data = tiny_data(auxiliary=False)
    observations = data.expert.transitions(absorbing=True).observations
    shifted = observations.copy()
    shifted[:, :-1] = shifted[:, :-1] * 2.0 + 1.0  # not the absorbing indicator
    representation.normalizer = Normalizer.fit(shifted, absorbing=True)
    learners = {}
    for choice in ("representation", "expert"):
        config = ReprValueDICEConfig(actor_hidden=(16, 16), f_hidden=(16, 16), batch_size=32,
                                     normalizer=choice)
        learners[choice] = ReprValueDICE(config, data, representation, seed=0,
                                         device=torch.device("cpu"))
    expert = Normalizer.fit(observations, absorbing=True)
    np.testing.assert_allclose(learners["expert"].normalizer.std, expert.std)
    np.testing.assert_allclose(learners["representation"].normalizer.std, representation.normalizer.std)
    for name in ("phi", "mu_both"):
        torch.testing.assert_close(getattr(learners["expert"].tables, name),
                                   getattr(learners["representation"].tables, name),
                                   rtol=1e-4, atol=1e-5)
    metrics = run(learners["expert"], 3)[-1]
    assert all(math.isfinite(float(v)) for v in metrics.values())
    with pytest.raises(ValueError, match="normalizer"):
        ReprValueDICEConfig(normalizer="dataset")


def test_gradient_penalty_towards_other_norms_matches_hand_computation():
    weights = torch.tensor([3.0, 4.0], requires_grad=True)
    points = torch.randn(6, 2)
    zero_centred = gradient_penalty(lambda x: x @ weights, points, target_norm=0.0)
    assert zero_centred.item() == pytest.approx(25.0, rel=1e-5)  # ||(3, 4)||^2
    (grad,) = torch.autograd.grad(zero_centred, weights)
    torch.testing.assert_close(grad, 2 * weights.detach())
    half = gradient_penalty(lambda x: x @ weights, points, target_norm=0.5)
    assert half.item() == pytest.approx(4.5 ** 2, rel=1e-5)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_dice_learners_pass_their_penalty_target(name, monkeypatch):
    from reprdice.algos import dice, repr_valuedice

    module = repr_valuedice if name == "reprdice" else dice
    original, seen = dice.gradient_norm_penalty, []

    def spy(gradient, target_norm=1.0):
        value = original(gradient, target_norm)
        seen.append((target_norm, gradient.detach().pow(2).sum(-1).mean().item(), value.item()))
        return value
    monkeypatch.setattr(module, "gradient_norm_penalty", spy)

    with pytest.raises(ValueError, match="gradient_penalty_target: must be at least 0"):
        _dice_learner(name, gradient_penalty_target=-1.0)
    for target in (1.0, 0.0):
        learner = _dice_learner(name, gradient_penalty_target=target)
        metrics = learner.update(learner.next_batch())
        used, squared_norm, value = seen[-1]
        assert used == target
        assert metrics[f"{'reprvaluedice' if name == 'reprdice' else 'valuedice'}/gradient_penalty"
                       ].item() == pytest.approx(value)
        if target == 0.0:  # zero-centred: the mean squared input-gradient norm
            assert value == pytest.approx(squared_norm, rel=1e-5)
        else:
            assert value != pytest.approx(squared_norm, rel=1e-3)


def test_decayed_actor_lr_follows_a_half_cosine_to_zero():
    from reprdice.algos.minmax import decayed_lr

    assert decayed_lr(1e-4, 0, 0) == decayed_lr(1e-4, 10**6, 0) == 1e-4  # 0: constant
    assert decayed_lr(1e-4, 0, 100) == pytest.approx(1e-4)
    assert decayed_lr(1e-4, 50, 100) == pytest.approx(0.5e-4)  # cos(pi/2) = 0
    assert decayed_lr(1e-4, 25, 100) == pytest.approx(1e-4 * (1 + math.sqrt(0.5)) / 2)
    assert decayed_lr(1e-4, 100, 100) == decayed_lr(1e-4, 150, 100) == pytest.approx(0.0)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_decayed_actor_lr_reaches_zero_and_survives_a_checkpoint(name):
    with pytest.raises(ValueError, match="actor_lr_decay_steps: must be at least 0"):
        _dice_learner(name, actor_lr_decay_steps=-1)
    learner = _dice_learner(name, actor_lr=1e-3, actor_lr_decay_steps=4)
    lrs = []
    for _ in range(6):
        learner.update(learner.next_batch())
        lrs.append(learner.actor_optimizer.param_groups[0]["lr"])
    assert lrs == pytest.approx([1e-3, 1e-3 * (1 + math.sqrt(0.5)) / 2, 0.5e-3,
                                 1e-3 * (1 - math.sqrt(0.5)) / 2, 0.0, 0.0])
    frozen = [p.detach().clone() for p in learner.actor.parameters()]
    learner.update(learner.next_batch())  # at lr 0 the actor no longer moves
    assert all(torch.equal(a, b) for a, b in zip(frozen, learner.actor.parameters()))
    # A resumed learner continues the schedule where it stopped, not from its start.
    resumed = _dice_learner(name, actor_lr=1e-3, actor_lr_decay_steps=10)
    state = _dice_learner(name, actor_lr=1e-3, actor_lr_decay_steps=10)
    for _ in range(5):
        state.update(state.next_batch())
    resumed.load_state_dict(state.state_dict())
    resumed.update(resumed.next_batch())
    assert resumed.actor_optimizer.param_groups[0]["lr"] == pytest.approx(0.5e-3)
    # The default keeps the reference's constant step.
    constant = _dice_learner(name)
    for _ in range(3):
        constant.update(constant.next_batch())
    assert constant.actor_optimizer.param_groups[0]["lr"] == 1e-5


def test_average_into_follows_the_warm_up_then_the_decay():
    from reprdice.algos.minmax import average_into

    average, current = nn.Linear(1, 1, bias=False), nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        average.weight.fill_(0.0)
        current.weight.fill_(1.0)
    average_into(average, current, decay=0.99, updates=0)  # d = min(0.99, 1/10)
    assert average.weight.item() == pytest.approx(0.9)
    average_into(average, current, decay=0.5, updates=100)  # d = min(0.5, 101/110)
    assert average.weight.item() == pytest.approx(0.95)
    with torch.no_grad():
        current.weight.fill_(3.0)
    average_into(average, current, decay=0.9, updates=10**6)  # d = 0.9
    assert average.weight.item() == pytest.approx(0.9 * 0.95 + 0.1 * 3.0)


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_averaged_actor_leaves_training_alone_acts_and_survives_a_checkpoint(name):
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="actor_average: must be (at least 0|less than 1)"):
            _dice_learner(name, actor_average=bad)
    plain, averaged = _dice_learner(name), _dice_learner(name, actor_average=0.9)
    assert plain.averaged_actor is None and plain.acting_actor() is plain.actor
    # Averaging changes nothing in training: the same metrics and last iterates.
    expected = [p.detach().clone() for p in averaged.actor.parameters()]
    for step in range(4):
        assert run(plain, 1) == run(averaged, 1)
        # ...and the average is the hand-rolled one of the iterates.
        d = min(0.9, (1 + step) / (10 + step))
        expected = [d * e + (1 - d) * p.detach() for e, p in zip(expected, averaged.actor.parameters())]
    for a, b in zip(plain.actor.parameters(), averaged.actor.parameters()):
        torch.testing.assert_close(a, b)
    for e, p in zip(expected, averaged.averaged_actor.parameters()):
        torch.testing.assert_close(e, p)
    assert not any(p.requires_grad for p in averaged.averaged_actor.parameters())
    # The policy acts with the average, not the last iterate.
    observations = np.zeros((3, averaged.policy().obs_dim), np.float32)
    observations[:, 0] = (1.0, -1.0, 0.5)
    with torch.no_grad():
        inputs = torch.as_tensor(averaged.normalizer(np.concatenate(
            [observations, np.zeros((3, 1), np.float32)], axis=1)))
        want = averaged.averaged_actor.deterministic(inputs).numpy()
        last = averaged.actor.deterministic(inputs).numpy()
    np.testing.assert_allclose(averaged.policy().act(observations), want, rtol=1e-6)
    assert not np.allclose(want, last)
    # A checkpoint carries the average: a resumed run goes on as the uninterrupted one.
    buffer = io.BytesIO()
    torch.save(averaged.state_dict(), buffer)
    buffer.seek(0)
    resumed = _dice_learner(name, actor_average=0.9)
    resumed.load_state_dict(torch.load(buffer, weights_only=False))
    assert run(resumed, 2) == run(averaged, 2)
    for a, b in zip(resumed.averaged_actor.parameters(), averaged.averaged_actor.parameters()):
        torch.testing.assert_close(a, b)


def test_action_anchor_is_the_mean_squared_error_over_real_rows():
    actor = TanhGaussianActor(2, 2, (4,))
    with torch.no_grad():  # tanh(mean) = (0.5, -0.25) everywhere
        actor.mean.weight.zero_()
        actor.mean.bias.copy_(torch.atanh(torch.tensor([0.5, -0.25])))
    # Last coordinate: the absorbing indicator; the third row is absorbing and left out.
    observations = torch.tensor([[0.3, 0.0], [-1.0, 0.0], [2.0, 1.0]])
    actions = torch.tensor([[0.5, 0.75], [0.0, -0.25], [-1.0, 1.0]])
    # Row errors: (0, -1) -> 0.5; (0.5, 0) -> 0.125; mean 0.3125.
    with torch.no_grad():
        assert float(action_anchor(actor, observations, actions)) == pytest.approx(0.3125)
        assert float(action_anchor(actor, observations[2:], actions[2:])) == 0.0


@pytest.mark.parametrize("name", ["valuedice", "reprdice"])
def test_bc_anchor_joins_the_actor_loss_only_and_pulls_the_actor_to_the_expert(name):
    with pytest.raises(ValueError, match="bc_weight: must be at least 0"):
        _dice_learner(name, bc_weight=-1.0)
    key = f"{'reprvaluedice' if name == 'reprdice' else 'valuedice'}/action_anchor"
    plain, anchored = _dice_learner(name), _dice_learner(name, bc_weight=100.0)
    assert key not in run(plain, 1)[0]
    # The anchor's value on the batch is the one action_anchor gives for it.
    batch = anchored.next_batch()
    expert = batch[1] if name == "reprdice" else batch[0]
    want = float(action_anchor(anchored.actor, expert.observations, expert.actions).detach())
    _, _, policy_penalty, metrics = anchored._losses(batch, True, True)
    assert float(metrics[key]) == pytest.approx(want, rel=1e-6)
    orthogonal_key = key.replace("action_anchor", "orthogonal_reg")
    assert float(policy_penalty) == pytest.approx(
        anchored.config.orthogonal_reg * float(metrics[orthogonal_key]) + 100.0 * want, rel=1e-5)
    # It changes the actor's step, not the dual's: the first step's dual metrics match.
    first_plain, first_anchored = run(_dice_learner(name), 1)[0], run(_dice_learner(name, bc_weight=100.0), 1)[0]
    assert first_plain[key.replace("action_anchor", "dual_loss")] == pytest.approx(
        first_anchored[key.replace("action_anchor", "dual_loss")])
    # A dominant anchor drives the deterministic action's error down (a BC-sized step).
    history = run(_dice_learner(name, bc_weight=100.0, actor_lr=1e-3), 300)
    early = np.mean([m[key] for m in history[:20]])
    late = np.mean([m[key] for m in history[-20:]])
    assert late < 0.5 * early


def test_penalty_points_lie_on_the_segments_of_their_scheme():
    # Expert pairs on the line y = 0, policy pairs on y = 1, x distinct per row.
    n = 64
    data = torch.stack([torch.arange(n, dtype=torch.float32), torch.zeros(n)], -1)
    policy = torch.stack([torch.arange(n, dtype=torch.float32) + 0.5, torch.ones(n)], -1)
    generator = torch.Generator().manual_seed(0)
    reference = penalty_points(data, policy, "reference", generator)
    assert reference.shape == (2 * n, 2)
    # Expert with expert, policy with policy: never between the two kinds.
    assert torch.all(reference[:n, 1] == 0) and torch.all(reference[n:, 1] == 1)
    # Interpolates of two different rows: some points fall strictly between integers.
    assert (reference[:n, 0] - reference[:n, 0].round()).abs().max() > 0.1
    between = penalty_points(data, policy, "expert_policy", generator)
    assert between.shape == (n, 2)
    u = 1.0 - between[:, 1]  # the weight of the expert pair of each row
    assert torch.all((u >= 0) & (u <= 1)) and u.std() > 0.1
    torch.testing.assert_close(between[:, 0], u * data[:, 0] + (1 - u) * policy[:, 0])
    # Replay rows on y = -1 (pairs) and y = 2 (their policy pairs), each row's x its own.
    replay = data - torch.tensor([0.0, 1.0])
    replay_policy = policy + torch.tensor([0.0, 1.0])
    with_replay = penalty_points(data, policy, "reference", generator, replay, replay_policy)
    torch.testing.assert_close(with_replay[:n, 0], data[:, 0])  # row i with replay row i
    assert torch.all((with_replay[:n, 1] >= -1) & (with_replay[:n, 1] <= 0))
    assert torch.all((with_replay[n:, 1] >= 1) & (with_replay[n:, 1] <= 2))
    with pytest.raises(ValueError, match="penalty_points"):
        penalty_points(data, policy, "elsewhere", generator)


@pytest.mark.parametrize("scheme", ["reference", "expert_policy"])
def test_both_dice_learners_take_the_penalty_where_their_config_says(scheme, monkeypatch):
    from reprdice.algos import repr_valuedice, valuedice

    seen = []
    for name, module in (("valuedice", valuedice), ("reprdice", repr_valuedice)):
        original = module.penalty_points

        def spy(data, policy, given, generator, *replay, _original=original, _name=name):
            points = _original(data, policy, given, generator, *replay)
            seen.append((_name, given, data.shape, policy.shape, points.shape))
            return points
        monkeypatch.setattr(module, "penalty_points", spy)
        learner = _dice_learner(name, penalty_points=scheme)
        learner.update(learner.next_batch())
    assert [s[:2] for s in seen] == [("valuedice", scheme), ("reprdice", scheme)]
    # The same kinds of pairs, the same number of points for both learners.
    assert seen[0][2:] == seen[1][2:]


def test_f_on_the_state_alone_leaves_the_action_preference_to_phi_omega():
    learner = _repr_learner(f_input="state")
    assert learner.f[0].in_features == learner.obs_dim
    s = learner.expert.table.observations[:8]
    act_dim = learner.expert.table.actions.shape[1]
    a1, a2 = torch.full((8, act_dim), -0.5), torch.full((8, act_dim), 0.7)
    with torch.no_grad():
        assert torch.equal(learner.q_values(s, a1), learner.q_values(s, a2))  # omega = 0
        learner.omega.fill_(1.0)
        assert not torch.allclose(learner.q_values(s, a1), learner.q_values(s, a2))
    # The penalty's gradient has no action part from f_xi, and the update runs.
    points = torch.cat([s, a1], -1)
    gradient = learner._f_input_gradient(points)
    assert gradient.shape == points.shape
    assert torch.all(gradient[:, learner.obs_dim:] == 0)
    assert gradient[:, :learner.obs_dim].abs().sum() > 0
    metrics = learner.update(learner.next_batch())
    assert torch.isfinite(metrics["reprvaluedice/dual_loss"])


def test_reprvaluedice_on_a_signed_phi_penalises_the_features_like_autograd():
    torch.manual_seed(0)
    nets = DynamicsRepresentation(12, 3, 8, (16,), signed_phi=True)
    for p in nets.parameters():
        p.requires_grad_(False)
    representation = Representation(nets, Normalizer.identity(12), RepresentationConfig(
        feature_dim=8, signed_phi=True))
    config = ReprValueDICEConfig(actor_hidden=(16, 16), f_hidden=(16, 16), batch_size=32)
    learner = ReprValueDICE(config, tiny_data(auxiliary=False), representation, seed=0,
                            device=torch.device("cpu"))
    with torch.no_grad():
        learner.omega.copy_(torch.randn(8))
    points = torch.randn(5, 15, requires_grad=True)
    (reference,) = torch.autograd.grad(learner.feature_values(points[:, :12], points[:, 12:]).sum(),
                                       points)
    from reprdice.algos.dice import relu_mlp_input_gradient
    phi_head = learner.features.phi_net
    fast = relu_mlp_input_gradient(phi_head.body, points.detach(),
                                   lambda z: phi_head.head_gradient(z, learner.omega * phi_head.scale))
    torch.testing.assert_close(fast, reference)
    for _ in range(2):
        metrics = learner.update(learner.next_batch())
    assert torch.isfinite(metrics["reprvaluedice/dual_loss"])
