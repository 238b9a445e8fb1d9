"""Importers of ValueDICE npz, D4RL HDF5 and Minari datasets: good files and each bad kind.

Every source is written by the test itself into ``tmp_path`` with a few rows for the hopper
task (11 observation features, 3 action features, time limit 1000 steps).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest

from reprdice.data import DatasetError, load_dataset, save_dataset
from reprdice.data.importers import (IMPORT_FORMATS, import_d4rl, import_dataset,
                                     import_minari, import_valuedice)
from reprdice.envs import get_spec

TASK = "hopper"
OBS, ACT = get_spec(TASK).obs_dim, get_spec(TASK).act_dim
LIMIT = get_spec(TASK).max_episode_steps


def _episode(rng: np.random.Generator, steps: int, obs_dim: int = OBS) -> dict[str, np.ndarray]:
    """One random episode: T + 1 observations, T actions and rewards."""
    return {
        "observations": rng.normal(size=(steps + 1, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(steps, ACT)).astype(np.float32),
        "rewards": rng.normal(size=steps).astype(np.float32),
    }


def _flat(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Episodes as flat (s, a, r, s') rows."""
    return {
        "states": np.concatenate([e["observations"][:-1] for e in episodes]),
        "next_states": np.concatenate([e["observations"][1:] for e in episodes]),
        "actions": np.concatenate([e["actions"] for e in episodes]),
        "rewards": np.concatenate([e["rewards"] for e in episodes]),
    }


def _ends(episodes: list[dict[str, np.ndarray]], flags: list[bool]) -> np.ndarray:
    """A per-row flag column set on the last row of the episodes whose flag is True."""
    column = np.zeros(sum(len(e["actions"]) for e in episodes), dtype=np.float32)
    ends = np.cumsum([len(e["actions"]) for e in episodes]) - 1
    column[ends[np.array(flags, dtype=bool)]] = 1.0
    return column


def _assert_episode(dataset, index: int, source: dict[str, np.ndarray], steps: int | None = None,
                    terminated: bool = False, truncated: bool = False) -> None:
    """Episode ``index`` equals ``source`` (cut to ``steps`` transitions when given)."""
    steps = len(source["actions"]) if steps is None else steps
    episode = dataset.episode(index)
    assert len(episode["actions"]) == steps
    assert len(episode["observations"]) == steps + 1
    np.testing.assert_array_equal(episode["observations"], source["observations"][:steps + 1])
    np.testing.assert_array_equal(episode["actions"], source["actions"][:steps])
    np.testing.assert_array_equal(episode["rewards"], source["rewards"][:steps])
    assert dataset.episode_returns[index] == pytest.approx(float(source["rewards"][:steps].sum()),
                                                           rel=1e-5)
    assert episode["terminated"] is terminated
    assert episode["truncated"] is truncated


def _common_metadata(dataset, fmt: str, path: Path) -> None:
    meta = dataset.metadata
    assert meta["task"] == TASK
    assert meta["source_policy"] == "imported"
    assert meta["source_format"] == fmt
    assert meta["source_path"] == str(Path(path).resolve())
    assert meta["seed"] is None


# ----------------------------------------------------------------------- ValueDICE
def _valuedice_file(tmp_path: Path, arrays: dict[str, np.ndarray], name: str = "vd.npz") -> Path:
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def _valuedice_sample(rng: np.random.Generator):
    """Terminated (5), time-limit done (1000), break without done (4), trailing (3)."""
    episodes = [_episode(rng, 5), _episode(rng, LIMIT), _episode(rng, 4), _episode(rng, 3)]
    arrays = _flat(episodes)
    arrays["dones"] = _ends(episodes, [True, True, False, False])
    return episodes, arrays


def test_valuedice_good_file(tmp_path):
    episodes, arrays = _valuedice_sample(np.random.default_rng(0))
    path = _valuedice_file(tmp_path, arrays)
    dataset = import_valuedice(path, TASK)
    assert dataset.episode_lengths.tolist() == [5, LIMIT, 4, 3]
    _assert_episode(dataset, 0, episodes[0], terminated=True)
    _assert_episode(dataset, 1, episodes[1], truncated=True)
    _assert_episode(dataset, 2, episodes[2])
    _assert_episode(dataset, 3, episodes[3])
    _common_metadata(dataset, "valuedice", path)
    assert dataset.metadata["rewards_available"] is True
    assert dataset.metadata["unflagged_breaks"] == 1


