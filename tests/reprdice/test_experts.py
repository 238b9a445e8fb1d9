import numpy as np
import pytest
import torch

from reprdice import envs
from reprdice.data import load_dataset, read_metadata, save_dataset
from reprdice.evaluation.reference_returns import manifest, normalized_score
from reprdice.experts import QUALITIES, load_policy, weights_path
from reprdice.experts.build import actor_from_sb3
from reprdice.experts.collect import collect, default_dataset_path, ensure_dataset

TASKS = ("halfcheetah", "hopper", "walker2d", "ant")


@pytest.mark.parametrize("task", TASKS)
def test_every_task_ships_expert_and_medium_weights_with_manifest_entries(task):
    entry = manifest()[task]
    for quality in QUALITIES:
        assert {"mean", "std", "episodes"} <= set(entry[quality])
        assert entry[quality]["episodes"] == 20
    assert entry["expert"]["mean"] > entry["random"]["mean"]
    for quality in ("expert", "medium"):
        assert weights_path(task, quality).exists()
        policy = load_policy(task, quality)
        obs = np.zeros((3, envs.get_spec(task).obs_dim), np.float32)
        actions = policy.act(obs)
        assert actions.shape == (3, envs.get_spec(task).act_dim)
        assert np.all(np.abs(actions) <= 1.0)


def test_normalised_score_is_0_for_random_and_100_for_expert():
    entry = manifest()["hopper"]
    assert normalized_score("hopper", entry["random"]["mean"]) == pytest.approx(0.0)
    assert normalized_score("hopper", entry["expert"]["mean"]) == pytest.approx(100.0)


def test_sb3_actor_export_computes_the_same_action():
    # The layout of stable-baselines3's SAC actor, rebuilt by hand with torch only.
    torch.manual_seed(0)
    latent = torch.nn.Sequential(torch.nn.Linear(5, 8), torch.nn.ReLU(),
                                 torch.nn.Linear(8, 8), torch.nn.ReLU())
    mu, log_std = torch.nn.Linear(8, 2), torch.nn.Linear(8, 2)
    state = {**{f"latent_pi.{k}": v for k, v in latent.state_dict().items()},
             **{f"mu.{k}": v for k, v in mu.state_dict().items()},
             **{f"log_std.{k}": v for k, v in log_std.state_dict().items()}}
    actor = actor_from_sb3(state)
    obs = torch.randn(4, 5)
    expected = torch.tanh(mu(latent(obs)))
    torch.testing.assert_close(actor.deterministic(obs), expected)
    mean, std = actor.distribution_params(obs)
    torch.testing.assert_close(std, log_std(latent(obs)).clamp(-20, 2))
    with pytest.raises(ValueError, match="unexpected SB3"):
        actor_from_sb3({"critic.0.weight": torch.zeros(1)})


def test_expert_collection_is_deterministic_to_the_byte(tmp_path):
    paths = []
    for name in ("a", "b"):
        dataset = collect("hopper", "medium", episodes=2, seed=11)
        paths.append(save_dataset(dataset, tmp_path / f"{name}.npz"))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = collect("hopper", "medium", episodes=2, seed=12)
    assert not np.array_equal(other.actions[:5], collect("hopper", "medium", 2, 11).actions[:5])
    meta = dataset.metadata
    assert meta["task"] == "hopper" and meta["source_policy"] == "medium" and meta["seed"] == 11
    assert len(meta["source_policy_sha256"]) == 64


def test_expert_demonstrations_can_sample_the_actor_instead_of_its_mean():
    mean = collect("hopper", "expert", episodes=1, seed=3)
    sampled = collect("hopper", "expert", episodes=1, seed=3, actions="sampled")
    assert mean.metadata["deterministic_actions"] is True
    assert sampled.metadata["deterministic_actions"] is False
    # Same first state (same reset seed), different first action: the sample is not the mean.
    np.testing.assert_array_equal(mean.observations[0], sampled.observations[0])
    assert not np.allclose(mean.actions[0], sampled.actions[0])
    again = collect("hopper", "expert", episodes=1, seed=3, actions="sampled")
    np.testing.assert_array_equal(sampled.actions, again.actions)
    # Asking for the default mode is the default dataset, under the default name.
    np.testing.assert_array_equal(collect("hopper", "expert", 1, 3, actions="mean").actions,
                                  mean.actions)
    assert default_dataset_path("hopper", "expert", 1, 3, actions="mean") == \
        default_dataset_path("hopper", "expert", 1, 3)
    assert default_dataset_path("hopper", "expert", 1, 3, actions="sampled").name == \
        "expert_sampled_1ep_seed3.npz"


