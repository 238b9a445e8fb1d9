import hashlib
import json

import numpy as np
import pytest

from reprdice.data import (DatasetError, EpisodeDataset, Normalizer, TransitionSampler,
                           concatenate, load_dataset, read_metadata, save_dataset)


def make_dataset(seed: int = 0) -> EpisodeDataset:
    rng = np.random.default_rng(seed)
    episodes = [
        # Ends by falling over: a true termination.
        {"observations": rng.normal(size=(4, 3)), "actions": rng.uniform(-1, 1, (3, 2)),
         "rewards": np.array([1.0, 2.0, 3.0]), "terminated": True, "truncated": False},
        # Ends at the time limit.
        {"observations": rng.normal(size=(3, 3)), "actions": rng.uniform(-1, 1, (2, 2)),
         "rewards": np.array([0.5, 0.5]), "terminated": False, "truncated": True},
    ]
    return EpisodeDataset.from_episodes(episodes, {"task": "toy", "source_policy": "test", "seed": seed})


def test_episode_structure_and_returns():
    d = make_dataset()
    assert d.num_episodes == 2 and d.num_transitions == 5
    assert len(d.observations) == 5 + 2  # T + 1 observations per episode
    np.testing.assert_allclose(d.episode_returns, [6.0, 1.0])
    ep = d.episode(1)
    assert ep["observations"].shape == (3, 3) and ep["truncated"] and not ep["terminated"]


def test_flat_view_without_absorbing_states():
    d = make_dataset()
    t = d.transitions()
    assert len(t) == 5 and t.observations.shape == (5, 3)
    # s' of row i is s of row i+1 inside an episode, and the last observation at the end.
    np.testing.assert_array_equal(t.next_observations[0], t.observations[1])
    np.testing.assert_array_equal(t.next_observations[2], d.episode(0)["observations"][-1])
    np.testing.assert_array_equal(t.terminals, [0, 0, 1, 0, 0])  # truncation is not terminal
    np.testing.assert_array_equal(t.initial_observations[1], d.episode(1)["observations"][0])


def test_absorbing_state_follows_a_true_termination_only():
    d = make_dataset()
    t = d.transitions(absorbing=True)
    # Terminated episode: 3 real rows + 1 absorbing->absorbing row; truncated: 2 rows.
    assert len(t) == 6 and t.observations.shape[1] == 4
    absorbing = np.array([0, 0, 0, 1], np.float32)
    np.testing.assert_array_equal(t.observations[:3, -1], 0.0)
    np.testing.assert_array_equal(t.next_observations[2], absorbing)  # terminal -> absorbing
    np.testing.assert_array_equal(t.observations[3], absorbing)       # absorbing loops
    np.testing.assert_array_equal(t.next_observations[3], absorbing)
    assert t.rewards[3] == 0.0 and np.all(np.abs(t.actions[3]) <= 1)
    np.testing.assert_array_equal(t.is_absorbing_row, [0, 0, 0, 1, 0, 0])
    # The truncated episode's last s' is its real last observation, never absorbing.
    np.testing.assert_array_equal(t.next_observations[5, :3], d.episode(1)["observations"][-1])
    assert t.next_observations[5, -1] == 0.0


def test_save_load_round_trip_and_deterministic_bytes(tmp_path):
    d = make_dataset()
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    save_dataset(d, a)
    save_dataset(make_dataset(), b)
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    loaded = load_dataset(a)
    for name in ("observations", "actions", "rewards", "episode_lengths", "terminated", "truncated"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(d, name))
    meta = read_metadata(a)
    assert meta["task"] == "toy" and meta["format_version"] == 1
    assert meta["episode_returns"] == [6.0, 1.0] and meta["num_episodes"] == 2


