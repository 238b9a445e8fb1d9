import json
import math

import numpy as np
import pytest
import torch

from reprdice.algos.bc import bc_loss
from reprdice.data import Normalizer
from reprdice.nets import TanhGaussianActor, orthogonal_regularization, reference_actor
from reprdice.policies import ActorPolicy
from reprdice.training import ImitateOptions, MemorySink, train


def constant_actor(mean: float, log_std: float) -> TanhGaussianActor:
    """A 1-D actor whose output ignores the state: mean and log-std are its head biases."""
    actor = TanhGaussianActor(obs_dim=2, act_dim=1, hidden=(4,))
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor.mean.bias.fill_(mean)
        actor.log_std.bias.fill_(log_std)
    return actor


def test_log_prob_matches_the_closed_form():
    mean, log_std, a = 0.3, -0.5, 0.6
    actor = constant_actor(mean, log_std)
    u = math.atanh(a)
    sigma = math.exp(log_std)
    expected = (-0.5 * ((u - mean) / sigma) ** 2 - math.log(sigma) - 0.5 * math.log(2 * math.pi)
                - math.log(1 - a * a))
    got = actor.log_prob(torch.zeros(1, 2), torch.tensor([[a]])).item()
    assert got == pytest.approx(expected, rel=1e-5)


