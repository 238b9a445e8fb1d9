"""Importers: demonstrations in formats users already hold, as reprdice EpisodeDatasets.

Every importer reads one source, checks it against the task it is meant for and returns an
:class:`~reprdice.data.dataset.EpisodeDataset` whose metadata says where it came from
(``task``, ``source_policy="imported"``, ``source_format``, ``source_path``, ``seed=None``).
Importing never writes a file; the caller saves the result with
:func:`~reprdice.data.io.save_dataset`, which is atomic. A source that cannot be used raises
one :class:`~reprdice.data.dataset.DatasetError` whose message names the file and the
problem: a missing key, arrays of different lengths, NaN or inf in an array, a feature count
that does not fit the task, a path that is not a readable file, an unknown format.

ValueDICE ``.npz`` (:func:`import_valuedice`)
    Flat transitions: ``states``, ``actions``, ``next_states``, ``dones`` and optionally
    ``rewards``. Episodes are rebuilt from the rows: one ends after row ``i`` when
    ``dones[i]`` is set or when ``next_states[i]`` is not ``states[i + 1]`` (the recording
    jumped to a new start state). The two states are compared exactly after conversion to
    float32, the precision reprdice stores, so a file that keeps ``states`` and
    ``next_states`` in different float widths is not split at every row. These files come
    from gym's old API, where ``done`` also fires at the time limit, so an episode that
    reached the task's ``max_episode_steps`` is *truncated* and only a shorter ``done``
    episode is *terminated*. An episode that stops without ``done`` (at a break or at the end
    of the file) is truncated if it reached the time limit and has neither flag otherwise.
    Without ``rewards`` the rewards are zeros (imitation does not need them) and the
    metadata says ``"rewards_available": false``.

D4RL HDF5 (:func:`import_d4rl`)
    Datasets ``observations``, ``actions``, ``rewards``, ``terminals``, ``timeouts`` and
    optionally ``next_observations``. An episode ends at a row whose ``terminals`` or
    ``timeouts`` is set. D4RL's reference ``sequence_dataset`` splits on ``timeouts`` only
    and so glues every terminated episode to the next one; we split on both. When
    ``next_observations`` is present it gives each episode's final observation, and an
    episode also ends where ``next_observations[i]`` is not ``observations[i + 1]``, for
    the same reason as in ValueDICE files. When it is absent the file has no state after
    the last action of an episode (``observations[end + 1]`` is already the next episode's
    start), so that last transition is dropped and its observation becomes the final one:
    every episode loses one step, an episode of one step is skipped, and an episode that
    ended by termination keeps neither flag, because its final observation is then the
    state *before* the terminal step and marking it terminated would move the termination
    one step early. The metadata counts ``dropped_transitions``, ``skipped_episodes`` and
    ``terminations_lost``. A row with both flags set counts as a termination. A trailing
    episode without a flag at the end of the file is kept with neither flag.

Minari (:func:`import_minari`)
    Read through the ``minari`` package, from disk only, never the network. A Minari dataset
    is a directory ``<root>/<dataset id>/`` with ``data/metadata.json`` (serialized
    observation and action spaces, counts, ``data_format``) and, for the default HDF5
    storage, ``data/main_data.hdf5`` with one group ``episode_<i>`` per episode holding
    ``observations`` (T + 1 rows), ``actions``, ``rewards``, ``terminations`` and
    ``truncations`` (T rows each). The source may be that dataset directory, its ``data``
    directory, one of the two files, or a dataset id of the local Minari store
    (``$MINARI_DATASETS_PATH``, default ``~/.minari/datasets``). Observations and actions
    must be flat (1-D) Box spaces; a Dict observation space is refused with a message saying
    so. A dataset that records the environment it was collected on (its env spec's id,
    kept as ``minari_env_id``) must name the task's own gymnasium environment (any version):
    HalfCheetah data is refused for walker2d although both have 17 and 6 features. An
    episode's flags are those of its last step (a termination wins when both are
    set); a flag set before the last step means the file is inconsistent and is refused.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from reprdice.data.dataset import DatasetError, EpisodeDataset
from reprdice.envs import TaskSpec, get_spec, names

IMPORT_FORMATS = ("valuedice", "d4rl", "minari")
"""Names accepted by :func:`import_dataset`."""

PathLike = str | os.PathLike

_VALUEDICE_KEYS = ("states", "actions", "next_states", "dones")
_D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
_MINARI_EPISODE_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")


def import_dataset(fmt: str, src: PathLike, task: str) -> EpisodeDataset:
    """Import ``src`` in format ``fmt`` (one of :data:`IMPORT_FORMATS`, any case) for ``task``."""
    importers: dict[str, Callable[[PathLike, str], EpisodeDataset]] = {
        "valuedice": import_valuedice,
        "d4rl": import_d4rl,
        "minari": import_minari,
    }
    importer = importers.get(str(fmt).strip().lower())
    if importer is None:
        raise DatasetError(f"unknown format {fmt!r}; known formats: {', '.join(IMPORT_FORMATS)}")
    return importer(src, task)


# ------------------------------------------------------------------------- ValueDICE
def import_valuedice(src: PathLike, task: str) -> EpisodeDataset:
    """Episodes rebuilt from a ValueDICE ``.npz`` of flat transitions (see module doc)."""
    spec = _task_spec(task)
    path = _existing_file(src)
    raw = _read_npz(path, required=_VALUEDICE_KEYS, optional=("rewards",))
    where = str(path)
    states = _matrix(where, "states", raw["states"])
    next_states = _matrix(where, "next_states", raw["next_states"])
    actions = _matrix(where, "actions", raw["actions"])
    dones = _vector(where, "dones", raw["dones"])
    rewards_available = "rewards" in raw
    columns = {"states": states, "actions": actions, "next_states": next_states, "dones": dones}
    if rewards_available:
        columns["rewards"] = _vector(where, "rewards", raw["rewards"])
    _same_length(where, columns)
    if len(actions) == 0:
        raise DatasetError(f"{where}: the file holds no transitions")
    _features(where, "states", states, spec.obs_dim, spec.name)
    _features(where, "next_states", next_states, spec.obs_dim, spec.name)
    _features(where, "actions", actions, spec.act_dim, spec.name)
    for name, array in columns.items():
        _finite(where, name, array)
    done = dones != 0
    rewards = columns["rewards"] if rewards_available else np.zeros(len(actions), np.float32)

    jumps = _state_breaks(states, next_states)
    episodes = []
    for start, end in _episode_bounds(done | jumps):
        length = end - start + 1
        # Old gym's done also fires at the time limit, so reaching it means truncation.
        at_limit = length >= spec.max_episode_steps
        episodes.append({
            "observations": np.concatenate([states[start:end + 1], next_states[end:end + 1]]),
            "actions": actions[start:end + 1],
            "rewards": rewards[start:end + 1],
            "terminated": bool(done[end]) and not at_limit,
            "truncated": at_limit,
        })
    meta = _metadata("valuedice", path, spec, rewards_available=rewards_available,
                     unflagged_breaks=int(np.sum(jumps & ~done)))
    return _build(where, episodes, meta)


# ------------------------------------------------------------------------------ D4RL
def import_d4rl(src: PathLike, task: str) -> EpisodeDataset:
    """Episodes of a D4RL HDF5 file, split at terminals or timeouts (see module doc)."""
    spec = _task_spec(task)
    path = _existing_file(src)
    raw = _read_hdf5(path, required=_D4RL_KEYS, optional=("next_observations",))
    where = str(path)
    observations = _matrix(where, "observations", raw["observations"])
    actions = _matrix(where, "actions", raw["actions"])
    columns = {
        "observations": observations,
        "actions": actions,
        "rewards": _vector(where, "rewards", raw["rewards"]),
        "terminals": _vector(where, "terminals", raw["terminals"]),
        "timeouts": _vector(where, "timeouts", raw["timeouts"]),
    }
    has_next = "next_observations" in raw
    if has_next:
        columns["next_observations"] = _matrix(where, "next_observations",
                                               raw["next_observations"])
    _same_length(where, columns)
    if len(actions) == 0:
        raise DatasetError(f"{where}: the file holds no transitions")
    _features(where, "observations", observations, spec.obs_dim, spec.name)
    _features(where, "actions", actions, spec.act_dim, spec.name)
    if has_next:
        _features(where, "next_observations", columns["next_observations"], spec.obs_dim,
                  spec.name)
    for name, array in columns.items():
        _finite(where, name, array)
    rewards = columns["rewards"]
    terminals = columns["terminals"] != 0
    timeouts = columns["timeouts"] != 0

    breaks = terminals | timeouts
    jumps = np.zeros_like(breaks)
    if has_next:
        next_observations = columns["next_observations"]
        jumps = _state_breaks(observations, next_observations)
    episodes = []
    dropped = skipped = lost = 0
    for start, end in _episode_bounds(breaks | jumps):
        terminal, timeout = bool(terminals[end]), bool(timeouts[end])
        if has_next:
            episodes.append({
                "observations": np.concatenate([observations[start:end + 1],
                                                next_observations[end:end + 1]]),
                "actions": actions[start:end + 1],
                "rewards": rewards[start:end + 1],
                "terminated": terminal,
                "truncated": timeout and not terminal,
            })
            continue
        # No state after the last action: drop that step, keep its observation as final.
        if end == start:
            skipped += 1
            continue
        dropped += 1
        lost += int(terminal)
        episodes.append({
            "observations": observations[start:end + 1],
            "actions": actions[start:end],
            "rewards": rewards[start:end],
            # The final observation is not the terminal state, so no termination is claimed.
            "terminated": False,
            "truncated": timeout and not terminal,
        })
    meta = _metadata("d4rl", path, spec, rewards_available=True,
                     next_observations_available=has_next, dropped_transitions=dropped,
                     skipped_episodes=skipped, terminations_lost=lost,
                     unflagged_breaks=int(np.sum(jumps & ~breaks)))
    return _build(where, episodes, meta)


# ---------------------------------------------------------------------------- Minari
def import_minari(src: PathLike, task: str) -> EpisodeDataset:
    """Episodes of a Minari dataset on local disk, read through ``minari`` (see module doc)."""
    spec = _task_spec(task)
    data_dir = _minari_data_dir(src)
    where = str(data_dir)
    # Imported here because minari pulls in PIL and its storage backends, which the other
    # importers (and every command that never imports Minari data) do not need.
    import minari

    try:
        dataset = minari.MinariDataset(data_dir)
    except Exception as error:  # minari reports bad files by assert, KeyError, ValueError...
        raise DatasetError(f"{where}: not a readable Minari dataset "
                           f"({type(error).__name__}: {error})") from None
    _flat_box(where, "observations", dataset.observation_space, spec.obs_dim, spec.name)
    _flat_box(where, "actions", dataset.action_space, spec.act_dim, spec.name)
    env_id = _minari_env_id(dataset)
    _check_env_id(where, env_id, spec)

    episodes = []
    try:
        for episode in dataset.iterate_episodes():
            episodes.append(_minari_episode(f"{where}: episode {episode.id}", episode, spec))
    except DatasetError:
        raise
    except Exception as error:  # a damaged episode group surfaces as KeyError, OSError...
        raise DatasetError(_minari_read_problem(data_dir, dataset, error)) from None
    if not episodes:
        raise DatasetError(f"{where}: the dataset holds no episodes")
    meta = _metadata("minari", data_dir, spec, rewards_available=True,
                     minari_dataset_id=str(dataset.id),
                     minari_version=str(dataset.minari_version), minari_env_id=env_id)
    return _build(where, episodes, meta)


def _minari_data_dir(src: PathLike) -> Path:
    """The directory holding ``metadata.json`` that ``src`` names (see module doc)."""
    path = Path(src)
    if path.is_file() and path.name in ("metadata.json", "main_data.hdf5"):
        path = path.parent
    if path.is_dir():
        for candidate in (path, path / "data"):
            if (candidate / "metadata.json").is_file():
                return candidate.resolve()
        raise DatasetError(f"{path}: not a Minari dataset directory "
                           "(no metadata.json in it or in its data/ folder)")
    if path.exists():
        raise DatasetError(f"{path}: not a Minari dataset directory")
    # Not a path: maybe a dataset id of the local store. minari's own lookup creates the
    # store's root directory, and importing must not write, so the path is built here.
    root = Path(os.environ.get("MINARI_DATASETS_PATH")
                or Path.home() / ".minari" / "datasets")
    local = root / str(src) / "data"
    if (local / "metadata.json").is_file():
        return local.resolve()
    raise DatasetError(f"{src}: no such Minari dataset directory, nor a dataset id in the "
                       f"local Minari store {root}")


def _minari_env_id(dataset: Any) -> str | None:
    """The id of the environment a Minari dataset was collected on, None if it records none."""
    try:
        env_spec = dataset.env_spec
    except Exception:  # a recorded spec that does not parse says nothing usable either
        return None
    return None if env_spec is None else str(env_spec.id)


def _env_name(env_id: str) -> str:
    # "Hopper-v5" -> "Hopper": the version may differ, the environment may not.
    from gymnasium.envs.registration import parse_env_id

    try:
        namespace, name, _ = parse_env_id(env_id)
    except Exception:
        return env_id
    return f"{namespace}/{name}" if namespace else name


def _check_env_id(where: str, env_id: str | None, spec: TaskSpec) -> None:
    """Refuse data recorded on another environment than ``spec``'s, even of the same sizes:
    on the task's own gymnasium environment (any version) it fits; a task of reprdice's
    own refuses data of an environment another task is built on."""
    if env_id is None:
        return
    name = _env_name(env_id)
    if spec.gym_id is not None and name == _env_name(spec.gym_id):
        return
    owners = [task for task in names() if get_spec(task).gym_id is not None
              and _env_name(get_spec(task).gym_id) == name]
    if spec.gym_id is None and not owners:
        return  # an environment no task is built on: nothing to compare with
    recorded = f"{env_id}" + (f" (task {owners[0]})" if owners else "")
    expected = f"{spec.gym_id}, the environment of task {spec.name}" if spec.gym_id else (
        f"task {spec.name}")
    raise DatasetError(f"{where}: the dataset was recorded on {recorded}, not on {expected}")


def _minari_episode(where: str, episode: Any, spec: TaskSpec) -> dict[str, Any]:
    observations = _matrix(where, "observations", episode.observations)
    actions = _matrix(where, "actions", episode.actions)
    rewards = _vector(where, "rewards", episode.rewards)
    terminations = _vector(where, "terminations", episode.terminations)
    truncations = _vector(where, "truncations", episode.truncations)
    steps = len(actions)
    if steps == 0:
        raise DatasetError(f"{where}: has no steps")
    expected = {"observations": steps + 1, "rewards": steps, "terminations": steps,
                "truncations": steps}
    arrays = {"observations": observations, "rewards": rewards,
              "terminations": terminations, "truncations": truncations}
    wrong = [f"{name} has {len(arrays[name])} rows" for name in expected
             if len(arrays[name]) != expected[name]]
    if wrong:
        raise DatasetError(f"{where}: length mismatch: actions has {steps} rows, "
                           f"{', '.join(wrong)} (expected T + 1 observations and T of "
                           "everything else)")
    _features(where, "observations", observations, spec.obs_dim, spec.name)
    _features(where, "actions", actions, spec.act_dim, spec.name)
    for name, array in (("actions", actions), *arrays.items()):
        _finite(where, name, array, unit="step")
    ended = (terminations != 0) | (truncations != 0)
    if np.any(ended[:-1]):
        first = int(np.flatnonzero(ended[:-1])[0])
        raise DatasetError(f"{where}: ends at step {first} (termination or truncation set) "
                           f"but goes on to step {steps - 1}")
    terminated = bool(terminations[-1] != 0)
    return {"observations": observations, "actions": actions, "rewards": rewards,
            "terminated": terminated, "truncated": bool(truncations[-1] != 0) and not terminated}


def _minari_read_problem(data_dir: Path, dataset: Any, error: Exception) -> str:
    """A message for a failed episode read, naming the missing group or key when it is one."""
    main = data_dir / "main_data.hdf5"
    if isinstance(error, KeyError) and main.is_file():
        try:
            with h5py.File(main, "r") as handle:
                for index in dataset.episode_indices:
                    group = f"episode_{int(index)}"
                    if group not in handle:
                        return f"{data_dir}: missing key {group} in {main.name}"
                    absent = [k for k in _MINARI_EPISODE_KEYS if k not in handle[group]]
                    if absent:
                        return f"{data_dir}: missing key(s) {', '.join(absent)} in {group}"
        except OSError:
            pass  # fall through to the generic message below
    return f"{data_dir}: cannot read the episodes ({type(error).__name__}: {error})"


def _flat_box(where: str, name: str, space: Any, expected: int, task: str) -> None:
    import gymnasium as gym

    if isinstance(space, gym.spaces.Dict):
        raise DatasetError(f"{where}: {name} are a Dict space with keys "
                           f"{', '.join(map(str, space.spaces))}; reprdice needs flat Box "
                           f"{name} (flatten them, e.g. with gymnasium's FlattenObservation, "
                           "before collecting)")
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise DatasetError(f"{where}: {name} space is {space}; reprdice needs a flat (1-D) Box")
    if space.shape[0] != expected:
        raise DatasetError(f"{where}: {name} have {space.shape[0]} features but task {task} "
                           f"expects {expected}")


# ------------------------------------------------------------------------- reading
def _read_npz(path: Path, required: Sequence[str],
              optional: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise DatasetError(f"{path}: not a readable .npz file ({error})") from None
    if not hasattr(archive, "files"):
        raise DatasetError(f"{path}: holds a single array, not an .npz archive of named arrays")
    with archive:
        _require(path, required, archive.files)
        try:
            return {k: archive[k] for k in (*required, *optional) if k in archive.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise DatasetError(f"{path}: an array cannot be read ({error})") from None


def _read_hdf5(path: Path, required: Sequence[str],
               optional: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        handle = h5py.File(path, "r")
    except OSError as error:
        raise DatasetError(f"{path}: not a readable HDF5 file ({error})") from None
    with handle:
        _require(path, required, list(handle.keys()))
        arrays = {}
        for key in (*required, *optional):
            if key not in handle:
                continue
            node = handle[key]
            if not isinstance(node, h5py.Dataset):
                raise DatasetError(f"{path}: {key} is an HDF5 group, not an array")
            try:
                arrays[key] = node[()]
            except OSError as error:
                raise DatasetError(f"{path}: {key} cannot be read ({error})") from None
        return arrays


def _require(path: Path, required: Sequence[str], present: Sequence[str]) -> None:
    missing = [k for k in required if k not in present]
    if missing:
        have = ", ".join(sorted(present)) or "nothing"
        raise DatasetError(f"{path}: missing key(s) {', '.join(missing)} (the file has {have})")


# ---------------------------------------------------------------------- validation
def _task_spec(task: str) -> TaskSpec:
    try:
        return get_spec(task)
    except ValueError as error:
        raise DatasetError(str(error)) from None


def _existing_file(src: PathLike) -> Path:
    path = Path(src)
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory, not a file")
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    return path


def _numeric(where: str, name: str, array: Any) -> np.ndarray:
    array = np.asarray(array)
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_):
        raise DatasetError(f"{where}: {name} is not numeric (dtype {array.dtype})")
    return array


def _matrix(where: str, name: str, array: Any) -> np.ndarray:
    array = _numeric(where, name, array)
    if array.ndim != 2:
        raise DatasetError(f"{where}: {name} must be a 2-D array (rows x features), "
                           f"got shape {array.shape}")
    return array.astype(np.float32, copy=False)


def _vector(where: str, name: str, array: Any) -> np.ndarray:
    array = _numeric(where, name, array)
    if array.ndim == 2 and array.shape[1] == 1:  # (N, 1) columns are common in the wild
        array = array[:, 0]
    if array.ndim != 1:
        raise DatasetError(f"{where}: {name} must be a 1-D array, got shape {array.shape}")
    return array.astype(np.float32, copy=False)


def _same_length(where: str, arrays: Mapping[str, np.ndarray]) -> None:
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{name} has {n} rows" for name, n in lengths.items())
        raise DatasetError(f"{where}: length mismatch: {listed}")


def _features(where: str, name: str, array: np.ndarray, expected: int, task: str) -> None:
    if array.shape[1] != expected:
        raise DatasetError(f"{where}: {name} have {array.shape[1]} features but task {task} "
                           f"expects {expected}")


def _finite(where: str, name: str, array: np.ndarray, unit: str = "row") -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        first = int(np.argwhere(bad)[0][0])
        raise DatasetError(f"{where}: {name} contain NaN or inf values (first at {unit} {first})")


# ----------------------------------------------------------------------- building
def _state_breaks(states: np.ndarray, next_states: np.ndarray) -> np.ndarray:
    """True at row ``i`` where ``next_states[i]`` is not ``states[i + 1]`` (both float32)."""
    jumps = np.zeros(len(states), dtype=bool)
    jumps[:-1] = np.any(next_states[:-1] != states[1:], axis=1)
    return jumps


def _episode_bounds(ends: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) rows, both inclusive, of the runs closed by ``ends`` and by the last row."""
    closes = np.asarray(ends, dtype=bool).copy()
    closes[-1] = True
    last = np.flatnonzero(closes)
    first = np.concatenate([[0], last[:-1] + 1])
    return list(zip(first.tolist(), last.tolist()))


def _metadata(fmt: str, path: Path, spec: TaskSpec, **extra: Any) -> dict[str, Any]:
    return {"task": spec.name, "source_policy": "imported", "source_format": fmt,
            "source_path": str(Path(path).resolve()), "seed": None, **extra}


def _build(where: str, episodes: list[dict[str, Any]], meta: dict[str, Any]) -> EpisodeDataset:
    try:
        return EpisodeDataset.from_episodes(episodes, meta)
    except DatasetError as error:
        raise DatasetError(f"{where}: {error}") from None