def test_valuedice_trailing_episode_at_time_limit_is_truncated(tmp_path):
    rng = np.random.default_rng(1)
    episodes = [_episode(rng, 2), _episode(rng, LIMIT)]
    arrays = _flat(episodes)
    arrays["dones"] = _ends(episodes, [True, False])[:, None]  # (N, 1) column accepted
    dataset = import_valuedice(_valuedice_file(tmp_path, arrays), TASK)
    _assert_episode(dataset, 0, episodes[0], terminated=True)
    _assert_episode(dataset, 1, episodes[1], truncated=True)


def test_valuedice_without_rewards(tmp_path):
    rng = np.random.default_rng(2)
    episodes = [_episode(rng, 3), _episode(rng, 2)]
    arrays = _flat(episodes)
    arrays["dones"] = _ends(episodes, [True, True])
    del arrays["rewards"]
    dataset = import_valuedice(_valuedice_file(tmp_path, arrays), TASK)
    assert dataset.episode_lengths.tolist() == [3, 2]
    assert np.all(dataset.rewards == 0)
    assert dataset.metadata["rewards_available"] is False
    assert dataset.terminated.tolist() == [True, True]


def test_valuedice_mixed_float_widths_do_not_split(tmp_path):
    rng = np.random.default_rng(3)
    episodes = [_episode(rng, 6)]
    arrays = _flat(episodes)
    arrays["dones"] = _ends(episodes, [True])
    arrays["next_states"] = arrays["next_states"].astype(np.float64)
    dataset = import_valuedice(_valuedice_file(tmp_path, arrays), TASK)
    assert dataset.episode_lengths.tolist() == [6]


def _good_valuedice_arrays() -> dict[str, np.ndarray]:
    return _valuedice_sample(np.random.default_rng(4))[1]


@pytest.mark.parametrize("change, message", [
    (lambda a: a.pop("next_states"), "missing key(s) next_states"),
    (lambda a: a.update(actions=a["actions"][:-1]), "length mismatch"),
    (lambda a: a["states"].__setitem__((3, 2), np.nan), "states contain NaN or inf"),
    (lambda a: a["rewards"].__setitem__(7, np.inf), "rewards contain NaN or inf"),
    (lambda a: a.update(states=np.pad(a["states"], ((0, 0), (0, 1)))),
     "states have 12 features but task hopper expects 11"),
    (lambda a: a.update(actions=a["actions"][:, :2]),
     "actions have 2 features but task hopper expects 3"),
    (lambda a: a.update(dones=np.ones((len(a["dones"]), 2))), "dones must be a 1-D array"),
])
def test_valuedice_bad_file(tmp_path, change, message):
    arrays = _good_valuedice_arrays()
    change(arrays)
    path = _valuedice_file(tmp_path, arrays)
    with pytest.raises(DatasetError) as error:
        import_valuedice(path, TASK)
    assert message in str(error.value)
    assert str(path) in str(error.value)


def test_valuedice_length_mismatch_names_arrays_and_lengths(tmp_path):
    arrays = _good_valuedice_arrays()
    arrays["actions"] = arrays["actions"][:-1]
    n = len(arrays["states"])
    with pytest.raises(DatasetError, match=rf"states has {n} rows, actions has {n - 1} rows"):
        import_valuedice(_valuedice_file(tmp_path, arrays), TASK)


