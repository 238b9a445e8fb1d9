"""The one rollout format (reprdice.evaluation.recording): recording, round trip, replay,
bad files."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from reprdice import envs
from reprdice.policies import RandomPolicy
from reprdice.evaluation.recording import Rollout, record_rollout


def test_hopper_rollout_round_trips_and_replays_the_simulator_exactly(tmp_path):
    env = envs.make("hopper")
    policy = RandomPolicy(env.action_space.shape[0])
    rollout = record_rollout(policy, "hopper", seed=5, max_steps=40, deterministic=False)
    n = len(rollout.actions)
    assert 1 <= n <= 40 and rollout.qpos.shape[0] == n + 1 == len(rollout.observations)
    assert rollout.extras == {}  # the MuJoCo tasks add nothing

    loaded = Rollout.load(rollout.save(tmp_path / "r" / "episode_0.npz"))
    assert loaded.task == "hopper" and loaded.seed == 5 and loaded.dt == rollout.dt
    assert loaded.terminated == rollout.terminated
    assert np.array_equal(loaded.qpos, rollout.qpos) and np.array_equal(loaded.actions, rollout.actions)
    assert loaded.episode_return == pytest.approx(rollout.episode_return)

    # Replaying the recorded actions from the recorded first state gives the recorded states.
    sim = env.unwrapped
    env.reset(seed=5)
    sim.set_state(loaded.qpos[0], loaded.qvel[0])
    for step, action in enumerate(loaded.actions):
        env.step(action)
        np.testing.assert_allclose(sim.data.qpos, loaded.qpos[step + 1], atol=1e-9)
    assert isinstance(sim.model, mujoco.MjModel)
    env.close()


def test_extras_read_like_fields_and_may_not_shadow_them(tmp_path):
    base = dict(task="hopper", qpos=np.zeros((3, 6)), qvel=np.zeros((3, 6)),
                observations=np.zeros((3, 11), np.float32), actions=np.zeros((2, 3), np.float32),
                rewards=np.ones(2, np.float32), dt=0.008, terminated=False, seed=0)
    rollout = Rollout(**base, extras={"contact": np.ones((3, 4), bool), "label": "x"})
    loaded = Rollout.load(rollout.save(tmp_path / "a.npz"))
    assert loaded.contact.shape == (3, 4) and loaded.label == "x"
    with pytest.raises(AttributeError, match="no field or extra 'nothing'"):
        loaded.nothing
    path = tmp_path / "b.npz"
    with pytest.raises(ValueError, match="reuse field names"):
        Rollout(**base, extras={"qpos": np.zeros(1)}).save(path)
    assert not path.exists() and list(tmp_path.glob(".b.npz*")) == []


def test_bad_files_get_one_clear_error(tmp_path):
    np.savez(tmp_path / "other.npz", states=np.zeros(3))
    with pytest.raises(ValueError, match="not a reprdice rollout"):
        Rollout.load(tmp_path / "other.npz")
    np.savez(tmp_path / "partial.npz", format="reprdice-rollout-v1", task="hopper")
    with pytest.raises(ValueError, match="lacks actions"):
        Rollout.load(tmp_path / "partial.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ValueError, match="not a reprdice rollout"):
        Rollout.load(tmp_path / "text.npz")