@pytest.mark.parametrize("task, quality", [("hopper", "random"), ("go2-walk", "expert")])
def test_action_mode_is_refused_where_the_policy_has_no_gaussian(task, quality):
    with pytest.raises(ValueError, match="--actions applies to"):
        collect(task, quality, episodes=1, seed=0, actions="sampled")


def test_default_dataset_is_generated_once_then_reused(_isolated_runs_dir):
    path = ensure_dataset("hopper", "random", episodes=3)
    assert path.is_relative_to(_isolated_runs_dir / "datasets")
    stamp = path.stat().st_mtime_ns
    assert ensure_dataset("hopper", "random", episodes=3) == path
    assert path.stat().st_mtime_ns == stamp


def test_cached_dataset_of_another_observation_size_is_regenerated(_isolated_runs_dir):
    """A task whose observation grew (go2-trot's gait clock) must not reuse old files."""
    import dataclasses

    path = ensure_dataset("hopper", "random", episodes=3)
    fresh = load_dataset(path)
    stale = dataclasses.replace(fresh, metadata={**fresh.metadata, "obs_dim": 9})
    save_dataset(stale, path)
    assert read_metadata(path)["obs_dim"] == 9
    assert ensure_dataset("hopper", "random", episodes=3) == path
    assert read_metadata(path)["obs_dim"] == 11 == envs.get_spec("hopper").obs_dim


def test_export_matches_a_real_stable_baselines3_actor(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    env = envs.make("hopper")
    model = sb3.SAC("MlpPolicy", env, seed=0, device="cpu", learning_starts=0)
    from reprdice.experts.build import policy_from_snapshot

    snapshot = tmp_path / "actor.pt"
    torch.save(model.policy.actor.state_dict(), snapshot)
    policy = policy_from_snapshot(snapshot)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)]).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-6)


def _sb3_actor_state(seed: int, obs_dim: int = 11, act_dim: int = 3, hidden: int = 8) -> dict:
    generator = torch.Generator().manual_seed(seed)
    shapes = {"latent_pi.0": (hidden, obs_dim), "latent_pi.2": (hidden, hidden),
              "mu": (act_dim, hidden), "log_std": (act_dim, hidden)}
    state = {}
    for name, shape in shapes.items():
        state[f"{name}.weight"] = torch.randn(shape, generator=generator)
        state[f"{name}.bias"] = torch.randn(shape[0], generator=generator)
    return state


def test_build_rescores_candidates_and_ships_the_best(tmp_path, monkeypatch):
    # Three snapshots whose training evaluations rank them 3000 > 2000 > 1000: with
    # candidates=3 the expert is whichever scores best under the protocol, whatever the
    # training evaluation said, and the entry says how it was chosen.
    import json

    from reprdice.evaluation.protocol import evaluate
    from reprdice.experts import build

    snapshots = tmp_path / "hopper" / "snapshots"
    snapshots.mkdir(parents=True)
    history = []
    # Seed 2's random actor scores best (tens, against a few), so here the protocol's pick
    # (step 1000) is the training evaluation's worst.
    for seed, step in zip((2, 0, 1), (1000, 2000, 3000)):
        torch.save(_sb3_actor_state(seed), snapshots / f"actor_{step:07d}.pt")
        history.append({"step": step, "return_mean": float(step), "return_std": 0.0})
    (tmp_path / "hopper" / "history.json").write_text(json.dumps(history))
    written = {}
    monkeypatch.setattr(build, "weights_path",
                        lambda task, quality: written.setdefault(quality, tmp_path / f"{quality}.pt"))
    protocol = {step: evaluate(build.policy_from_snapshot(snapshots / f"actor_{step:07d}.pt"),
                               "hopper").return_mean for step in (1000, 2000, 3000)}
    entry = build.build_task("hopper", tmp_path, candidates=3)
    best_step = max(protocol, key=protocol.get)
    assert best_step == 1000
    assert entry["expert"]["sac_step"] == best_step
    assert entry["expert"]["mean"] == pytest.approx(protocol[best_step])
    assert "3 snapshots" in entry["expert_selected_by"]
    assert written["expert"].is_file() and written["medium"].is_file()
    assert build.build_task("hopper", tmp_path)["expert"]["sac_step"] == 3000