def test_valuedice_not_a_file(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        import_valuedice(tmp_path / "absent.npz", TASK)
    with pytest.raises(DatasetError, match="is a directory"):
        import_valuedice(tmp_path, TASK)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive")
    with pytest.raises(DatasetError, match="not a readable .npz file"):
        import_valuedice(garbage, TASK)
    single = tmp_path / "single.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(DatasetError, match="not an .npz archive"):
        import_valuedice(single, TASK)


# ---------------------------------------------------------------------------- D4RL
def _d4rl_file(tmp_path: Path, arrays: dict[str, np.ndarray], name: str = "d4rl.hdf5") -> Path:
    path = tmp_path / name
    with h5py.File(path, "w") as handle:
        for key, value in arrays.items():
            handle.create_dataset(key, data=value)
        handle.create_group("infos")  # real D4RL files carry extra groups; they are ignored
    return path


def _d4rl_sample(rng: np.random.Generator, with_next: bool = True):
    """Terminal (5 steps), timeout (6 steps), trailing episode without a flag (3 steps)."""
    episodes = [_episode(rng, 5), _episode(rng, 6), _episode(rng, 3)]
    flat = _flat(episodes)
    arrays = {
        "observations": flat["states"],
        "actions": flat["actions"],
        "rewards": flat["rewards"],
        "terminals": _ends(episodes, [True, False, False]).astype(bool),
        "timeouts": _ends(episodes, [False, True, False]).astype(bool),
    }
    if with_next:
        arrays["next_observations"] = flat["next_states"]
    return episodes, arrays


def test_d4rl_good_file_with_next_observations(tmp_path):
    episodes, arrays = _d4rl_sample(np.random.default_rng(10))
    path = _d4rl_file(tmp_path, arrays)
    dataset = import_d4rl(path, TASK)
    assert dataset.episode_lengths.tolist() == [5, 6, 3]
    _assert_episode(dataset, 0, episodes[0], terminated=True)
    _assert_episode(dataset, 1, episodes[1], truncated=True)
    _assert_episode(dataset, 2, episodes[2])
    _common_metadata(dataset, "d4rl", path)
    assert dataset.metadata["next_observations_available"] is True
    assert dataset.metadata["dropped_transitions"] == 0


def test_d4rl_without_next_observations_drops_last_transition(tmp_path):
    episodes, arrays = _d4rl_sample(np.random.default_rng(11), with_next=False)
    dataset = import_d4rl(_d4rl_file(tmp_path, arrays), TASK)
    assert dataset.episode_lengths.tolist() == [4, 5, 2]
    # The terminated episode's final observation is the state before the terminal step,
    # so it keeps no termination; the timeout still marks a truncation.
    _assert_episode(dataset, 0, episodes[0], steps=4)
    _assert_episode(dataset, 1, episodes[1], steps=5, truncated=True)
    _assert_episode(dataset, 2, episodes[2], steps=2)
    meta = dataset.metadata
    assert meta["next_observations_available"] is False
    assert (meta["dropped_transitions"], meta["terminations_lost"]) == (3, 1)


def test_d4rl_splits_on_terminals_and_skips_one_step_episodes(tmp_path):
    rng = np.random.default_rng(12)
    episodes = [_episode(rng, 1), _episode(rng, 4)]
    flat = _flat(episodes)
    # Both flags on one row count as termination; D4RL's own code would not split here.
    ends = _ends(episodes, [True, True]).astype(bool)
    arrays = {"observations": flat["states"], "actions": flat["actions"],
              "rewards": flat["rewards"], "terminals": ends, "timeouts": ends}
    dataset = import_d4rl(_d4rl_file(tmp_path, {**arrays, "next_observations":
                                                flat["next_states"]}), TASK)
    assert dataset.episode_lengths.tolist() == [1, 4]
    assert dataset.terminated.tolist() == [True, True]
    assert dataset.truncated.tolist() == [False, False]
    without = import_d4rl(_d4rl_file(tmp_path, arrays, "plain.hdf5"), TASK)
    assert without.episode_lengths.tolist() == [3]
    assert without.metadata["skipped_episodes"] == 1


def test_d4rl_splits_where_next_observation_jumps(tmp_path):
    rng = np.random.default_rng(13)
    episodes = [_episode(rng, 3), _episode(rng, 2)]
    flat = _flat(episodes)
    arrays = {"observations": flat["states"], "actions": flat["actions"],
              "rewards": flat["rewards"], "next_observations": flat["next_states"],
              "terminals": np.zeros(5, bool), "timeouts": np.zeros(5, bool)}
    dataset = import_d4rl(_d4rl_file(tmp_path, arrays), TASK)
    assert dataset.episode_lengths.tolist() == [3, 2]
    _assert_episode(dataset, 0, episodes[0])
    assert dataset.metadata["unflagged_breaks"] == 1


def _good_d4rl_arrays() -> dict[str, np.ndarray]:
    return _d4rl_sample(np.random.default_rng(14))[1]


@pytest.mark.parametrize("change, message", [
    (lambda a: a.pop("timeouts"), "missing key(s) timeouts"),
    (lambda a: a.update(rewards=a["rewards"][:-2]), "length mismatch"),
    (lambda a: a["observations"].__setitem__((0, 0), np.nan), "observations contain NaN"),
    (lambda a: a["next_observations"].__setitem__((4, 1), -np.inf),
     "next_observations contain NaN or inf"),
    (lambda a: a.update(observations=np.pad(a["observations"], ((0, 0), (0, 1)))),
     "observations have 12 features but task hopper expects 11"),
    (lambda a: a.update(actions=np.pad(a["actions"], ((0, 0), (0, 1)))),
     "actions have 4 features but task hopper expects 3"),
])
def test_d4rl_bad_file(tmp_path, change, message):
    arrays = _good_d4rl_arrays()
    change(arrays)
    path = _d4rl_file(tmp_path, arrays)
    with pytest.raises(DatasetError) as error:
        import_d4rl(path, TASK)
    assert message in str(error.value)
    assert str(path) in str(error.value)


def test_d4rl_not_a_file(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        import_d4rl(tmp_path / "absent.hdf5", TASK)
    garbage = tmp_path / "garbage.hdf5"
    garbage.write_bytes(b"not hdf5 at all")
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        import_d4rl(garbage, TASK)


def test_d4rl_group_instead_of_array(tmp_path):
    arrays = _good_d4rl_arrays()
    rewards = arrays.pop("rewards")
    path = _d4rl_file(tmp_path, arrays)
    with h5py.File(path, "a") as handle:
        handle.create_group("rewards").create_dataset("value", data=rewards)
    with pytest.raises(DatasetError, match="rewards is an HDF5 group"):
        import_d4rl(path, TASK)


# --------------------------------------------------------------------------- Minari
def _minari_dataset(root: Path, monkeypatch, episodes: list[dict],
                    ends: list[tuple[bool, bool]], dataset_id: str = "reprdice-test-v0",
                    observation_space: gym.Space | None = None, action_dim: int = ACT,
                    env: str | None = None) -> Path:
    """Write a Minari dataset under ``root`` with minari's own jax-free writer.

    ``create_dataset_from_buffers`` only needs jax when buffers are filled step by step
    (``EpisodeBuffer.add_step_data``); whole-episode buffers go straight to the storage.
    """
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    buffers = []
    for episode, (terminated, truncated) in zip(episodes, ends):
        steps = len(episode["rewards"])
        terminations = np.zeros(steps, bool)
        truncations = np.zeros(steps, bool)
        terminations[-1], truncations[-1] = terminated, truncated
        buffers.append(EpisodeBuffer(observations=episode["observations"],
                                     actions=episode["actions"], rewards=episode["rewards"],
                                     terminations=terminations, truncations=truncations))
    if observation_space is None:
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minari warns about missing author, env spec, ...
        minari.create_dataset_from_buffers(
            dataset_id, buffers, env=gym.spec(env) if env else None,
            observation_space=observation_space,
            action_space=gym.spaces.Box(-1, 1, (action_dim,), np.float32))
    return root / dataset_id


def _minari_sample(tmp_path: Path, monkeypatch, **kwargs):
    rng = np.random.default_rng(20)
    episodes = [_episode(rng, 5), _episode(rng, 4), _episode(rng, 3)]
    ends = [(True, False), (False, True), (False, False)]
    return episodes, _minari_dataset(tmp_path / "store", monkeypatch, episodes, ends, **kwargs)


def test_minari_good_dataset(tmp_path, monkeypatch):
    episodes, directory = _minari_sample(tmp_path, monkeypatch)
    dataset = import_minari(directory, TASK)
    assert dataset.episode_lengths.tolist() == [5, 4, 3]
    _assert_episode(dataset, 0, episodes[0], terminated=True)
    _assert_episode(dataset, 1, episodes[1], truncated=True)
    _assert_episode(dataset, 2, episodes[2])
    _common_metadata(dataset, "minari", directory / "data")
    assert dataset.metadata["minari_dataset_id"] == "reprdice-test-v0"


def test_minari_accepts_data_dir_files_and_local_ids(tmp_path, monkeypatch):
    _, directory = _minari_sample(tmp_path, monkeypatch)
    reference = import_minari(directory, TASK)
    for src in (directory / "data", directory / "data" / "main_data.hdf5",
                str(directory / "data" / "metadata.json"), "reprdice-test-v0"):
        np.testing.assert_array_equal(import_minari(src, TASK).observations,
                                      reference.observations)


def test_minari_both_flags_count_as_termination(tmp_path, monkeypatch):
    rng = np.random.default_rng(21)
    directory = _minari_dataset(tmp_path, monkeypatch, [_episode(rng, 2)], [(True, True)])
    dataset = import_minari(directory, TASK)
    assert (dataset.terminated.tolist(), dataset.truncated.tolist()) == ([True], [False])


def test_minari_dict_observations_are_refused(tmp_path, monkeypatch):
    rng = np.random.default_rng(22)
    episode = _episode(rng, 3)
    episode["observations"] = {"position": episode["observations"][:, :5],
                               "velocity": episode["observations"][:, 5:]}
    space = gym.spaces.Dict({"position": gym.spaces.Box(-np.inf, np.inf, (5,), np.float32),
                             "velocity": gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)})
    directory = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)],
                                observation_space=space)
    with pytest.raises(DatasetError, match="observations are a Dict space.*flat Box"):
        import_minari(directory, TASK)


