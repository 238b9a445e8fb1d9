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
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from reprdice import envs
from reprdice.data import EpisodeDataset, load_dataset, read_metadata, save_dataset
from reprdice.data.dataset import DatasetError
from reprdice.evaluation.episodes import run_episodes
from reprdice.experts import QUALITIES, load_policy, weights_path
from reprdice.paths import datasets_dir

DEFAULT_EPISODES = {"expert": 40, "medium": 160, "random": 40}
# Actions the policy of each quality takes while collecting.
DETERMINISTIC = {"expert": True, "medium": False, "random": False}
ACTION_MODES = ("mean", "sampled")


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


def collect(task: str, quality: str, episodes: int, seed: int,
            progress: bool = False, env_options: dict[str, Any] | None = None,
            actions: str | None = None) -> EpisodeDataset:
    """Generate ``episodes`` episodes of the shipped ``quality`` policy on ``task``.

    ``actions`` ('mean' or 'sampled') overrides the quality's default of
    :data:`DETERMINISTIC`, e.g. for demonstrations from a stochastic expert.
    """
    if quality not in QUALITIES:
        raise ValueError(f"unknown quality {quality!r}; choose from {', '.join(QUALITIES)}")
    deterministic = uses_mean_actions(task, quality, actions)
    env_options = collection_options(task, quality, env_options)
    policy = load_policy(task, quality)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=episodes, desc=f"collect {task}/{quality}", unit="episode")
    records = run_episodes(policy, task, episodes, seed=seed,
                           deterministic=deterministic, env_options=env_options,
                           on_episode=(lambda _: bar.update(1)) if bar else None)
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
    }
    return EpisodeDataset.from_episodes([r.as_dict() for r in records], metadata)


def default_dataset_path(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                         dynamics: str | None = None, actions: str | None = None) -> Path:
    """Where a generated dataset lives; a non-default ``actions`` mode is in the name."""
    episodes = episodes or default_episodes(task, quality)
    variant = f"_{dynamics}" if dynamics else ""
    if actions is not None and (actions == "mean") != DETERMINISTIC[quality]:
        variant += f"_{actions}"
    return datasets_dir() / task / f"{quality}{variant}_{episodes}ep_seed{seed}.npz"


def ensure_dataset(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                   progress: bool = False, env_options: dict[str, Any] | None = None) -> Path:
    """Path of a generated dataset, collecting it first if it is missing or stale."""
    spec = envs.get_spec(task)
    episodes = episodes or default_episodes(task, quality)
    env_options = dict(env_options or {})
    path = default_dataset_path(task, quality, episodes, seed, env_options.get("dynamics"))
    if path.exists():
        try:
            metadata = read_metadata(path)
            # Same policy and the task's current observation layout (go2-trot gained a
            # gait clock after datasets of 45 columns had been cached).
            if (metadata.get("source_policy_sha256") == policy_fingerprint(task, quality)
                    and metadata.get("obs_dim", spec.obs_dim) == spec.obs_dim):
                return path
        except DatasetError:
            pass  # unreadable cache entry: regenerate it
    save_dataset(collect(task, quality, episodes, seed, progress=progress,
                         env_options=env_options), path)
    return path


def load_default(task: str, quality: str, episodes: int | None = None, seed: int = 0,
                 progress: bool = False,
                 env_options: dict[str, Any] | None = None) -> EpisodeDataset:
    return load_dataset(ensure_dataset(task, quality, episodes, seed, progress=progress,
                                       env_options=env_options))
