"""The batched episode runner: MuJoCo tasks stepped as one batch give the episodes that
gymnasium's own step gives, for the same seed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from reprdice import envs
from reprdice.envs.mujoco_batch import MujocoBatch, can_batch
from reprdice.evaluation.episodes import run_episodes
from reprdice.evaluation.protocol import EVAL_SEED_OFFSET, evaluate
from reprdice.experts import load_policy
from reprdice.policies import RandomPolicy

MUJOCO_TASKS = ("hopper", "walker2d", "halfcheetah", "ant")


def assert_same_episodes(reference, batched) -> None:
    assert len(reference) == len(batched)
    for expected, got in zip(reference, batched):
        assert (got.terminated, got.truncated) == (expected.terminated, expected.truncated)
        np.testing.assert_array_equal(got.observations, expected.observations)
        np.testing.assert_array_equal(got.actions, expected.actions)
        np.testing.assert_allclose(got.rewards, expected.rewards, rtol=1e-6, atol=1e-6)
        assert got.episode_return == pytest.approx(expected.episode_return, rel=1e-6, abs=1e-4)


@pytest.mark.parametrize("task", MUJOCO_TASKS)
@pytest.mark.parametrize("quality", ["expert", "random"])
def test_batched_steps_give_gymnasium_episodes(task, quality):
    policy = load_policy(task, quality)
    # Three episodes on two environments: a second wave on one of them; a short time limit
    # keeps it quick, and uniform actions make Hopper and Walker2d fall (terminations).
    kwargs = dict(episodes=3, seed=7, deterministic=quality == "expert", num_envs=2,
                  env_options={"max_episode_steps": 120})
    reference = run_episodes(policy, task, batched=False, **kwargs)
    assert_same_episodes(reference, run_episodes(policy, task, threads=1, **kwargs))
    assert_same_episodes(reference, run_episodes(policy, task, threads=2, **kwargs))
    if quality == "random" and task in ("hopper", "walker2d"):
        assert any(r.terminated and r.length < 120 for r in reference)
    assert any(r.truncated for r in reference) or all(r.terminated for r in reference)


def test_the_evaluation_protocol_gives_todays_returns():
    policy = load_policy("hopper", "expert")
    result = evaluate(policy, "hopper", episodes=4, seed=3)
    reference = run_episodes(policy, "hopper", 4, seed=EVAL_SEED_OFFSET + 3, batched=False)
    assert result.lengths == [r.length for r in reference] == [1000] * 4
    np.testing.assert_allclose(result.returns, [r.episode_return for r in reference],
                               rtol=1e-6)


def test_only_plain_locomotion_tasks_step_as_a_batch():
    plain = [envs.make("hopper") for _ in range(2)]
    assert can_batch(plain)
    assert not can_batch([envs.make("hopper"), envs.make("walker2d")])
    assert not can_batch([gym.wrappers.ClipReward(envs.make("hopper"), -1.0, 1.0)])
    assert not can_batch([envs.make("hopper", render_mode="rgb_array", width=32, height=32)])
    with pytest.raises(ValueError, match="MujocoBatch"):
        MujocoBatch([envs.make("hopper"), envs.make("ant")])


def test_a_batch_counts_the_time_limit_per_environment():
    batch = MujocoBatch([envs.make("halfcheetah", max_episode_steps=3) for _ in range(2)])
    batch.reset([0, 1], [0, 1])
    zeros = np.zeros((2, 6))
    assert not batch.step([0, 1], zeros).truncated.any()
    batch.reset([1], [5])
    assert batch.step([0, 1], zeros).truncated.tolist() == [False, False]
    assert batch.step([0, 1], zeros).truncated.tolist() == [True, False]
