"""Episode-structured datasets and their flat transition view.

An :class:`EpisodeDataset` holds whole episodes: episode ``i`` has ``T_i`` actions and
rewards and ``T_i + 1`` observations (the last one is the state the final action led to),
and says whether it ended by a true termination (``terminated``), by a time limit
(``truncated``) or neither (the recording just stopped). Observations of all episodes are
stored back to back, so episode ``i`` owns rows ``obs_offsets[i] : obs_offsets[i] + T_i + 1``.

:meth:`EpisodeDataset.transitions` flattens it into (s, a, r, s') rows. With
``absorbing=True`` each state gets one extra coordinate, the absorbing indicator, and every
terminated episode is followed by the absorbing state looping onto itself, so bootstrapping
is never masked (the treatment of DAC/ValueDICE): a termination is information the
imitation objective must see, while a truncation is only the end of the recording.

Data from a simulator may carry three optional arrays (:data:`OPTIONAL_ARRAYS`):
``simulator_states`` (one row per observation: the state :mod:`reprdice.envs.replay`
restores), and ``counterfactual_actions`` / ``counterfactual_next_observations`` (one row
per action: K other actions from the same state and the next observations the simulator
gave under them). Rows that have none (episodes of a dataset without them, joined by
:func:`concatenate`) are NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FORMAT_VERSION = 1
OPTIONAL_ARRAYS = ("simulator_states", "counterfactual_actions",
                   "counterfactual_next_observations")
"""Arrays a dataset may hold beyond its episodes; a file without them is a plain dataset."""
# Which rows each optional array is aligned with, and its dtype.
_PER_OBSERVATION = ("simulator_states",)
_DTYPES = {"simulator_states": np.float64, "counterfactual_actions": np.float32,
           "counterfactual_next_observations": np.float32}


class DatasetError(ValueError):
    """A dataset or dataset file that cannot be used; the message names the problem."""


@dataclass(frozen=True)
class Transitions:
    """Flat (s, a, r, s') rows; ``terminals[i]`` is 1 where s' is a true terminal state.

    With absorbing states the terminal flag is kept for information only: s' is then the
    absorbing state itself and the learner bootstraps through it.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    initial_observations: np.ndarray
    """First state of every episode (the initial-state distribution)."""
    absorbing: bool = False
    """Whether states carry the absorbing indicator as their last coordinate."""
    episodes: np.ndarray | None = None
    """(N,) int64, or None: the episode each row belongs to (rows of an episode are
    consecutive and in time order)."""
    counterfactual_actions: np.ndarray | None = None
    """(N, K, act_dim): K other actions from each row's s, or None for data without them;
    NaN on rows that have none (the absorbing rows, rows from data without them)."""
    counterfactual_next_observations: np.ndarray | None = None
    """(N, K, obs_dim [+ 1]): the next state the simulator gave from s under each of them
    (with ``absorbing``, indicator 0: a counterfactual next state is a real state)."""

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def has_counterfactuals(self) -> np.ndarray:
        """Rows whose counterfactuals can serve as negatives: all of them finite, and s' not
        terminal (there the true next state is the absorbing one, which no counterfactual
        next state is compared with)."""
        if self.counterfactual_actions is None or self.counterfactual_next_observations is None:
            return np.zeros(len(self), dtype=bool)
        finite = (np.isfinite(self.counterfactual_actions).all(axis=(1, 2))
                  & np.isfinite(self.counterfactual_next_observations).all(axis=(1, 2)))
        return finite & (self.terminals < 0.5)

    @property
    def is_absorbing_row(self) -> np.ndarray:
        """Rows whose state s is the absorbing state (no real decision is taken there)."""
        if not self.absorbing:
            return np.zeros(len(self), dtype=bool)
        return self.observations[:, -1] > 0.5


@dataclass
class EpisodeDataset:
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    episode_lengths: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    simulator_states: np.ndarray | None = None
    """(observation rows, state_size) float64, or None: the simulator state at each
    observation (:mod:`reprdice.envs.replay`)."""
    counterfactual_actions: np.ndarray | None = None
    """(action rows, K, act_dim) float32, or None: K perturbed actions at every step."""
    counterfactual_next_observations: np.ndarray | None = None
    """(action rows, K, obs_dim) float32, or None: the simulator's next observation from the
    step's recorded state under each perturbed action."""

    def __post_init__(self) -> None:
        self.observations = np.asarray(self.observations, dtype=np.float32)
        self.actions = np.asarray(self.actions, dtype=np.float32)
        self.rewards = np.asarray(self.rewards, dtype=np.float32).reshape(-1)
        self.episode_lengths = np.asarray(self.episode_lengths, dtype=np.int64).reshape(-1)
        self.terminated = np.asarray(self.terminated, dtype=bool).reshape(-1)
        self.truncated = np.asarray(self.truncated, dtype=bool).reshape(-1)
        for name in OPTIONAL_ARRAYS:
            if getattr(self, name) is not None:
                setattr(self, name, np.asarray(getattr(self, name), dtype=_DTYPES[name]))
        self.validate()

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_episodes(cls, episodes: Sequence[dict[str, np.ndarray]],
                      metadata: dict[str, Any] | None = None) -> "EpisodeDataset":
        """Build from dicts with ``observations`` (T+1), ``actions``, ``rewards`` (T),
        ``terminated`` and ``truncated`` (booleans for the episode's end), and optionally
        the arrays of :data:`OPTIONAL_ARRAYS`: where only some episodes have one, the
        others' rows are NaN (their shapes past the first axis must agree)."""
        if not episodes:
            raise DatasetError("a dataset needs at least one episode")
        return cls(
            **{name: _joined(name, episodes) for name in OPTIONAL_ARRAYS},
            observations=np.concatenate([e["observations"] for e in episodes]),
            actions=np.concatenate([e["actions"] for e in episodes]),
            rewards=np.concatenate([np.reshape(e["rewards"], -1) for e in episodes]),
            episode_lengths=np.array([len(e["actions"]) for e in episodes]),
            terminated=np.array([bool(e["terminated"]) for e in episodes]),
            truncated=np.array([bool(e["truncated"]) for e in episodes]),
            metadata=dict(metadata or {}),
        )

    def validate(self) -> None:
        """Raise :class:`DatasetError` naming the first inconsistency found."""
        n = len(self.episode_lengths)
        if n == 0:
            raise DatasetError("a dataset needs at least one episode")
        if self.observations.ndim != 2 or self.actions.ndim != 2:
            raise DatasetError("observations and actions must be 2-D arrays (rows x features)")
        if np.any(self.episode_lengths < 1):
            raise DatasetError("every episode needs at least one transition")
        total = int(self.episode_lengths.sum())
        for name, array, expected in (
            ("actions", self.actions, total),
            ("rewards", self.rewards, total),
            ("observations", self.observations, total + n),
            ("terminated", self.terminated, n),
            ("truncated", self.truncated, n),
        ):
            if len(array) != expected:
                raise DatasetError(f"length mismatch: {name} has {len(array)} rows, "
                                   f"expected {expected} for {n} episodes of {total} steps")
        if np.any(self.terminated & self.truncated):
            raise DatasetError("an episode cannot be both terminated and truncated")
        for name in ("observations", "actions", "rewards"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise DatasetError(f"{name} contain NaN or inf values")
        self._validate_optional(total)

    def _validate_optional(self, total: int) -> None:
        # NaN is allowed: it marks rows without the array (see concatenate).
        states = self.simulator_states
        if states is not None and (states.ndim != 2
                                   or len(states) != len(self.observations)):
            raise DatasetError(f"simulator_states must be (observation rows "
                               f"{len(self.observations)}, state_size), got {states.shape}")
        actions, following = self.counterfactual_actions, self.counterfactual_next_observations
        if (actions is None) != (following is None):
            raise DatasetError("counterfactual_actions and counterfactual_next_observations "
                               "come together: one is missing")
        if actions is None:
            return
        for name, array, width in (("counterfactual_actions", actions, self.act_dim),
                                   ("counterfactual_next_observations", following,
                                    self.obs_dim)):
            if array.ndim != 3 or len(array) != total or array.shape[2] != width \
                    or array.shape[1] < 1:
                raise DatasetError(f"{name} must be (action rows {total}, K, {width}) with "
                                   f"K >= 1, got {array.shape}")
        if actions.shape[1] != following.shape[1]:
            raise DatasetError(f"counterfactual_actions has K = {actions.shape[1]} but "
                               f"counterfactual_next_observations K = {following.shape[1]}")

    # ------------------------------------------------------------------ accessors
    @property
    def num_episodes(self) -> int:
        return len(self.episode_lengths)

    @property
    def num_transitions(self) -> int:
        return int(self.episode_lengths.sum())

    @property
    def obs_dim(self) -> int:
        return self.observations.shape[1]

    @property
    def act_dim(self) -> int:
        return self.actions.shape[1]

    @property
    def counterfactual_count(self) -> int:
        """K, the counterfactual actions per step (0 for a dataset without them)."""
        actions = self.counterfactual_actions
        return 0 if actions is None else actions.shape[1]

    @property
    def act_offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.episode_lengths)[:-1]]).astype(np.int64)

    @property
    def obs_offsets(self) -> np.ndarray:
        return self.act_offsets + np.arange(self.num_episodes)

    @property
    def episode_returns(self) -> np.ndarray:
        return np.add.reduceat(self.rewards, self.act_offsets).astype(np.float64)

    def episode(self, index: int) -> dict[str, np.ndarray]:
        """Episode ``index``'s arrays (with those of :data:`OPTIONAL_ARRAYS` it has)."""
        a0, o0, length = self.act_offsets[index], self.obs_offsets[index], self.episode_lengths[index]
        episode = {
            "observations": self.observations[o0:o0 + length + 1],
            "actions": self.actions[a0:a0 + length],
            "rewards": self.rewards[a0:a0 + length],
            "terminated": bool(self.terminated[index]),
            "truncated": bool(self.truncated[index]),
        }
        for name in OPTIONAL_ARRAYS:
            array = getattr(self, name)
            if array is not None:
                episode[name] = (array[o0:o0 + length + 1] if name in _PER_OBSERVATION
                                 else array[a0:a0 + length])
        return episode

    def select(self, indices: Sequence[int]) -> "EpisodeDataset":
        """A new dataset of the given episodes, in that order."""
        indices = [int(i) for i in indices]
        if not indices:
            raise DatasetError("cannot select zero episodes")
        for i in indices:
            if not 0 <= i < self.num_episodes:
                raise DatasetError(f"episode index {i} out of range 0..{self.num_episodes - 1}")
        meta = dict(self.metadata)
        meta["episode_returns"] = [float(self.episode_returns[i]) for i in indices]
        meta["selected_from"] = {"episodes": indices, "of": self.num_episodes}
        return EpisodeDataset.from_episodes([self.episode(i) for i in indices], meta)

    def take_episodes(self, count: int, rng: np.random.Generator | None = None) -> "EpisodeDataset":
        """``count`` episodes: the first ones, or a seeded random choice when ``rng`` is given.

        Selecting expert trajectories this way keeps "1 expert trajectory, seed 3" exact.
        """
        if not 1 <= count <= self.num_episodes:
            raise DatasetError(f"asked for {count} episodes but the dataset has {self.num_episodes}")
        if rng is None:
            return self.select(range(count))
        return self.select(sorted(rng.choice(self.num_episodes, size=count, replace=False)))

    # ------------------------------------------------------------------ flat view
    def transitions(self, absorbing: bool = False,
                    rng: np.random.Generator | None = None) -> Transitions:
        """Flat (s, a, r, s') rows of every episode.

        With ``absorbing``, states get a trailing indicator coordinate (0 for real states,
        1 for the absorbing state whose other coordinates are 0). A terminated episode's
        last transition then leads to the absorbing state, followed by one absorbing ->
        absorbing transition with reward 0 and an action drawn uniformly from [-1, 1]
        (``rng``, default seed 0): no decision is taken there, so any action is as good.

        Counterfactuals, where the dataset has them, come aligned with the rows; the
        absorbing rows have none (NaN), and a counterfactual next state gets indicator 0.
        """
        obs, next_obs, actions, rewards, terminals, initial = [], [], [], [], [], []
        cf_actions, cf_next = [], []
        with_counterfactuals = self.counterfactual_count > 0
        rng = rng if rng is not None else np.random.default_rng(0)
        for i in range(self.num_episodes):
            ep = self.episode(i)
            if with_counterfactuals:
                cf_a, cf_s = ep["counterfactual_actions"], ep["counterfactual_next_observations"]
                if absorbing:
                    # NaN rows stay NaN whole, indicator included.
                    cf_s = np.concatenate([cf_s, np.where(np.isnan(cf_s[..., :1]), np.nan,
                                                          0.0).astype(np.float32)], axis=2)
                    if ep["terminated"]:
                        cf_a = np.concatenate([cf_a, np.full((1, *cf_a.shape[1:]), np.nan,
                                                             np.float32)])
                        cf_s = np.concatenate([cf_s, np.full((1, *cf_s.shape[1:]), np.nan,
                                                             np.float32)])
                cf_actions.append(cf_a)
                cf_next.append(cf_s)
            states = ep["observations"]
            s, s_next = states[:-1], states[1:]
            term = np.zeros(len(s), dtype=np.float32)
            term[-1] = float(ep["terminated"])
            if absorbing:
                s = _with_indicator(s, 0.0)
                s_next = _with_indicator(s_next, 0.0)
                if ep["terminated"]:
                    absorbing_state = np.zeros((1, s.shape[1]), dtype=np.float32)
                    absorbing_state[0, -1] = 1.0
                    s_next[-1] = absorbing_state[0]
                    s = np.concatenate([s, absorbing_state])
                    s_next = np.concatenate([s_next, absorbing_state])
                    act = np.concatenate([ep["actions"], rng.uniform(-1, 1, (1, self.act_dim))])
                    rew = np.concatenate([ep["rewards"], [0.0]])
                    term = np.concatenate([term, [1.0]])
                else:
                    act, rew = ep["actions"], ep["rewards"]
            else:
                act, rew = ep["actions"], ep["rewards"]
            obs.append(s)
            next_obs.append(s_next)
            actions.append(act)
            rewards.append(rew)
            terminals.append(term)
            initial.append(s[:1])
        return Transitions(
            observations=np.concatenate(obs).astype(np.float32),
            actions=np.concatenate(actions).astype(np.float32),
            rewards=np.concatenate(rewards).astype(np.float32),
            next_observations=np.concatenate(next_obs).astype(np.float32),
            terminals=np.concatenate(terminals).astype(np.float32),
            initial_observations=np.concatenate(initial).astype(np.float32),
            absorbing=absorbing,
            episodes=np.concatenate([np.full(len(o), i, np.int64) for i, o in enumerate(obs)]),
            counterfactual_actions=(np.concatenate(cf_actions).astype(np.float32)
                                    if with_counterfactuals else None),
            counterfactual_next_observations=(np.concatenate(cf_next).astype(np.float32)
                                              if with_counterfactuals else None),
        )


