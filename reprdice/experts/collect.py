"""Dataset generation from the shipped policies, deterministic from a seed.

Episode ``i`` starts from ``reset(seed=seed + i)``; the medium policy samples its actions
(as D4RL's medium datasets do) from one generator seeded with ``seed``; the expert acts with
its mean action, the behaviour the manifest scores (``actions="sampled"`` records samples of
its Gaussian instead, a stochastic expert's demonstrations). Same arguments, same bytes on
disk.
Default datasets (40 expert, 160 medium, 40 random episodes, seed 0; for the Go2 tasks
the sizes of :data:`reprdice.envs.go2.DATA_EPISODES`) are generated into
``runs/datasets/<task>/`` the first time something needs them and reused afterwards, as
long as the policy weights they came from and the task's observation size are unchanged.
Environment options (the Go2's ``dynamics``) are recorded in the metadata, and a
``dynamics`` option names the file.

Data from the simulator can carry more than the episodes: ``simulator_states=True`` keeps
the simulator state at every observation row, and ``counterfactuals=K`` (which implies it)
adds, for every step, K perturbed actions ``clip(a + sigma 2 eps, -1, 1)`` (eps ~ N(0, I),
sigma ~ U(low, high) per draw, a share of the action box's width 2) and the next
observation the simulator gives from the step's recorded state under each of them
(:func:`add_counterfactuals`, through :mod:`reprdice.envs.replay`). The perturbations come
from a generator of their own, seeded by the collection seed and the episode's index, so
the episodes are those collected without them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reprdice import envs
from reprdice.data import EpisodeDataset, load_dataset, read_metadata, save_dataset
from reprdice.data.dataset import DatasetError
from reprdice.envs.replay import Replayer
from reprdice.evaluation.episodes import run_episodes
from reprdice.experts import QUALITIES, load_policy, weights_path
from reprdice.paths import datasets_dir

DEFAULT_EPISODES = {"expert": 40, "medium": 160, "random": 40}
# Actions the policy of each quality takes while collecting.
DETERMINISTIC = {"expert": True, "medium": False, "random": False}
ACTION_MODES = ("mean", "sampled")
COUNTERFACTUAL_NOISE = (0.2, 0.5)
"""Default range of a perturbation's standard deviation, as a share of the action width 2."""
_COUNTERFACTUAL_STREAM = 0x6366
"""Spawn key of the perturbations' generators: a stream apart from everything the episodes
draw (their resets, the policy's torch generator)."""


def uses_mean_actions(task: str, quality: str, actions: str | None = None) -> bool:
    """Whether ``quality`` data on ``task`` records mean actions; ``actions`` overrides.

    Only the shipped MuJoCo actors have both: uniform random actions have no mean, and the
    Go2 controllers are fixed (the stock one) or carry their own noise (the medium one).
    """
    if actions is None:
        return DETERMINISTIC[quality]
    if actions not in ACTION_MODES:
        raise ValueError(f"unknown actions {actions!r}; choose from {', '.join(ACTION_MODES)}")
    if quality == "random" or envs.get_spec(task).family == "go2":
        raise ValueError(f"--actions applies to the expert and medium actors of the MuJoCo "
                         f"tasks, not to {quality} data on {task}")
    return actions == "mean"


def policy_fingerprint(task: str, quality: str) -> str:
    """sha256 of the weights a dataset was generated from ('uniform' for random)."""
    if quality == "random":
        return "uniform"
    return hashlib.sha256(weights_path(task, quality).read_bytes()).hexdigest()


def default_episodes(task: str, quality: str) -> int:
    """How many episodes a default dataset of ``quality`` holds for ``task``."""
    if envs.get_spec(task).family == "go2":
        from reprdice.envs.go2 import DATA_EPISODES
        return DATA_EPISODES[quality]
    return DEFAULT_EPISODES[quality]


