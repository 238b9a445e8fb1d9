import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from reprdice import envs

EXPECTED = {"halfcheetah": (17, 6), "hopper": (11, 3), "walker2d": (17, 6), "ant": (27, 8)}


def test_registry_lists_the_four_mujoco_tasks():
    assert set(EXPECTED) <= set(envs.names())
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        envs.make("nope")


@pytest.mark.parametrize("task", sorted(EXPECTED))
def test_task_shapes_actions_and_time_limit(task):
    env = envs.make(task)
    obs, _ = env.reset(seed=0)
    obs_dim, act_dim = EXPECTED[task]
    assert obs.shape == (obs_dim,) == (envs.get_spec(task).obs_dim,)
    assert env.action_space.shape == (act_dim,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    assert env.spec.max_episode_steps == 1000


@pytest.mark.parametrize("task", sorted(EXPECTED))
def test_passes_gymnasium_env_checker(task):
    check_env(envs.make(task).unwrapped, skip_render_check=True)


# The checker asks for the unwrapped env; the wrapped one is the point here.
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_the_wrapped_task_passes_the_env_checker_and_its_spec_rebuilds_it():
    from reprdice.envs.mujoco_tasks import UnitActionWrapper

    env = envs.make("hopper")
    assert [w.entry_point for w in env.spec.additional_wrappers] == [
        "reprdice.envs.mujoco_tasks:UnitActionWrapper"]
    check_env(env, skip_render_check=True)  # it rebuilds the env from env.spec
    rebuilt = env.spec.make()
    assert isinstance(rebuilt, UnitActionWrapper)
    np.testing.assert_array_equal(rebuilt.action_space.low, -1.0)
    first, _ = env.reset(seed=5)
    again, _ = rebuilt.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    action = np.full(3, 0.5, np.float32)
    np.testing.assert_array_equal(env.step(action)[0], rebuilt.step(action)[0])


def test_seeding_is_explicit_and_reproducible():
    a, b = envs.make("walker2d"), envs.make("walker2d")
    obs_a, _ = a.reset(seed=123)
    obs_b, _ = b.reset(seed=123)
    np.testing.assert_array_equal(obs_a, obs_b)
    obs_c, _ = b.reset(seed=124)
    assert not np.array_equal(obs_a, obs_c)
    action = np.full(6, 0.3, np.float32)
    b.reset(seed=123)
    np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])


def test_terminated_and_truncated_are_kept_apart():
    # A hopper driven by a constant push falls over: a true termination, not a time limit.
    hopper = envs.make("hopper")
    hopper.reset(seed=0)
    for t in range(1000):
        _, _, terminated, truncated, _ = hopper.step(np.ones(3, np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated and t < 999
    # HalfCheetah never terminates; its episodes end by truncation at step 1000.
    cheetah = envs.make("halfcheetah")
    cheetah.reset(seed=0)
    for t in range(1000):
        _, _, terminated, truncated, _ = cheetah.step(np.zeros(6, np.float32))
    assert truncated and not terminated


def test_unit_actions_map_onto_the_native_bounds():
    from reprdice.envs.mujoco_tasks import UnitActionWrapper

    env = envs.make("ant")
    assert isinstance(env, UnitActionWrapper)
    native = env.env.action_space
    np.testing.assert_allclose(env.action(np.full(8, -1.0)), native.low)
    np.testing.assert_allclose(env.action(np.full(8, 1.0)), native.high)
    np.testing.assert_allclose(env.action(np.full(8, 5.0)), native.high)  # clipped
