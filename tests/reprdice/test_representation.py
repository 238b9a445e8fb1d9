"""Representation pre-training: the loss against hand-computed values, positivity of the
features, that a short pre-training learns a linear-Gaussian system's dynamics, and the
artifact round trip."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import torch

from algo_support import linear_system_episodes, tiny_data
from reprdice.algos.base import ImitationData
from reprdice.algos.representation import RepresentationConfig, make_learner, representation_loss
from reprdice.algos.representation_artifact import META_FILE, WEIGHTS_FILE, Representation
from reprdice.evaluation.ranking import (ACTION_NOISE_LEVELS, ACTION_RANKINGS, RANDOM_ACTIONS,
                                         action_ranking_accuracy, ranking_actions,
                                         ranking_diagnostics, swap_accuracy)
from reprdice.nets import DynamicsRepresentation, FeatureHead
from reprdice.training.pretraining import CHECKPOINT_FILE, interrupted_step, pretrain
from reprdice.training.sinks import JsonlSink, MemorySink


def test_loss_with_separate_negatives_matches_hand_computation():
    phi = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    mu_next = torch.tensor([[2.0, 0.0], [0.0, 1.0]])
    mu_negative = torch.tensor([[1.0, 1.0], [3.0, 1.0]])
    # positives 2, 1; Gram [[1, 3], [1, 1]]; row means 2, 1.
    expected = -2 * 1.5 + (1 + 9 + 1 + 1) / 4 + 0.5 * (math.log(2) ** 2 + 0.0) / 2
    loss, metrics = representation_loss(phi, mu_next, mu_negative, log_reg=0.5)
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    assert metrics["repr/positive"].item() == pytest.approx(1.5)


def test_loss_with_in_batch_negatives_leaves_out_the_positive_pairs():
    phi = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    mu_next = torch.tensor([[1.0, 2.0], [3.0, 1.0], [1.0, 1.0]])
    # Gram rows [1, 3, 1], [2, 1, 1], [3, 4, 2]; diagonal 1, 1, 2.
    log_term = (math.log(2.0) ** 2 + math.log(1.5) ** 2 + math.log(3.5) ** 2) / 3
    expected = -2 * 4 / 3 + (9 + 1 + 4 + 1 + 9 + 16) / 6 + 2.0 * log_term
    loss, _ = representation_loss(phi, mu_next, None, log_reg=2.0)
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_log_term_is_floored_not_infinite_when_features_vanish():
    zeros = torch.zeros(3, 4)
    loss, metrics = representation_loss(zeros, zeros, zeros, log_reg=1.0, log_floor=1e-6)
    assert loss.item() == pytest.approx(math.log(1e-6) ** 2)
    assert math.isfinite(metrics["repr/log_term"].item())


def test_features_are_non_negative_under_adversarial_weights():
    torch.manual_seed(0)
    heads = FeatureHead(5, (16,), 8)
    with torch.no_grad():
        for p in heads.parameters():
            p.mul_(1e3).sub_(1e3)  # huge, mostly negative pre-activations
    features = heads(torch.randn(64, 5) * 100)
    assert torch.all(features >= 0) and torch.all(torch.isfinite(features))


def test_short_pretraining_ranks_true_next_states_of_a_linear_gaussian_system():
    dataset = linear_system_episodes(4, 200, seed=0, obs_dim=2, act_dim=1, noise=0.1,
                                     terminate_first=False, expert=False)
    data = ImitationData("linear", dataset)
    config = RepresentationConfig(feature_dim=32, hidden=(64, 64), lr=2e-3, batch_size=128,
                                  steps=600, holdout_fraction=0.1)
    sink = MemorySink()
    untrained = make_learner(data, config, seed=0, device="cpu").diagnostics()
    representation = pretrain(data, config, seed=0, sink=sink, log_every=100, eval_every=300)
    accuracy = representation.diagnostics["repr/ranking_accuracy"]
    assert accuracy > 0.85 > untrained["repr/ranking_accuracy"].item() + 0.1
    evaluations = [r for r in sink.records if "repr/ranking_accuracy" in r]
    assert [r["step"] for r in evaluations] == [300, 600]
    losses = [r["repr/loss"] for r in sink.records if "repr/loss" in r]
    assert losses[-1] < losses[0]
    # The actions there are drawn independently of the state, so s' depends on them, and
    # phi learns to tell the taken action from random ones.
    assert representation.diagnostics["repr/action_ranking_accuracy"] > 0.75
    assert untrained["repr/action_ranking_accuracy"].item() < 0.65
    # Nearby actions (noise of 5 % of the box) are harder to tell apart than random ones,
    # through the transition noise and in 600 updates, but still above chance (0.57 here).
    local = representation.diagnostics["repr/local_action_ranking_accuracy"]
    assert 0.53 < local < representation.diagnostics["repr/action_ranking_accuracy"]


def test_action_ranking_accuracy_is_one_half_when_phi_ignores_the_action():
    torch.manual_seed(0)
    nets = DynamicsRepresentation(3, 2, 8, (16,))
    observations, next_observations = torch.randn(50, 3), torch.randn(50, 3)
    actions, random_actions = torch.rand(50, 2) * 2 - 1, torch.rand(6, 2) * 2 - 1
    with torch.no_grad():
        nets.phi_net.body[0].weight[:, 3:] = 0.0  # phi's first layer drops the action inputs
    accuracy = action_ranking_accuracy(nets, observations, actions, next_observations,
                                       random_actions)
    assert accuracy.item() == 0.5  # every comparison a tie
    # Each row against actions of its own, (R, N, act_dim): ties again.
    assert action_ranking_accuracy(nets, observations, actions, next_observations,
                                   torch.rand(4, 50, 2)).item() == 0.5
    # With the action put back, each row's own action ranked against itself ties as well,
    # and against the actions of ranking_actions the two accuracies are read.
    nets = DynamicsRepresentation(3, 2, 8, (16,))
    assert action_ranking_accuracy(nets, observations, actions, next_observations,
                                   actions[None]).item() == 0.5
    uniform, *local = ranking_actions(actions.numpy(), np.random.default_rng(0))
    assert uniform.shape == (RANDOM_ACTIONS, 2) and len(local) == len(ACTION_NOISE_LEVELS)
    low, high = actions.numpy().min(0), actions.numpy().max(0)
    assert np.all((uniform >= low) & (uniform <= high))
    for level, draws in zip(ACTION_NOISE_LEVELS[:2], local):
        assert draws.shape == (RANDOM_ACTIONS, 50, 2)
        assert np.all((draws >= low) & (draws <= high))
        # The local draws sit near their rows: noise std ``level`` of the box's width
        # (clipping to the box shrinks the larger levels' spread, so only the small ones).
        spread = (draws - actions.numpy()).std((0, 1)) / (high - low)
        assert np.all(np.abs(spread - level) < 0.3 * level)


def test_zero_steps_writes_the_untrained_representation_with_its_diagnostics(tmp_path):
    # The control of the "does pre-training matter" ablation: phi, mu at their
    # initialisation, saved like any artifact, whose diagnostics say it ranks at chance.
    dataset = linear_system_episodes(4, 200, seed=0, obs_dim=2, act_dim=1, noise=0.1,
                                     terminate_first=False, expert=False)
    data = ImitationData("linear", dataset)
    config = RepresentationConfig(feature_dim=32, hidden=(64, 64), batch_size=128, steps=0,
                                  holdout_fraction=0.1)
    sink = MemorySink()
    pretrain(data, config, seed=0, sink=sink, out=tmp_path)
    untrained = make_learner(data, config, seed=0, device="cpu")
    loaded = Representation.load(tmp_path)
    assert loaded.diagnostics == pytest.approx(
        {k: float(v) for k, v in untrained.diagnostics().items()})
    assert abs(loaded.diagnostics["repr/ranking_accuracy"] - 0.5) < 0.15
    assert [r["step"] for r in sink.records] == [0]
    assert loaded.provenance["steps"] == 0
    for name, value in untrained.nets.state_dict().items():
        torch.testing.assert_close(loaded.nets.state_dict()[name], value)
    with pytest.raises(ValueError, match="steps: must be at least 0"):
        RepresentationConfig(steps=-1)


def test_bfloat16_pretraining_also_learns_the_linear_gaussian_dynamics():
    dataset = linear_system_episodes(4, 200, seed=0, obs_dim=2, act_dim=1, noise=0.1,
                                     terminate_first=False, expert=False)
    config = RepresentationConfig(feature_dim=32, hidden=(64, 64), lr=2e-3, batch_size=128,
                                  steps=600, holdout_fraction=0.1, precision="bfloat16")
    representation = pretrain(ImitationData("linear", dataset), config, seed=0)
    assert representation.diagnostics["repr/ranking_accuracy"] > 0.85


def test_expert_negatives_use_a_separate_batch_once_auxiliary_data_is_there():
    config = RepresentationConfig(feature_dim=8, hidden=(16,), batch_size=16)
    assert make_learner(tiny_data(auxiliary=False), config, 0, "cpu").reuse_next_states
    with pytest.warns(UserWarning, match="negatives='all'"):
        with_aux = make_learner(tiny_data(), config, 0, "cpu")
    assert not with_aux.reuse_next_states
    _, negatives, _ = with_aux.next_batch()
    assert negatives.shape == (16, 12)  # 11 features plus the absorbing indicator
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # all-state negatives are the safe choice: no warning
        assert make_learner(tiny_data(), RepresentationConfig(feature_dim=8, negatives="all"),
                            0, "cpu").reuse_next_states
        make_learner(tiny_data(auxiliary=False), config, 0, "cpu")
    with pytest.raises(ValueError, match="negatives"):
        RepresentationConfig(negatives="random")


def test_artifact_round_trip_keeps_features_normaliser_and_provenance(tmp_path):
    data = tiny_data()
    config = RepresentationConfig(feature_dim=8, hidden=(16,), batch_size=16, steps=5)
    representation = pretrain(data, config, seed=7, out=tmp_path / "rep")
    loaded = Representation.load(tmp_path / "rep")
    states = torch.randn(4, 12)
    actions = torch.rand(4, 3) * 2 - 1
    torch.testing.assert_close(loaded.nets.phi(states, actions),
                               representation.nets.phi(states, actions))
    torch.testing.assert_close(loaded.nets.mu(states), representation.nets.mu(states))
    np.testing.assert_array_equal(loaded.normalizer.mean, representation.normalizer.mean)
    assert loaded.config == config and loaded.feature_dim == 8
    assert loaded.provenance["seed"] == 7 and loaded.provenance["steps"] == 5
    assert loaded.provenance["expert_transitions"] == data.expert.num_transitions
    assert not any(p.requires_grad for p in loaded.nets.parameters())


def test_artifact_with_mismatched_weights_or_missing_files_is_refused(tmp_path):
    config = RepresentationConfig(feature_dim=8, hidden=(16,), batch_size=16, steps=2)
    pretrain(tiny_data(), config, out=tmp_path / "rep")
    with pytest.raises(FileNotFoundError):
        Representation.load(tmp_path / "nothing")
    other = DynamicsRepresentation(12, 3, 8, (16,))
    torch.save(other.state_dict(), tmp_path / "rep" / WEIGHTS_FILE)
    with pytest.raises(ValueError, match="does not match"):
        Representation.load(tmp_path / "rep")
    meta = json.loads((tmp_path / "rep" / META_FILE).read_text())
    assert meta["format"] == "reprdice-representation-v1" and meta["absorbing"] is True


def test_pretraining_flushes_subnormal_floats_which_cpus_compute_in_microcode():
    # Left on, subnormals from near-zero softplus features slowed k=1024 pre-training 25x.
    subnormal = 1e-40
    torch.set_flush_denormal(False)
    assert torch.tensor([subnormal]).mul(1.0).item() != 0.0
    config = RepresentationConfig(feature_dim=8, hidden=(16,), batch_size=16, steps=2)
    pretrain(tiny_data(), config, seed=0)
    assert torch.tensor([subnormal]).mul(1.0).item() == 0.0


def test_loading_a_diverged_representation_warns(tmp_path):
    # The artifact is kept (it loads), but a held-out loss of -1e11, as expert negatives gave
    # on HalfCheetah + medium data, is reported; a healthy one loads silently.
    config = RepresentationConfig(feature_dim=8, hidden=(16,), batch_size=16, steps=2,
                                  negatives="all")
    representation = pretrain(tiny_data(), config, out=tmp_path / "rep")
    assert abs(representation.diagnostics["repr/heldout_loss"]) < 1e3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Representation.load(tmp_path / "rep")
    representation.diagnostics["repr/heldout_loss"] = -1.0e11
    representation.save(tmp_path / "diverged")
    with pytest.warns(UserWarning, match="diverged"):
        loaded = Representation.load(tmp_path / "diverged")
    assert loaded.feature_dim == 8


class _Interrupted(Exception):
    pass


def test_interrupted_pretraining_resumes_to_the_same_artifact_and_metrics(tmp_path):
    data = tiny_data()
    config = RepresentationConfig(feature_dim=16, hidden=(32, 32), batch_size=32, steps=60,
                                  holdout_fraction=0.1, negatives="all")

    def run(out, resume_step=None, stop_at=None):
        def on_step(step):
            if step == stop_at:
                raise _Interrupted
        sink = JsonlSink(out / "metrics.jsonl", resume_step=resume_step)
        try:
            return pretrain(data, config, seed=4, sink=sink, out=out, log_every=10,
                            eval_every=30, checkpoint_every=20, on_step=on_step)
        finally:
            sink.close()

    whole = run(tmp_path / "whole")
    assert not (tmp_path / "whole" / CHECKPOINT_FILE).exists()
    cut = tmp_path / "cut"
    with pytest.raises(_Interrupted):
        run(cut, stop_at=50)  # after the checkpoint at 40 and the records of 50
    assert interrupted_step(cut) == 40 and not (cut / META_FILE).exists()
    assert interrupted_step(tmp_path / "whole") is None

    resumed = run(cut, resume_step=interrupted_step(cut))
    assert not (cut / CHECKPOINT_FILE).exists()
    for name, tensor in whole.nets.state_dict().items():
        assert torch.equal(tensor, resumed.nets.state_dict()[name]), name
    assert resumed.diagnostics == whole.diagnostics

    def records(out):
        return [{k: v for k, v in json.loads(line).items() if k != "wall_time_s"}
                for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert records(cut) == records(tmp_path / "whole")
    assert [r["step"] for r in records(cut) if "repr/loss" in r] == [10, 20, 30, 40, 50, 60]
    assert Representation.load(cut).provenance["wall_time_s"] > 0


def test_a_checkpoint_of_another_pretraining_is_refused(tmp_path):
    data = tiny_data()
    config = RepresentationConfig(feature_dim=16, hidden=(32, 32), batch_size=32, steps=40,
                                  negatives="all")

    def stop(step):
        if step == 25:
            raise _Interrupted
    with pytest.raises(_Interrupted):
        pretrain(data, config, seed=0, out=tmp_path, log_every=10, checkpoint_every=20,
                 on_step=stop)
    with pytest.raises(ValueError, match="interrupted pre-training of other data or settings"):
        pretrain(data, config, seed=1, out=tmp_path, log_every=10, checkpoint_every=20)
    assert interrupted_step(tmp_path) == 20  # the refused call left the checkpoint alone
    with pytest.raises(ValueError, match="multiple of log_every"):
        pretrain(data, config, out=tmp_path / "other", log_every=10, checkpoint_every=15)


class _LinearModel:
    """Exact features of s' = A s + B a: phi(s, a)^T mu(s') = -||s' - (A s + B a)||^2, with
    phi(s, a) = [2x, -||x||^2, 1] (x = A s + B a) and mu(s') = [s', 1, -||s'||^2]. With
    ``state_only`` phi forgets the action (x = A s): a model of the states alone."""

    def __init__(self, a_matrix: torch.Tensor, b_matrix: torch.Tensor, state_only: bool = False):
        self.a_matrix, self.b_matrix, self.state_only = a_matrix, b_matrix, state_only

    def phi(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = observations @ self.a_matrix.T
        if not self.state_only:
            x = x + actions @ self.b_matrix.T
        ones = torch.ones(len(x), 1)
        return torch.cat([2 * x, -x.pow(2).sum(-1, keepdim=True), ones], -1)

    def mu(self, observations: torch.Tensor) -> torch.Tensor:
        ones = torch.ones(len(observations), 1)
        return torch.cat([observations, ones, -observations.pow(2).sum(-1, keepdim=True)], -1)


def _linear_case(rows: int = 200, counterfactuals: int = 3):
    generator = torch.Generator().manual_seed(0)
    a_matrix = torch.randn(4, 4, generator=generator, dtype=torch.float64) * 0.5
    b_matrix = torch.randn(4, 2, generator=generator, dtype=torch.float64)
    s = torch.randn(rows, 4, generator=generator, dtype=torch.float64)
    a = torch.rand(rows, 2, generator=generator, dtype=torch.float64) * 2 - 1
    s_next = s @ a_matrix.T + a @ b_matrix.T
    a_other = (a[:, None] + 0.4 * torch.randn(rows, counterfactuals, 2, generator=generator,
                                              dtype=torch.float64)).clamp(-1, 1)
    s_other = s[:, None] @ a_matrix.T + a_other @ b_matrix.T
    random_states = torch.randn(64, 4, generator=generator, dtype=torch.float64)
    others = [torch.as_tensor(x, dtype=torch.float64)
              for x in ranking_actions(a.numpy(), np.random.default_rng(0))]
    return a_matrix, b_matrix, (s, a, s_next, random_states, others), (a_other, s_other)


def test_diagnostics_of_the_true_dynamics_are_one_and_of_a_state_only_model_one_half():
    a_matrix, b_matrix, held_out, (a_other, s_other) = _linear_case()
    s, a, s_next, random_states, others = held_out
    true = ranking_diagnostics(_LinearModel(a_matrix, b_matrix), *held_out, prefix="")
    assert set(true) == {"ranking_accuracy", *ACTION_RANKINGS}
    assert all(value.item() == 1.0 for value in true.values()), true
    assert swap_accuracy(_LinearModel(a_matrix, b_matrix), s, a, s_next, a_other,
                         s_other).item() == 1.0
    state_only = _LinearModel(a_matrix, b_matrix, state_only=True)
    blind = ranking_diagnostics(state_only, *held_out, prefix="")
    assert all(blind[name].item() == 0.5 for name in ACTION_RANKINGS), blind
    assert swap_accuracy(state_only, s, a, s_next, a_other, s_other).item() == 0.5
    # A state-only model still tells true next states from random ones, mostly.
    assert blind["ranking_accuracy"].item() > 0.6


def test_counterfactual_term_matches_hand_computation():
    from reprdice.algos.counterfactuals import counterfactual_term

    phi = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    mu = torch.tensor([[[1.0, 0.0], [2.0, 0.0]], [[0.0, 3.0], [5.0, 0.0]]])
    # Scores per row: [1, 2] and [3, 0]; mean squares 2.5 and 4.5.
    term, metrics = counterfactual_term(phi, mu, torch.tensor([True, True]))
    assert term.item() == pytest.approx(3.5)
    assert metrics["repr/counterfactual_mean"].item() == pytest.approx(1.5)
    term, _ = counterfactual_term(phi, mu, torch.tensor([True, False]))
    assert term.item() == pytest.approx(2.5)  # the invalid row is left out of the mean
    term, _ = counterfactual_term(phi, mu, torch.tensor([True, False]), product_scale=2.0)
    assert term.item() == pytest.approx(10.0)
    term, _ = counterfactual_term(phi, mu, torch.tensor([False, False]))
    assert term.item() == 0.0


@pytest.mark.parametrize("pairs", [False, True])
def test_counterfactual_negatives_train_and_their_diagnostics_round_trip(tmp_path, pairs):
    from reprdice.experts.collect import collect

    expert = collect("hopper", "expert", 1, seed=0)
    auxiliary = collect("hopper", "medium", 4, seed=1, counterfactuals=2)
    data = ImitationData("hopper", expert.take_episodes(1), auxiliary)
    config = RepresentationConfig(feature_dim=16, hidden=(32,), batch_size=64, steps=40,
                                  negatives="all", counterfactual_weight=0.1,
                                  counterfactual_pairs=pairs, holdout_fraction=0.2)
    learner = make_learner(data, config, seed=0, device="cpu")
    batch = learner.next_batch()
    (following, valid, others), temporal = batch[2]
    assert temporal is None
    assert following.shape == (64, 2, expert.obs_dim + 1) and others.shape == (64, 2, 3)
    # The expert rows (no counterfactuals) and terminal rows are left out, the rest used.
    assert 0 < valid.sum() < 64 or valid.all()
    metrics = learner.update(batch)
    # Negatives alone: a mean of squares; as pairs, the positives make it negative at first.
    assert (metrics["repr/counterfactual_term"].item() < 0) == pairs
    assert ("repr/counterfactual_positive" in metrics) == pairs
    total = metrics["repr/contrastive"] + config.log_reg * metrics["repr/log_term"] \
        + 0.1 * metrics["repr/counterfactual_term"]
    assert metrics["repr/loss"].item() == pytest.approx(total.item(), rel=1e-5)
    representation = pretrain(data, config, seed=0, out=tmp_path / "repr", log_every=20,
                              eval_every=40)
    diagnostics = representation.diagnostics
    for prefix in ("", "expert_", "auxiliary_"):
        for name in ("ranking_accuracy", *ACTION_RANKINGS):
            assert 0.0 <= diagnostics[f"repr/{prefix}{name}"] <= 1.0
    # The swap test needs counterfactuals: only the auxiliary rows have them.
    assert 0.0 <= diagnostics["repr/auxiliary_swap_accuracy"] <= 1.0
    assert "repr/expert_swap_accuracy" not in diagnostics
    loaded = Representation.load(tmp_path / "repr")
    assert loaded.diagnostics == pytest.approx(diagnostics)
    # Without counterfactuals in the data, asking for them is a clear error.
    with pytest.raises(ValueError, match="counterfactual_source=.data. needs data collected"):
        make_learner(ImitationData("hopper", expert), config, seed=0, device="cpu")


def test_one_step_model_loss_and_perturbations_on_hand_built_input():
    from reprdice.algos.counterfactuals import OneStepModel, perturb, real_transition_rows

    model = OneStepModel(3, 1, (4,))
    with torch.no_grad():
        model.net[-1].weight.zero_()
        model.net[-1].bias.zero_()  # g(s, a) = s: the state stays where it is
    s = torch.tensor([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    s_next = torch.tensor([[2.0, 2.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 1.0]])
    a = torch.zeros(3, 1)
    terminals = torch.tensor([0.0, 0.0, 1.0])
    valid = real_transition_rows(s, terminals)
    assert valid.tolist() == [True, True, False]  # the absorbing row is out
    # Squared errors over the 2 real coordinates: row 0 (1 + 0) / 2, row 1 (0 + 9) / 2.
    assert model.loss(s, a, s_next, valid).item() == pytest.approx((0.5 + 4.5) / 2)
    predicted = model(s, a)
    assert torch.equal(predicted[:, -1], torch.zeros(3))  # counterfactual states are real
    generator = torch.Generator().manual_seed(0)
    others = perturb(torch.zeros(2000, 2), 3, (0.2, 0.2), generator)
    assert others.shape == (2000, 3, 2) and others.abs().max() <= 1.0
    assert others.std().item() == pytest.approx(0.4, rel=0.05)  # sigma 0.2 of the width 2
    assert torch.equal(perturb(a, 2, (0.0, 0.0), generator), a[:, None].expand(-1, 2, -1))


def test_model_counterfactuals_train_with_phi_mu_and_resume_exactly(tmp_path):
    dataset = linear_system_episodes(4, 100, seed=0, obs_dim=2, act_dim=1, noise=0.05,
                                     terminate_first=True, expert=False)
    data = ImitationData("linear", dataset)
    config = RepresentationConfig(feature_dim=16, hidden=(32,), lr=2e-3, batch_size=64,
                                  steps=300, counterfactual_weight=0.1,
                                  counterfactual_source="model", counterfactual_count=3)
    sink = MemorySink()
    whole = pretrain(data, config, seed=0, sink=sink, log_every=100, eval_every=300)
    mse = [r["repr/model_mse"] for r in sink.records if "repr/model_mse" in r]
    assert len(mse) == 3 and mse[-1] < 0.5 * mse[0]  # the one-step model learns
    assert all(r["repr/counterfactual_term"] > 0 for r in sink.records
               if "repr/counterfactual_term" in r)
    # Interrupted at update 200 and resumed: the same phi, mu, bit for bit.
    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        def stop(step):
            if step == 200:
                raise KeyboardInterrupt
        pretrain(data, config, seed=0, out=out, log_every=100, checkpoint_every=100,
                 on_step=stop)
    resumed = pretrain(data, config, seed=0, out=out, log_every=100, checkpoint_every=100)
    for a, b in zip(whole.nets.parameters(), resumed.nets.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="counterfactual_noise: low 0.5 is above high 0.2"):
        RepresentationConfig(counterfactual_noise=(0.5, 0.2))


def test_temporal_neighbours_stay_in_their_episode_and_off_absorbing_and_held_out_rows():
    from reprdice.algos.counterfactuals import temporal_neighbours
    from reprdice.data import EpisodeDataset

    def episode(length, terminated):
        return {"observations": np.arange(length + 1, dtype=np.float32)[:, None].repeat(2, 1),
                "actions": np.zeros((length, 1), np.float32), "rewards": np.zeros(length),
                "terminated": terminated, "truncated": not terminated}
    # Episode 0: 3 steps, terminated (rows 0-2, then the absorbing row 3); episode 1: rows 4-7.
    transitions = EpisodeDataset.from_episodes([episode(3, True), episode(4, False)]).transitions(
        absorbing=True)
    assert transitions.episodes.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    rows = np.array([0, 1, 2, 3, 4, 5, 7])  # row 6 held out
    index, valid = temporal_neighbours(transitions, rows, window=1)
    # Offsets -1, +1. Row 0: no row before, row 1 real -> position 1. Row 1: rows 0 and 2,
    # but row 2's next state is the absorbing one. Row 2 leads to the absorbing state: none.
    assert valid.tolist() == [[False, True], [True, False], [False, False], [False, False],
                              [False, True], [True, False], [False, False]]
    assert index[0, 1] == 1 and index[1, 0] == 0 and index[4, 1] == 5 and index[5, 0] == 4


def test_signed_phi_and_temporal_negatives_train_and_round_trip(tmp_path):
    dataset = linear_system_episodes(3, 60, seed=0, obs_dim=2, act_dim=1, noise=0.05,
                                     terminate_first=True, expert=False)
    data = ImitationData("linear", dataset)
    config = RepresentationConfig(feature_dim=16, hidden=(32,), batch_size=32, steps=50,
                                  signed_phi=True, temporal_weight=0.5, temporal_window=2)
    learner = make_learner(data, config, seed=0, device="cpu")
    batch = learner.next_batch()
    states, valid = batch[2][1]
    assert states.shape == (32, 4, 3) and valid.shape == (32, 4) and valid.any()
    metrics = learner.update(batch)
    total = (metrics["repr/contrastive"] + config.log_reg * metrics["repr/log_term"]
             + 0.5 * metrics["repr/temporal_term"])
    assert metrics["repr/loss"].item() == pytest.approx(total.item(), rel=1e-5)
    representation = pretrain(data, config, seed=0, out=tmp_path / "signed")
    features = representation.nets.phi(torch.randn(200, 3), torch.rand(200, 1))
    assert (features < 0).any()  # a signed head
    assert torch.all(representation.nets.mu(torch.randn(200, 3)) >= 0)
    loaded = Representation.load(tmp_path / "signed")
    assert loaded.nets.signed_phi
    inputs = torch.randn(5, 3), torch.rand(5, 1)
    torch.testing.assert_close(loaded.nets.phi(*inputs), representation.nets.phi(*inputs))


def test_counterfactual_pairs_term_matches_hand_computation():
    from reprdice.algos.counterfactuals import counterfactual_pairs_term

    phi, phi_other = torch.tensor([[1.0, 0.0]]), torch.tensor([[[0.0, 1.0]]])
    mu_next = torch.tensor([[2.0, 0.0]])
    # M = [[phi.mu', phi.mu~'], [phi~.mu', phi~.mu~']] = [[2, 1], [0, 3]]: the counterfactual
    # positive 3, the off-diagonal squares (1 + 0) / 2.
    term, metrics = counterfactual_pairs_term(phi, phi_other, mu_next,
                                              torch.tensor([[[1.0, 3.0]]]), torch.tensor([True]))
    assert term.item() == pytest.approx(-2 * 3 + 0.5)
    assert metrics["repr/counterfactual_positive"].item() == pytest.approx(3.0)
    term, _ = counterfactual_pairs_term(phi, phi_other, mu_next, torch.tensor([[[1.0, 3.0]]]),
                                        torch.tensor([False]))
    assert term.item() == 0.0