def test_minari_missing_key(tmp_path, monkeypatch):
    _, directory = _minari_sample(tmp_path, monkeypatch)
    with h5py.File(directory / "data" / "main_data.hdf5", "a") as handle:
        del handle["episode_1"]["rewards"]
    with pytest.raises(DatasetError, match=r"missing key\(s\) rewards in episode_1"):
        import_minari(directory, TASK)


def test_minari_length_mismatch(tmp_path, monkeypatch):
    rng = np.random.default_rng(23)
    episode = _episode(rng, 4)
    episode["observations"] = episode["observations"][:-1]  # T instead of T + 1
    directory = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)])
    with pytest.raises(DatasetError,
                       match="episode 0: length mismatch: actions has 4 rows, observations has 4"):
        import_minari(directory, TASK)


def test_minari_nan(tmp_path, monkeypatch):
    rng = np.random.default_rng(24)
    episode = _episode(rng, 4)
    episode["rewards"][2] = np.nan
    directory = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)])
    with pytest.raises(DatasetError, match="episode 0: rewards contain NaN or inf values "
                                           r"\(first at step 2\)"):
        import_minari(directory, TASK)


def test_minari_wrong_sizes(tmp_path, monkeypatch):
    rng = np.random.default_rng(25)
    episode = _episode(rng, 3, obs_dim=12)
    space = gym.spaces.Box(-np.inf, np.inf, (12,), np.float32)
    directory = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)],
                                observation_space=space)
    with pytest.raises(DatasetError, match="observations have 12 features but task hopper "
                                           "expects 11"):
        import_minari(directory, TASK)
    episode = _episode(rng, 3)
    episode["actions"] = np.pad(episode["actions"], ((0, 0), (0, 1)))
    other = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)],
                            dataset_id="other-v0", action_dim=ACT + 1)
    with pytest.raises(DatasetError, match="actions have 4 features but task hopper "
                                           "expects 3"):
        import_minari(other, TASK)


