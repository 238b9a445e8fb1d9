"""A noisy linear system with a tanh-linear "expert": data whose ideal imitation is known.

Shaped like the hopper task by default (11 observation and 3 action features), so the same
files feed the CLI. The tests train every learner on it; ``benchmarks/dice_toy.py`` measures
how close each learner's actions come to the expert's.
"""

from __future__ import annotations

import numpy as np

from reprdice.data.dataset import EpisodeDataset

OBS_DIM, ACT_DIM = 11, 3
_STRUCTURE_SEED = 1234  # the same dynamics and expert for every dataset


def linear_system(obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, K) of s' = A s + B a + noise with the expert a = tanh(K s); A is 0.9 times
    an orthogonal matrix, so the uncontrolled system is stable."""
    structure = np.random.default_rng(_STRUCTURE_SEED)
    a_matrix = 0.9 * np.linalg.qr(structure.normal(size=(obs_dim, obs_dim)))[0]
    b_matrix = 0.5 * structure.normal(size=(obs_dim, act_dim))
    gain = 0.5 * structure.normal(size=(act_dim, obs_dim)) / np.sqrt(obs_dim)
    return a_matrix, b_matrix, gain


def expert_action(states: np.ndarray, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM
                  ) -> np.ndarray:
    """The expert's action tanh(K s) at each row of ``states``."""
    gain = linear_system(obs_dim, act_dim)[2]
    return np.tanh(np.asarray(states, np.float64) @ gain.T).astype(np.float32)


def linear_system_episodes(episodes: int, steps: int, seed: int, expert: bool = True,
                           terminate_first: bool = True, noise: float = 0.05,
                           obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM) -> EpisodeDataset:
    """s' = A s + B a + noise; expert actions a = tanh(K s), others uniform in [-1, 1].

    The first episode ends by a true termination (so absorbing states appear) when
    ``terminate_first``; the others are truncated by the time limit.
    """
    a_matrix, b_matrix, gain = linear_system(obs_dim, act_dim)
    rng = np.random.default_rng(seed)
    result = []
    for i in range(episodes):
        state = rng.normal(size=obs_dim)
        states, actions = [state], []
        for _ in range(steps):
            action = np.tanh(gain @ state) if expert else rng.uniform(-1, 1, act_dim)
            state = a_matrix @ state + b_matrix @ action + noise * rng.normal(size=obs_dim)
            states.append(state)
            actions.append(action)
        terminated = terminate_first and i == 0
        result.append({"observations": np.array(states, np.float32),
                       "actions": np.array(actions, np.float32),
                       "rewards": np.zeros(steps, np.float32),
                       "terminated": terminated, "truncated": not terminated})
    return EpisodeDataset.from_episodes(result, {"task": "hopper"})