def collection_options(task: str, quality: str,
                       env_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The environment options ``quality`` data is collected with (the caller's win)."""
    options: dict[str, Any] = {}
    if envs.get_spec(task).family == "go2":
        from reprdice.envs.go2 import QUALITY_OPTIONS
        options.update(QUALITY_OPTIONS.get(quality, {}))
    return {**options, **(env_options or {})}


def check_counterfactual_noise(noise: tuple[float, float]) -> None:
    """A ValueError unless ``noise`` is (low, high) with 0 <= low <= high <= 1."""
    if len(noise) != 2:
        raise ValueError(f"needs two numbers (low, high), got {tuple(noise)}")
    low, high = noise
    if not 0.0 <= low <= high <= 1.0:
        raise ValueError(f"needs 0 <= low <= high <= 1 (a share of the action width 2), "
                         f"got ({low:g}, {high:g})")


def perturbed_actions(actions: np.ndarray, count: int, noise: tuple[float, float],
                      seed: int, episode: int) -> np.ndarray:
    """``count`` perturbations of each of one episode's ``actions`` (T, act_dim):
    (T, count, act_dim) float32 ``clip(a + sigma 2 eps, -1, 1)``, eps ~ N(0, I) and
    sigma ~ U(noise) per draw, from the generator of (``seed``, ``episode``)."""
    check_counterfactual_noise(noise)
    rng = np.random.default_rng(np.random.SeedSequence(
        seed, spawn_key=(_COUNTERFACTUAL_STREAM, episode)))
    steps, act_dim = actions.shape
    sigma = rng.uniform(noise[0], noise[1], size=(steps, count, 1))
    eps = rng.standard_normal((steps, count, act_dim))
    perturbed = np.asarray(actions, np.float64)[:, None, :] + sigma * 2.0 * eps
    return np.clip(perturbed, -1.0, 1.0).astype(np.float32)


def add_counterfactuals(dataset: EpisodeDataset, count: int,
                        noise: tuple[float, float] = COUNTERFACTUAL_NOISE,
                        seed: int | None = None, threads: int | None = None,
                        progress: bool = False) -> EpisodeDataset:
    """``dataset`` with ``count`` counterfactuals per step: perturbed actions
    (:func:`perturbed_actions`) and the next observations the simulator gives under them
    from the step's recorded simulator state. The dataset needs its simulator states and
    the task and environment options in its metadata (as :func:`collect` records them);
    ``seed`` defaults to the metadata's."""
    if count < 1:
        raise ValueError(f"counterfactuals must be at least 1, got {count}")
    check_counterfactual_noise(noise)
    states = dataset.simulator_states
    if states is None:
        raise DatasetError("counterfactuals need the simulator states of every step; this "
                           "dataset has none")
    task = dataset.metadata.get("task")
    if task is None:
        raise DatasetError("counterfactuals need the dataset's task in its metadata")
    seed = int(dataset.metadata.get("seed", 0)) if seed is None else seed
    threads = torch.get_num_threads() if threads is None else threads
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=dataset.num_episodes, desc=f"counterfactuals {task}", unit="episode")
    cf_actions, cf_next = [], []
    with Replayer(task, dataset.metadata.get("env_options"), threads=threads) as replayer:
        for i in range(dataset.num_episodes):
            episode = dataset.episode(i)
            perturbed = perturbed_actions(episode["actions"], count, noise, seed, i)
            # The states before each action: every observation row but the last.
            step = replayer(episode["simulator_states"][:-1], perturbed)
            cf_actions.append(perturbed)
            cf_next.append(step.observations.astype(np.float32))
            if bar:
                bar.update(1)
    if bar:
        bar.close()
    metadata = {**dataset.metadata, "counterfactuals": count,
                "counterfactual_noise": [float(noise[0]), float(noise[1])],
                "counterfactual_seed": seed}
    return EpisodeDataset(
        observations=dataset.observations, actions=dataset.actions, rewards=dataset.rewards,
        episode_lengths=dataset.episode_lengths, terminated=dataset.terminated,
        truncated=dataset.truncated, metadata=metadata, simulator_states=states,
        counterfactual_actions=np.concatenate(cf_actions),
        counterfactual_next_observations=np.concatenate(cf_next))


def collect(task: str, quality: str, episodes: int, seed: int,
            progress: bool = False, env_options: dict[str, Any] | None = None,
            actions: str | None = None, counterfactuals: int = 0,
            counterfactual_noise: tuple[float, float] = COUNTERFACTUAL_NOISE,
            simulator_states: bool = False) -> EpisodeDataset:
    """Generate ``episodes`` episodes of the shipped ``quality`` policy on ``task``.

    ``actions`` ('mean' or 'sampled') overrides the quality's default of
    :data:`DETERMINISTIC`, e.g. for demonstrations from a stochastic expert.
    ``simulator_states`` keeps the simulator state at every observation row;
    ``counterfactuals`` K > 0 (which implies it) adds K counterfactuals per step
    (:func:`add_counterfactuals`, perturbations of ``counterfactual_noise``).
    """
    if quality not in QUALITIES:
        raise ValueError(f"unknown quality {quality!r}; choose from {', '.join(QUALITIES)}")
    if counterfactuals < 0:
        raise ValueError(f"counterfactuals must be at least 0, got {counterfactuals}")
    record_states = simulator_states or counterfactuals > 0
    deterministic = uses_mean_actions(task, quality, actions)
    env_options = collection_options(task, quality, env_options)
    policy = load_policy(task, quality)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=episodes, desc=f"collect {task}/{quality}", unit="episode")
    records = run_episodes(policy, task, episodes, seed=seed,
                           deterministic=deterministic, env_options=env_options,
                           on_episode=(lambda _: bar.update(1)) if bar else None,
                           record_states=record_states)
    if bar:
        bar.close()
    metadata = {
        "task": task,
        "source_policy": quality,
        "source_policy_sha256": policy_fingerprint(task, quality),
        "deterministic_actions": deterministic,
        "seed": seed,
        "env_options": dict(env_options or {}),
        "obs_dim": envs.get_spec(task).obs_dim,
        "act_dim": envs.get_spec(task).act_dim,
        "simulator_states": record_states,
        "counterfactuals": 0,
    }
    dataset = EpisodeDataset.from_episodes([r.as_dict() for r in records], metadata)
    if counterfactuals:
        dataset = add_counterfactuals(dataset, counterfactuals, counterfactual_noise, seed,
                                      progress=progress)
    return dataset