def test_bc_loss_is_nll_plus_weighted_orthogonal_regulariser():
    actor = constant_actor(0.0, 0.0)
    with torch.no_grad():
        actor.trunk[0].weight.copy_(torch.tensor([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    obs = torch.zeros(2, 2)
    actions = torch.tensor([[0.0], [0.0]])
    loss, metrics = bc_loss(actor, obs, actions, orthogonal_reg=0.5)
    # At a=0: log pi = -0.5 log(2 pi). Rows 0 and 1 of the first layer overlap by 1:
    # the Gram matrix has off-diagonal entries 1 and 1 -> regulariser 2.
    assert metrics["bc/nll"].item() == pytest.approx(0.5 * math.log(2 * math.pi), rel=1e-6)
    assert metrics["bc/orthogonal_reg"].item() == pytest.approx(2.0)
    assert loss.item() == pytest.approx(0.5 * math.log(2 * math.pi) + 1.0, rel=1e-6)


def test_orthogonal_regularizer_vanishes_on_orthogonal_rows():
    layer = torch.nn.Linear(3, 3)
    with torch.no_grad():
        layer.weight.copy_(torch.linalg.qr(torch.randn(3, 3))[0] * 2.0)
    assert orthogonal_regularization(layer).item() == pytest.approx(0.0, abs=1e-5)



@pytest.mark.parametrize("shape", [(6, 6), (9, 4), (3, 8)])
def test_orthogonal_regularizer_value_and_gradient_match_the_definition(shape):
    # Square, tall (more units than inputs: the small Gram matrix) and wide weights.
    torch.manual_seed(0)
    weight = torch.randn(*shape, dtype=torch.float64, requires_grad=True)
    gram = weight @ weight.T
    by_definition = (gram - torch.diag(torch.diagonal(gram))).pow(2).sum()
    layer = torch.nn.Linear(shape[1], shape[0]).double()
    layer.weight = torch.nn.Parameter(weight.detach().clone())
    value = orthogonal_regularization(layer)
    torch.testing.assert_close(value, by_definition)
    (expected,) = torch.autograd.grad(by_definition, weight)
    (got,) = torch.autograd.grad(value, layer.weight)
    torch.testing.assert_close(got, expected)


def test_squashed_log_std_maps_the_head_output_by_tanh_into_its_bounds():
    actor = TanhGaussianActor(obs_dim=2, act_dim=1, hidden=(4,), squash_log_std=True)
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    # tanh(0) = 0: the middle of [-5, 2]
    assert actor.distribution_params(torch.zeros(1, 2))[1].item() == pytest.approx(-1.5)
    for raw, expected in [(50.0, 2.0), (-50.0, -5.0), (0.5, -5.0 + 3.5 * (math.tanh(0.5) + 1.0))]:
        with torch.no_grad():
            actor.log_std.bias.fill_(raw)
        assert actor.distribution_params(torch.zeros(1, 2))[1].item() == pytest.approx(expected, abs=1e-6)


def test_reference_actor_starts_orthogonal_and_narrow():
    actor = reference_actor(obs_dim=11, act_dim=3, hidden=(64, 64))
    hidden = actor.trunk[2].weight
    assert torch.allclose(hidden @ hidden.T, torch.eye(64), atol=1e-5)
    # the two heads are one orthogonal (2 act_dim, hidden) matrix, split
    joint = torch.cat([actor.mean.weight, actor.log_std.weight])
    assert torch.allclose(joint @ joint.T, torch.eye(6), atol=1e-5)
    assert all(layer.bias.abs().max().item() == 0.0
               for layer in actor.modules() if isinstance(layer, torch.nn.Linear))
    # only the first layer (64 units from 11 inputs, rank 11) has correlated units
    assert orthogonal_regularization(actor).item() == pytest.approx(
        orthogonal_regularization(actor.trunk[0]).item(), rel=1e-4)
    # at the paper's sizes the regulariser starts ~60x below PyTorch's default initialisation
    wide, default = reference_actor(11, 3, (256, 256)), TanhGaussianActor(11, 3, (256, 256))
    assert orthogonal_regularization(wide).item() < 0.05 * orthogonal_regularization(default).item()


def test_saved_policy_keeps_its_log_std_squashing(tmp_path):
    actor = reference_actor(obs_dim=4, act_dim=2, hidden=(8,))
    policy = ActorPolicy(actor, Normalizer(np.zeros(4), np.ones(4)), absorbing=False)
    loaded = ActorPolicy.load(policy.save(tmp_path / "policy.pt"))
    assert loaded.actor.squash_log_std
    obs = torch.randn(3, 4)
    assert torch.equal(loaded.actor.distribution_params(obs)[1], actor.distribution_params(obs)[1])
    # a policy file written before the option existed loads as a clamped-log-std actor
    state = torch.load(tmp_path / "policy.pt", weights_only=True)
    del state["actor_config"]["squash_log_std"]
    assert not ActorPolicy.from_state(state).actor.squash_log_std

def tiny_config(out, expert_file, **overrides) -> tuple[ImitateOptions, str]:
    """A short BC run's options and its run directory, as train(*tiny_config(...)) takes."""
    values = dict(algo="bc", task="hopper", expert_dataset=str(expert_file),
                  expert_episodes=1, steps=300, seed=3, eval_every=0, eval_episodes=2,
                  log_every=50, checkpoint_every=100, algo_config={"batch_size": 64})
    values.update(overrides)
    return ImitateOptions(**values), str(out)


def read_metrics(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def without_wall_time(records):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


def test_bc_loss_falls_and_run_directory_is_complete(tmp_path, hopper_expert_file):
    out = tmp_path / "run"
    summary = train(*tiny_config(out, hopper_expert_file))
    records = [r for r in read_metrics(out) if "bc/nll" in r]
    assert records[-1]["bc/nll"] < records[0]["bc/nll"] - 1.0
    for name in ("config.json", "metrics.jsonl", "policy.pt", "summary.json"):
        assert (out / name).exists(), name
    assert not (out / "checkpoint.pt").exists()  # removed once the run finished
    written = json.loads((out / "summary.json").read_text())
    assert written == summary
    for key in ("return_mean", "return_std", "normalized_score", "steps", "wall_time_s"):
        assert key in summary
    assert summary["steps"] == 300 and np.isfinite(summary["return_mean"])
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["algo"] == "bc" and config["algo_config"]["batch_size"] == 64
    assert config["data"]["expert_transitions"] > 0


def test_same_seed_same_metrics(tmp_path, hopper_expert_file):
    train(*tiny_config(tmp_path / "a", hopper_expert_file, steps=150))
    train(*tiny_config(tmp_path / "b", hopper_expert_file, steps=150))
    train(*tiny_config(tmp_path / "c", hopper_expert_file, steps=150, seed=4))
    a, b, c = (without_wall_time(read_metrics(tmp_path / n)) for n in "abc")
    assert a == b
    assert a != c


def test_resumed_run_reproduces_an_uninterrupted_one(tmp_path, hopper_expert_file):
    train(*tiny_config(tmp_path / "whole", hopper_expert_file))
    interrupted = tiny_config(tmp_path / "resumed", hopper_expert_file)
    partial = train(*interrupted, stop_after=200)
    assert partial == {"finished": False, "steps": 200}
    assert (tmp_path / "resumed" / "checkpoint.pt").exists()
    # An interrupted process may have logged past its last checkpoint; resuming drops that.
    with open(tmp_path / "resumed" / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 250, "bc/nll": 123.0}) + "\n")
    train(*interrupted)
    assert without_wall_time(read_metrics(tmp_path / "whole")) == \
        without_wall_time(read_metrics(tmp_path / "resumed"))
    whole = json.loads((tmp_path / "whole" / "summary.json").read_text())
    resumed = json.loads((tmp_path / "resumed" / "summary.json").read_text())
    assert whole["returns"] == resumed["returns"]


def test_saved_policy_gives_the_same_actions(tmp_path, hopper_expert_file):
    train(*tiny_config(tmp_path / "run", hopper_expert_file, steps=100))
    policy = ActorPolicy.load(tmp_path / "run" / "policy.pt")
    copy = ActorPolicy.load(tmp_path / "run" / "policy.pt")
    obs = np.random.default_rng(0).normal(size=(5, 11)).astype(np.float32)
    np.testing.assert_array_equal(policy.act(obs), copy.act(obs))
    path = policy.save(tmp_path / "again.pt")
    np.testing.assert_array_equal(ActorPolicy.load(path).act(obs), policy.act(obs))


def test_sink_receives_training_and_evaluation_records(tmp_path, hopper_expert_file):
    sink = MemorySink()
    train(*tiny_config(tmp_path / "run", hopper_expert_file, steps=100, eval_every=100), sink=sink)
    assert any("bc/nll" in r for r in sink.records)
    evals = [r for r in sink.records if "eval/return_mean" in r]
    assert len(evals) == 1 and evals[0]["step"] == 100


def test_run_directory_clash_and_bad_options_are_refused(tmp_path, hopper_expert_file):
    from reprdice.training import RunError

    train(*tiny_config(tmp_path / "run", hopper_expert_file, steps=50))
    with pytest.raises(RunError, match="already holds a run"):
        train(*tiny_config(tmp_path / "run", hopper_expert_file, steps=50))
    with pytest.raises(ValueError, match="checkpoint_every: must be a multiple of log_every"):
        train(*tiny_config(tmp_path / "x", hopper_expert_file, checkpoint_every=75))
    with pytest.raises(ValueError, match="unknown BCConfig field"):
        train(*tiny_config(tmp_path / "y", hopper_expert_file, algo_config={"learning_rate": 1}))
    with pytest.raises(ValueError, match="expects 17"):
        train(*tiny_config(tmp_path / "z", hopper_expert_file, task="walker2d"))


def test_action_error_is_the_mean_squared_gap_to_the_given_actions():
    from reprdice.evaluation.protocol import action_error

    # The constant actor's deterministic action is tanh(0.5) = 0.4621 whatever the state.
    policy = ActorPolicy(constant_actor(0.5, 0.0), Normalizer.identity(2))
    states = np.zeros((5, 2), np.float32)
    actions = np.array([[0.0], [1.0], [0.0], [1.0], [-1.0]], np.float32)
    gap = math.tanh(0.5)
    expected = np.mean([gap ** 2, (1 - gap) ** 2, gap ** 2, (1 - gap) ** 2, (1 + gap) ** 2])
    assert action_error(policy, states, actions) == pytest.approx(expected, rel=1e-5)
    # Beyond max_rows, evenly spaced rows: 0, 2 and 4 of five.
    subset = np.mean([gap ** 2, gap ** 2, (1 + gap) ** 2])
    assert action_error(policy, states, actions, max_rows=3) == pytest.approx(subset, rel=1e-5)
    with pytest.raises(ValueError, match="5 observations but 4 actions"):
        action_error(policy, states, actions[:4])


def test_held_out_expert_episodes_follow_the_imitated_ones(hopper_expert_file):
    from reprdice.algos.base import load_imitation_data
    from reprdice.data import load_dataset

    full = load_dataset(hopper_expert_file)
    data = load_imitation_data("hopper", 1, str(hopper_expert_file))
    assert data.expert.num_episodes == 1 and data.held_out.num_episodes == 2
    np.testing.assert_array_equal(data.held_out.episode(0)["observations"],
                                  full.episode(1)["observations"])
    assert data.provenance["held_out_expert_episodes"] == 2
    every = load_imitation_data("hopper", 3, str(hopper_expert_file))
    assert every.held_out is None and every.provenance["held_out_expert_episodes"] == 0


def test_evaluations_log_the_action_error_on_demos_and_held_out_episodes(tmp_path,
                                                                          hopper_expert_file):
    out = tmp_path / "run"
    summary = train(*tiny_config(out, hopper_expert_file, eval_every=100))
    evals = [r for r in read_metrics(out) if "eval/return_mean" in r]
    assert [r["step"] for r in evals] == [100, 200, 300]
    demos = [r["eval/action_mse_demos"] for r in evals]
    held_out = [r["eval/action_mse_held_out"] for r in evals]
    assert demos[-1] < demos[0]  # BC fits the demonstrations it imitates
    assert all(h > d for h, d in zip(held_out, demos))  # and fits unseen states less well
    assert summary["action_mse_demos"] == demos[-1]
    assert summary["action_mse_held_out"] == held_out[-1]
    every = train(*tiny_config(tmp_path / "all", hopper_expert_file, expert_episodes=3, steps=50))
    assert "action_mse_demos" in every and "action_mse_held_out" not in every


def test_bc_weight_decay_shrinks_the_actor_weights():
    from algo_support import TINY_CONFIGS, tiny_data

    from reprdice.algos import get_algorithm, make_config

    def weight_norm(weight_decay: float) -> float:
        config = make_config("bc", {**TINY_CONFIGS["bc"], "weight_decay": weight_decay})
        learner = get_algorithm("bc").build(tiny_data(auxiliary=False), config, seed=0,
                                            device=torch.device("cpu"))
        for _ in range(200):
            learner.update(learner.next_batch())
        return sum(float(p.detach().square().sum()) for p in learner.actor.parameters())

    assert make_config("bc", {}).weight_decay == 0.0
    # Same seed and batches: only the decay differs, and it pulls every weight towards 0.
    assert weight_norm(0.1) < 0.8 * weight_norm(0.0)


def test_checkpoints_log_the_action_error_when_no_evaluation_falls_on_them(tmp_path,
                                                                           hopper_expert_file):
    # Evaluated at the end only (eval_every=0), checkpointed every 100 updates.
    out = tmp_path / "run"
    summary = train(*tiny_config(out, hopper_expert_file))
    records = read_metrics(out)
    fits = [r for r in records if "eval/action_mse_demos" in r]
    assert [r["step"] for r in fits] == [100, 200, 300]
    assert [("eval/return_mean" in r) for r in fits] == [False, False, True]
    assert fits[-1]["eval/action_mse_demos"] < fits[0]["eval/action_mse_demos"]
    assert summary["action_mse_demos"] == fits[-1]["eval/action_mse_demos"]
    # Where an evaluation falls on a checkpoint, the errors are logged once, with it.
    out = tmp_path / "evaluated"
    train(*tiny_config(out, hopper_expert_file, eval_every=200))
    steps = [r["step"] for r in read_metrics(out) if "eval/action_mse_demos" in r]
    assert steps == [100, 200, 300]
