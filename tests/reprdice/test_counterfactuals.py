"""Simulator states and counterfactual next states: a recorded state replays the recorded
step bit for bit, counterfactuals are deterministic from the seed and leave the episodes as
they are, and the dataset carries them through saving, joining and its transition view."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from reprdice import envs
from reprdice.cli import main
from reprdice.config import OptionError, from_dict
from reprdice.data import EpisodeDataset, concatenate, load_dataset, read_metadata, save_dataset
from reprdice.data.dataset import DatasetError
from reprdice.envs import registry
from reprdice.envs.replay import Replayer, get_state, replay, set_state
from reprdice.evaluation.episodes import run_episodes
from reprdice.experts import load_policy
from reprdice.experts.collect import (collect, default_dataset_path, ensure_dataset,
                                      perturbed_actions)
from reprdice.training.options import CollectOptions

MUJOCO_TASKS = ("hopper", "walker2d", "halfcheetah", "ant")


def step_rows(dataset: EpisodeDataset) -> tuple[np.ndarray, np.ndarray]:
    """(observation row of each step's state, observation row of its next state)."""
    before = np.concatenate([offset + np.arange(length) for offset, length
                             in zip(dataset.obs_offsets, dataset.episode_lengths)])
    return before, before + 1


def assert_replays_exactly(dataset: EpisodeDataset, threads: int = 1) -> None:
    before, after = step_rows(dataset)
    # In a shuffled order: a replay must not lean on what the previous one left behind.
    order = np.random.default_rng(0).permutation(dataset.num_transitions)
    step = replay(dataset.metadata["task"], dataset.simulator_states[before][order],
                  dataset.actions[order], dataset.metadata["env_options"], threads=threads)
    np.testing.assert_array_equal(step.observations.astype(np.float32),
                                  dataset.observations[after][order])
    # Only an episode's last step can end it in a true termination.
    last = np.cumsum(dataset.episode_lengths) - 1
    expected = np.zeros(dataset.num_transitions, dtype=bool)
    expected[last] = dataset.terminated
    np.testing.assert_array_equal(step.terminated, expected[order])


# ------------------------------------------------------------------ replay exactness
@pytest.mark.parametrize("task", MUJOCO_TASKS)
def test_a_recorded_state_replays_every_step_bit_for_bit(task):
    policy = load_policy(task, "medium")
    kwargs = dict(episodes=3, seed=4, deterministic=False, num_envs=2,
                  env_options={"max_episode_steps": 150}, record_states=True)
    batched = run_episodes(policy, task, **kwargs)
    with Replayer(task) as replayer:
        size = replayer.state_size
    # The same states whether the batch or gymnasium's own step ran the episodes.
    for a, b in zip(batched, run_episodes(policy, task, batched=False, **kwargs)):
        np.testing.assert_array_equal(a.simulator_states, b.simulator_states)
        assert a.simulator_states.shape == (a.length + 1, size)
    dataset = EpisodeDataset.from_episodes([r.as_dict() for r in batched],
                                           {"task": task, "env_options": {}})
    assert dataset.num_transitions >= 300
    assert_replays_exactly(dataset)
    assert_replays_exactly(dataset, threads=2)


def test_falls_replay_as_terminations():
    dataset = collect("hopper", "random", 4, seed=2, simulator_states=True)
    assert dataset.terminated.all()  # uniform actions make Hopper fall
    assert_replays_exactly(dataset)


@pytest.mark.parametrize("task, quality, options", [
    ("go2-walk", "medium", {"max_episode_steps": 220}),  # a new random command at 200
    ("go2-trot", "expert", {"max_episode_steps": 120, "dynamics": "real"}),  # sensor noise
])
def test_go2_states_replay_exactly_with_commands_and_sensor_noise(task, quality, options):
    dataset = collect(task, quality, 1, seed=3, env_options=options, simulator_states=True)
    assert dataset.metadata["simulator_states"] is True
    assert_replays_exactly(dataset)


def test_restoring_a_state_restores_the_go2_environment_whole():
    env = envs.make("go2-walk", random_commands=True)
    env.reset(seed=1)
    for _ in range(5):
        env.step(np.zeros(12))
    saved = get_state(env)
    first = [env.step(np.full(12, 0.3))[0] for _ in range(3)]
    other = envs.make("go2-walk", random_commands=True)
    other.reset(seed=9)
    set_state(other, saved)
    np.testing.assert_array_equal(get_state(other), saved)
    np.testing.assert_array_equal([other.step(np.full(12, 0.3))[0] for _ in range(3)], first)


def test_replay_refuses_states_of_another_shape_and_rows_without_one():
    with Replayer("hopper") as replayer:
        with pytest.raises(ValueError, match=r"\(N, 58\)"):
            replayer(np.zeros((2, 57)), np.zeros((2, 3)))
        with pytest.raises(ValueError, match="NaN"):
            replayer(np.full((2, 58), np.nan), np.zeros((2, 3)))
        with pytest.raises(ValueError, match="actions must be"):
            replayer(np.zeros((2, 58)), np.zeros((3, 3)))


# ------------------------------------------------------------------ counterfactual collection
def short_medium(**kwargs) -> EpisodeDataset:
    return collect("hopper", "medium", 2, seed=5, env_options={"max_episode_steps": 80},
                   **kwargs)


def test_counterfactuals_are_deterministic_and_leave_the_episodes_unchanged():
    plain = short_medium()
    a, b = short_medium(counterfactuals=3), short_medium(counterfactuals=3)
    for name in ("observations", "actions", "rewards", "episode_lengths", "terminated",
                 "truncated"):
        np.testing.assert_array_equal(getattr(a, name), getattr(plain, name))
    for name in ("simulator_states", "counterfactual_actions",
                 "counterfactual_next_observations"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert plain.simulator_states is None and plain.counterfactual_actions is None
    n = a.num_transitions
    assert a.simulator_states.shape == (n + 2, 58)
    assert a.counterfactual_actions.shape == (n, 3, 3)
    assert a.counterfactual_next_observations.shape == (n, 3, 11)
    assert a.metadata["counterfactuals"] == 3
    assert a.metadata["counterfactual_noise"] == [0.2, 0.5]
    assert a.metadata["simulator_states"] is True
    # Another seed, other perturbations; the perturbed actions are in the box and differ
    # from the recorded ones, and so do the next states they lead to.
    other = collect("hopper", "medium", 2, seed=6, env_options={"max_episode_steps": 80},
                    counterfactuals=3)
    assert not np.array_equal(other.counterfactual_actions[:10], a.counterfactual_actions[:10])
    assert np.abs(a.counterfactual_actions).max() <= 1.0
    assert np.all(np.abs(a.counterfactual_actions - a.actions[:, None]).max(axis=2) > 1e-3)
    _, after = step_rows(a)
    assert np.all(np.abs(a.counterfactual_next_observations
                         - a.observations[after][:, None]).max(axis=2) > 0)


def test_an_episode_s_perturbations_come_from_its_own_seeded_stream():
    dataset = collect("hopper", "random", 3, seed=8, counterfactuals=2)
    for i in range(3):
        episode = dataset.episode(i)
        # Only the seed, the episode's index and its actions: not the other episodes.
        np.testing.assert_array_equal(
            episode["counterfactual_actions"],
            perturbed_actions(episode["actions"], 2, (0.2, 0.5), seed=8, episode=i))
    first = dataset.episode(0)["actions"]
    assert not np.array_equal(perturbed_actions(first, 2, (0.2, 0.5), seed=8, episode=1),
                              perturbed_actions(first, 2, (0.2, 0.5), seed=8, episode=0))


def test_a_counterfactual_without_noise_is_the_recorded_step():
    dataset = short_medium(counterfactuals=2, counterfactual_noise=(0.0, 0.0))
    _, after = step_rows(dataset)
    np.testing.assert_array_equal(dataset.counterfactual_actions,
                                  np.repeat(dataset.actions[:, None], 2, axis=1))
    np.testing.assert_array_equal(dataset.counterfactual_next_observations,
                                  np.repeat(dataset.observations[after][:, None], 2, axis=1))


def test_perturbations_have_the_asked_scale():
    actions = np.zeros((4000, 3), np.float32)
    perturbed = perturbed_actions(actions, 2, (0.1, 0.1), seed=0, episode=0)
    # sigma 0.1 of the width 2: a standard deviation of 0.2, hardly ever clipped.
    assert perturbed.shape == (4000, 2, 3) and perturbed.dtype == np.float32
    assert perturbed.std() == pytest.approx(0.2, rel=0.03)
    spread = perturbed_actions(actions, 1, (0.0, 0.15), seed=0, episode=0)
    # sigma ~ U(0, 0.15): E[sigma^2] = 0.15^2 / 3, so the std is 2 sqrt(0.0225 / 3).
    assert spread.std() == pytest.approx(2 * np.sqrt(0.0225 / 3), rel=0.03)


# ------------------------------------------------------------------ the dataset format
def test_save_and_load_keep_the_arrays_and_plain_files_still_load(tmp_path):
    dataset = collect("hopper", "random", 2, seed=1, counterfactuals=2)
    path = save_dataset(dataset, tmp_path / "cf.npz")
    loaded = load_dataset(path)
    for name in ("simulator_states", "counterfactual_actions",
                 "counterfactual_next_observations"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(dataset, name))
    assert loaded.simulator_states.dtype == np.float64
    assert loaded.counterfactual_next_observations.dtype == np.float32
    assert read_metadata(path)["counterfactuals"] == 2
    again = save_dataset(collect("hopper", "random", 2, seed=1, counterfactuals=2),
                         tmp_path / "again.npz")
    assert again.read_bytes() == path.read_bytes()
    plain = load_dataset(save_dataset(collect("hopper", "random", 2, seed=1),
                                      tmp_path / "plain.npz"))
    assert plain.simulator_states is None and plain.counterfactual_actions is None
    assert plain.counterfactual_count == 0 and loaded.counterfactual_count == 2


def test_validate_checks_the_shapes():
    dataset = collect("hopper", "random", 1, seed=1, counterfactuals=2)
    fields = dict(observations=dataset.observations, actions=dataset.actions,
                  rewards=dataset.rewards, episode_lengths=dataset.episode_lengths,
                  terminated=dataset.terminated, truncated=dataset.truncated)
    with pytest.raises(DatasetError, match="simulator_states"):
        EpisodeDataset(**fields, simulator_states=dataset.simulator_states[1:])
    with pytest.raises(DatasetError, match="come together"):
        EpisodeDataset(**fields, counterfactual_actions=dataset.counterfactual_actions)
    with pytest.raises(DatasetError, match="counterfactual_next_observations must be"):
        EpisodeDataset(**fields, counterfactual_actions=dataset.counterfactual_actions,
                       counterfactual_next_observations=dataset.counterfactual_next_observations[..., :5])
    with pytest.raises(DatasetError, match="K = 2"):
        EpisodeDataset(**fields, counterfactual_actions=dataset.counterfactual_actions,
                       counterfactual_next_observations=dataset.counterfactual_next_observations[:, :1])


def test_select_and_concatenate_carry_them_and_fill_the_others_rows_with_nan():
    with_cf = collect("hopper", "random", 3, seed=1, counterfactuals=2)
    plain = collect("hopper", "random", 2, seed=20)
    picked = with_cf.select([2, 0])
    np.testing.assert_array_equal(picked.episode(0)["counterfactual_actions"],
                                  with_cf.episode(2)["counterfactual_actions"])
    np.testing.assert_array_equal(picked.episode(1)["simulator_states"],
                                  with_cf.episode(0)["simulator_states"])
    assert with_cf.take_episodes(1).counterfactual_count == 2

    joined = concatenate([plain, with_cf])
    n_plain = plain.num_transitions
    assert np.isnan(joined.counterfactual_actions[:n_plain]).all()
    assert np.isnan(joined.counterfactual_next_observations[:n_plain]).all()
    assert np.isnan(joined.simulator_states[:len(plain.observations)]).all()
    np.testing.assert_array_equal(joined.counterfactual_next_observations[n_plain:],
                                  with_cf.counterfactual_next_observations)
    np.testing.assert_array_equal(joined.simulator_states[len(plain.observations):],
                                  with_cf.simulator_states)
    assert concatenate([plain, plain]).counterfactual_actions is None

    other_k = collect("hopper", "random", 1, seed=1, counterfactuals=3)
    with pytest.raises(DatasetError, match="disagree on K"):
        concatenate([with_cf, other_k])


def hand_built(terminated: bool, length: int = 3, k: int = 2) -> EpisodeDataset:
    """One episode of 2-D states whose counterfactual values name their step and k."""
    steps = np.arange(length, dtype=np.float32)
    cf_actions = steps[:, None, None] + 0.1 * np.arange(k)[None, :, None] + np.zeros((1, 1, 1))
    cf_next = 10 + steps[:, None, None] + 0.1 * np.arange(k)[None, :, None] + np.zeros((1, 1, 2))
    return EpisodeDataset(
        observations=np.arange(2 * (length + 1), dtype=np.float32).reshape(-1, 2),
        actions=steps[:, None], rewards=np.ones(length), episode_lengths=[length],
        terminated=[terminated], truncated=[not terminated],
        counterfactual_actions=cf_actions, counterfactual_next_observations=cf_next)


@pytest.mark.parametrize("absorbing", [False, True])
def test_transitions_align_the_counterfactuals_with_their_rows(absorbing):
    base = hand_built(False)
    plain = EpisodeDataset(base.observations, base.actions, base.rewards,
                           base.episode_lengths, base.terminated, base.truncated)
    data = concatenate([hand_built(True), plain, hand_built(False, length=2)])
    flat = data.transitions(absorbing=absorbing)
    rows = 3 + int(absorbing) + 3 + 2
    width = 2 + int(absorbing)
    assert flat.counterfactual_actions.shape == (rows, 2, 1)
    assert flat.counterfactual_next_observations.shape == (rows, 2, width)
    # Each row's counterfactuals are those of its step: the action's value names the step.
    real = ~np.isnan(flat.counterfactual_actions[:, 0, 0])
    np.testing.assert_array_equal(flat.counterfactual_actions[real, 0, 0], flat.actions[real, 0])
    np.testing.assert_allclose(flat.counterfactual_actions[real, 1, 0],
                               flat.actions[real, 0] + 0.1)
    np.testing.assert_allclose(flat.counterfactual_next_observations[real, :, 0],
                               flat.counterfactual_actions[real, :, 0] + 10)
    if absorbing:
        np.testing.assert_array_equal(flat.counterfactual_next_observations[real, :, -1], 0.0)
        assert flat.is_absorbing_row[3] and np.isnan(flat.counterfactual_actions[3]).all()
        assert np.isnan(flat.counterfactual_next_observations[3]).all()
    # Rows with counterfactuals: all but the terminal step, the absorbing row and the
    # episode that had none.
    expected = np.ones(rows, dtype=bool)
    start = 3 + int(absorbing)
    expected[2] = False  # s' terminal
    expected[3:start] = False  # the absorbing row
    expected[start:start + 3] = False  # the plain episode
    np.testing.assert_array_equal(flat.has_counterfactuals, expected)
    assert real.sum() == rows - 3 - int(absorbing)


def test_transitions_of_data_without_counterfactuals_have_none():
    flat = collect("hopper", "random", 1, seed=1).transitions(absorbing=True)
    assert flat.counterfactual_actions is None and flat.counterfactual_next_observations is None
    assert not flat.has_counterfactuals.any() and len(flat.has_counterfactuals) == len(flat)


def test_ensure_dataset_caches_counterfactual_data_in_a_file_of_its_own(_isolated_runs_dir):
    path = ensure_dataset("hopper", "random", episodes=2, counterfactuals=2)
    assert path.name == "random_cf2_2ep_seed0.npz"
    assert path == default_dataset_path("hopper", "random", 2, counterfactuals=2)
    stamp = path.stat().st_mtime_ns
    assert ensure_dataset("hopper", "random", episodes=2, counterfactuals=2) == path
    assert path.stat().st_mtime_ns == stamp
    plain = ensure_dataset("hopper", "random", episodes=2)
    assert plain != path and read_metadata(plain)["counterfactuals"] == 0
    assert default_dataset_path("hopper", "random", 2, simulator_states=True).name == \
        "random_states_2ep_seed0.npz"
    assert default_dataset_path("hopper", "random", 2, counterfactuals=4,
                                counterfactual_noise=(0.1, 0.3)).name == \
        "random_cf4_noise0.1-0.3_2ep_seed0.npz"


# ------------------------------------------------------------------ options and the CLI
@pytest.mark.parametrize("values, field", [
    ({"counterfactuals": -1}, "counterfactuals"),
    ({"counterfactuals": 65}, "counterfactuals"),
    ({"counterfactuals": 2, "counterfactual_noise": [0.5, 0.2]}, "counterfactual_noise"),
    ({"counterfactuals": 2, "counterfactual_noise": [-0.1, 0.2]}, "counterfactual_noise"),
    ({"counterfactuals": 2, "counterfactual_noise": [0.2]}, "counterfactual_noise"),
    ({"counterfactuals": 2, "counterfactual_noise": [0.2, 1.5]}, "counterfactual_noise"),
    ({"counterfactual_noise": [0.1, 0.2]}, "counterfactual_noise"),
])
def test_bad_counterfactual_options_name_their_field(values, field):
    with pytest.raises(OptionError) as error:
        from_dict(CollectOptions, {"task": "hopper", "quality": "medium", **values})
    assert error.value.field == field


def test_tasks_without_a_simulator_state_refuse_the_options(monkeypatch):
    spec = envs.get_spec("hopper")
    monkeypatch.setitem(registry._REGISTRY, "toy", registry.TaskSpec(
        name="toy", factory=spec.factory, obs_dim=11, act_dim=3, family="toy"))
    for name in ("counterfactuals", "simulator_states"):
        with pytest.raises(OptionError, match="not supported on toy") as error:
            CollectOptions(task="toy", quality="random", **{name: 2 if name[0] == "c" else True})
        assert error.value.field == name
    options = CollectOptions(task="hopper", quality="medium", counterfactuals=4,
                             counterfactual_noise=(0.1, 0.3))
    assert options.counterfactual_noise == (0.1, 0.3)


def test_cli_collects_counterfactuals_end_to_end(tmp_path, capsys):
    out = tmp_path / "cf.npz"
    assert main(["collect", "--task", "hopper", "--quality", "medium", "--episodes", "2",
                 "--max-episode-steps", "40", "--seed", "3", "--counterfactuals", "2",
                 "--counterfactual-noise", "0.1", "--counterfactual-noise", "0.3",
                 "--out", str(out)]) == 0
    dataset = load_dataset(out)
    assert dataset.counterfactual_actions.shape == (80, 2, 3)
    assert dataset.counterfactual_next_observations.shape == (80, 2, 11)
    assert dataset.metadata["counterfactual_noise"] == [0.1, 0.3]
    assert_replays_exactly(dataset)
    assert main(["collect", "--task", "hopper", "--quality", "random", "--episodes", "2",
                 "--simulator-states", "--out", str(tmp_path / "states.npz")]) == 0
    states = load_dataset(tmp_path / "states.npz")
    assert states.simulator_states is not None and states.counterfactual_actions is None


def test_cli_refuses_a_bad_noise_range_in_one_line(tmp_path):
    out = tmp_path / "bad.npz"
    result = subprocess.run([sys.executable, "-m", "reprdice.cli", "collect", "--task",
                             "hopper", "--quality", "random", "--episodes", "1",
                             "--counterfactuals", "2", "--counterfactual-noise", "0.5",
                             "--counterfactual-noise", "0.2", "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--counterfactual-noise" in lines[0]
    assert "Traceback" not in result.stderr and not out.exists()