def test_minari_flag_before_last_step(tmp_path, monkeypatch):
    _, directory = _minari_sample(tmp_path, monkeypatch)
    with h5py.File(directory / "data" / "main_data.hdf5", "a") as handle:
        handle["episode_0"]["terminations"][1] = True
    with pytest.raises(DatasetError, match="episode 0: ends at step 1"):
        import_minari(directory, TASK)


def test_minari_not_a_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "store"))
    with pytest.raises(DatasetError, match="no such Minari dataset directory"):
        import_minari(tmp_path / "absent", TASK)
    assert not (tmp_path / "store").exists()  # looking up an id wrote nothing
    with pytest.raises(DatasetError, match="not a Minari dataset directory"):
        import_minari(tmp_path, TASK)
    stray = tmp_path / "stray.txt"
    stray.write_text("hello")
    with pytest.raises(DatasetError, match="not a Minari dataset directory"):
        import_minari(stray, TASK)
    broken = tmp_path / "broken" / "data"
    broken.mkdir(parents=True)
    (broken / "metadata.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not a readable Minari dataset"):
        import_minari(broken.parent, TASK)


# ------------------------------------------------------------------- common surface
def _source(fmt: str, tmp_path: Path, monkeypatch) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    if fmt == "valuedice":
        return _valuedice_file(tmp_path, _good_valuedice_arrays())
    if fmt == "d4rl":
        return _d4rl_file(tmp_path, _good_d4rl_arrays())
    return _minari_sample(tmp_path, monkeypatch)[1]