def test_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    d = make_dataset()
    target = tmp_path / "out.npz"

    def explode(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", explode)
    with pytest.raises(OSError):
        save_dataset(d, target)
    assert list(tmp_path.iterdir()) == []


def test_written_files_get_the_permissions_a_plain_write_would(tmp_path):
    # The temporary file behind an atomic write is owner-only; the file in place is not.
    import os

    from reprdice.data.io import atomic_write

    mask = os.umask(0o022)  # the process's umask, read by setting it and putting it back
    os.umask(mask)
    fresh = tmp_path / "fresh.npz"
    save_dataset(make_dataset(), fresh)
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~mask
    kept = tmp_path / "kept.json"
    kept.write_text("{}")
    kept.chmod(0o640)
    atomic_write(kept, lambda tmp: tmp.write_text('{"a": 1}'))
    assert kept.read_text() == '{"a": 1}' and kept.stat().st_mode & 0o777 == 0o640


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(rewards=np.array([1.0, 2.0])), "length mismatch: rewards"),
    (lambda d: d.update(observations=np.full((5, 3), np.nan)), "observations contain NaN"),
    (lambda d: d.update(actions=np.full((3, 2), np.inf)), "actions contain NaN or inf"),
])
def test_invalid_datasets_name_the_problem(mutate, message):
    ok = {"observations": np.zeros((5, 3)), "actions": np.zeros((3, 2)), "rewards": np.zeros(3),
          "episode_lengths": [2, 1], "terminated": [True, False], "truncated": [False, False]}
    mutate(ok)
    with pytest.raises(DatasetError, match=message):
        EpisodeDataset(**ok)


def test_load_rejects_foreign_and_broken_files(tmp_path):
    missing = tmp_path / "nope.npz"
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(missing)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, states=np.zeros(3))
    with pytest.raises(DatasetError, match="missing key"):
        load_dataset(foreign)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="not a readable .npz"):
        load_dataset(garbage)


def test_selection_of_expert_trajectories():
    d = make_dataset()
    one = d.take_episodes(1)
    assert one.num_episodes == 1 and one.num_transitions == 3
    assert one.metadata["selected_from"] == {"episodes": [0], "of": 2}
    picked = [d.take_episodes(1, np.random.default_rng(s)).episode_returns[0] for s in range(20)]
    assert set(picked) == {6.0, 1.0}  # a seeded draw reaches both episodes
    assert d.take_episodes(1, np.random.default_rng(3)).episode_returns[0] == \
        d.take_episodes(1, np.random.default_rng(3)).episode_returns[0]
    with pytest.raises(DatasetError, match="asked for 3 episodes"):
        d.take_episodes(3)
    both = concatenate([d, one])
    assert both.num_episodes == 3


def test_normalizer_statistics_and_absorbing_indicator():
    states = np.array([[1.0, 10.0, 0.0], [3.0, 10.0, 0.0], [0.0, 0.0, 1.0]], np.float32)
    norm = Normalizer.fit(states, absorbing=True)
    np.testing.assert_allclose(norm.mean, [2.0, 10.0, 0.0])
    np.testing.assert_allclose(norm.std, [1.0, 1e-3, 1.0])  # constant column floored
    np.testing.assert_allclose(norm(states)[:2, 0], [-1.0, 1.0])
    np.testing.assert_allclose(norm(states)[:, 2], [0.0, 0.0, 1.0])
    round_trip = Normalizer.from_state_dict(json.loads(json.dumps(norm.state_dict())))
    np.testing.assert_array_equal(round_trip.mean, norm.mean)


def test_sampler_is_seeded_and_resumable():
    t = make_dataset().transitions()
    norm = Normalizer.identity(3)
    a = TransitionSampler(t, norm, batch_size=4, seed=7)
    b = TransitionSampler(t, norm, batch_size=4, seed=7)
    first = a.sample()
    np.testing.assert_array_equal(first.actions.numpy(), b.sample().actions.numpy())
    state = a.state_dict()
    after = a.sample()
    b.load_state_dict(state)
    np.testing.assert_array_equal(after.observations.numpy(), b.sample().observations.numpy())
    only_first = TransitionSampler(t, norm, batch_size=50, seed=0, rows=np.array([0]))
    assert np.all(only_first.sample().actions.numpy() == t.actions[0])