def default_dataset_path(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                         dynamics: str | None = None, actions: str | None = None,
                         counterfactuals: int = 0,
                         counterfactual_noise: tuple[float, float] = COUNTERFACTUAL_NOISE,
                         simulator_states: bool = False) -> Path:
    """Where a generated dataset lives; a non-default ``actions`` mode is in the name, and
    so are counterfactuals (``_cf4``, with ``_noiseLOW-HIGH`` for a non-default range) or
    simulator states alone (``_states``)."""
    episodes = episodes or default_episodes(task, quality)
    variant = f"_{dynamics}" if dynamics else ""
    if actions is not None and (actions == "mean") != DETERMINISTIC[quality]:
        variant += f"_{actions}"
    if counterfactuals:
        variant += f"_cf{counterfactuals}"
        if tuple(counterfactual_noise) != COUNTERFACTUAL_NOISE:
            variant += f"_noise{counterfactual_noise[0]:g}-{counterfactual_noise[1]:g}"
    elif simulator_states:
        variant += "_states"
    return datasets_dir() / task / f"{quality}{variant}_{episodes}ep_seed{seed}.npz"


def ensure_dataset(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                   progress: bool = False, env_options: dict[str, Any] | None = None,
                   counterfactuals: int = 0) -> Path:
    """Path of a generated dataset, collecting it first if it is missing or stale;
    ``counterfactuals`` K > 0 asks for K counterfactuals per step (the default noise),
    kept in a file of its own."""
    spec = envs.get_spec(task)
    episodes = episodes or default_episodes(task, quality)
    env_options = dict(env_options or {})
    path = default_dataset_path(task, quality, episodes, seed, env_options.get("dynamics"),
                                counterfactuals=counterfactuals)
    if path.exists():
        try:
            metadata = read_metadata(path)
            # Same policy and the task's current observation layout (go2-trot gained a
            # gait clock after datasets of 45 columns had been cached), and the
            # counterfactuals asked for.
            if (metadata.get("source_policy_sha256") == policy_fingerprint(task, quality)
                    and metadata.get("obs_dim", spec.obs_dim) == spec.obs_dim
                    and metadata.get("counterfactuals", 0) == counterfactuals
                    and (not counterfactuals or tuple(metadata.get("counterfactual_noise", ()))
                         == COUNTERFACTUAL_NOISE)):
                return path
        except DatasetError:
            pass  # unreadable cache entry: regenerate it
    save_dataset(collect(task, quality, episodes, seed, progress=progress,
                         env_options=env_options, counterfactuals=counterfactuals), path)
    return path


def load_default(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                 progress: bool = False, env_options: dict[str, Any] | None = None,
                 counterfactuals: int = 0) -> EpisodeDataset:
    """The generated dataset :func:`ensure_dataset` names, loaded."""
    return load_dataset(ensure_dataset(task, quality, episodes, seed, progress=progress,
                                       env_options=env_options,
                                       counterfactuals=counterfactuals))