@pytest.mark.parametrize("fmt", IMPORT_FORMATS)
def test_round_trip_through_save_and_load(tmp_path, monkeypatch, fmt):
    dataset = import_dataset(fmt.upper(), _source(fmt, tmp_path, monkeypatch), TASK)
    assert dataset.metadata["source_format"] == fmt
    saved = save_dataset(dataset, tmp_path / "out" / "imported.npz")
    loaded = load_dataset(saved)
    for name in ("observations", "actions", "rewards", "episode_lengths", "terminated",
                 "truncated"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(dataset, name))
    assert loaded.metadata == dataset.metadata


def test_importing_writes_nothing(tmp_path, monkeypatch):
    sources = {fmt: _source(fmt, tmp_path / fmt, monkeypatch) for fmt in IMPORT_FORMATS}
    before = sorted(p for p in tmp_path.rglob("*"))
    for fmt, src in sources.items():
        import_dataset(fmt, src, TASK)
    assert sorted(p for p in tmp_path.rglob("*")) == before


def test_unknown_format_and_task(tmp_path):
    path = _valuedice_file(tmp_path, _good_valuedice_arrays())
    with pytest.raises(DatasetError, match="unknown format 'pickle'; known formats: valuedice"):
        import_dataset("pickle", path, TASK)
    with pytest.raises(DatasetError, match="unknown task 'pong'"):
        import_dataset("valuedice", path, "pong")


def test_minari_data_of_another_environment_with_the_same_sizes_is_refused(tmp_path, monkeypatch):
    # HalfCheetah and Walker2d both have 17 observation and 6 action features.
    assert (get_spec("halfcheetah").obs_dim, get_spec("halfcheetah").act_dim) == (
        get_spec("walker2d").obs_dim, get_spec("walker2d").act_dim) == (17, 6)
    rng = np.random.default_rng(26)
    episode = _episode(rng, 3, obs_dim=17)
    episode["actions"] = rng.uniform(-1, 1, size=(3, 6)).astype(np.float32)
    space = gym.spaces.Box(-np.inf, np.inf, (17,), np.float32)
    walker = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)],
                             dataset_id="walker-v0", observation_space=space, action_dim=6,
                             env="Walker2d-v5")
    with pytest.raises(DatasetError, match="recorded on Walker2d-v5 \\(task walker2d\\), not on "
                                           "HalfCheetah-v5, the environment of task halfcheetah"):
        import_minari(walker, "halfcheetah")
    # On its own task it imports, with the environment it recorded; so does another version
    # of the same environment, and data that records none (the other tests' datasets).
    dataset = import_minari(walker, "walker2d")
    assert dataset.metadata["minari_env_id"] == "Walker2d-v5"
    older = _minari_dataset(tmp_path, monkeypatch, [episode], [(True, False)],
                            dataset_id="walker-old-v0", observation_space=space, action_dim=6,
                            env="Walker2d-v4")
    assert import_minari(older, "walker2d").metadata["minari_env_id"] == "Walker2d-v4"
    _, unrecorded = _minari_sample(tmp_path, monkeypatch)
    assert import_minari(unrecorded, TASK).metadata["minari_env_id"] is None