def _joined(name: str, episodes: Sequence[dict[str, Any]]) -> np.ndarray | None:
    """Optional array ``name`` of all ``episodes`` back to back, NaN rows for the episodes
    without it; None where none has it."""
    present = [np.asarray(e[name]) for e in episodes if e.get(name) is not None]
    if not present:
        return None
    shapes = sorted({array.shape[1:] for array in present})
    if len(shapes) != 1:
        if name.startswith("counterfactual"):
            counts = sorted({shape[0] for shape in shapes if shape})
            raise DatasetError(f"{name}: the datasets disagree on K, the counterfactuals "
                               f"per step ({', '.join(map(str, counts))}); join data with "
                               f"the same K")
        raise DatasetError(f"{name}: episodes disagree on its shape past the rows: {shapes}")
    tail = shapes[0]
    parts = []
    for episode in episodes:
        array = episode.get(name)
        if array is None:
            rows = len(episode["observations"] if name in _PER_OBSERVATION
                       else episode["actions"])
            array = np.full((rows, *tail), np.nan, dtype=_DTYPES[name])
        parts.append(np.asarray(array, dtype=_DTYPES[name]))
    return np.concatenate(parts)


def _with_indicator(states: np.ndarray, value: float) -> np.ndarray:
    column = np.full((len(states), 1), value, dtype=np.float32)
    return np.concatenate([states.astype(np.float32), column], axis=1)


def concatenate(datasets: Sequence[EpisodeDataset]) -> EpisodeDataset:
    """Episodes of several datasets of the same task in one dataset. Optional arrays
    (:data:`OPTIONAL_ARRAYS`) that only some of them have are NaN on the others' rows;
    counterfactuals must then agree on K (a :class:`DatasetError` otherwise)."""
    if not datasets:
        raise DatasetError("nothing to concatenate")
    dims = {(d.obs_dim, d.act_dim) for d in datasets}
    if len(dims) != 1:
        raise DatasetError(f"datasets disagree on (obs_dim, act_dim): {sorted(dims)}")
    episodes = [d.episode(i) for d in datasets for i in range(d.num_episodes)]
    meta = {"task": datasets[0].metadata.get("task"),
            "sources": [d.metadata for d in datasets]}
    return EpisodeDataset.from_episodes(episodes, meta)
