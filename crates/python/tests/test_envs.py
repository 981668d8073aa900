"""The gymnasium environments and the Env core: spaces, seeding, reset to a state, set_state,
render, and bad input."""

import gymnasium as gym
import numpy as np
import pytest

import fastlewm



@pytest.mark.parametrize("env_id", sorted(fastlewm.ENV_IDS))
def test_every_env_is_registered_and_steps(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs), {k: (v.dtype, v.shape) for k, v in obs.items()}
    assert obs["pixels"].shape == (64, 64, 3) and obs["goal"].shape == (64, 64, 3)
    assert info == {"success": False}
    obs2, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs2)
    assert reward == float(info["success"]) and terminated == info["success"] and not truncated
    assert env.render().shape == (64, 64, 3)
    assert env.spec.max_episode_steps == fastlewm.FastlewmEnv(fastlewm.ENV_IDS[env_id]).core.max_episode_steps


def test_seeding_is_reproducible():
    a, b = gym.make("fastlewm/PushT-v0"), gym.make("fastlewm/PushT-v0")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa["state"], ob["state"])
    np.testing.assert_array_equal(oa["pixels"], ob["pixels"])
    oc, _ = b.reset(seed=12)
    assert not np.array_equal(oa["state"], oc["state"])
    b.reset(seed=11)
    act = np.array([0.3, -0.2], np.float32)
    np.testing.assert_array_equal(a.step(act)[0]["pixels"], b.step(act)[0]["pixels"])


def test_reset_to_a_state_and_set_state():
    env = fastlewm.FastlewmEnv("two-room", image_size=32, render_size=48)
    obs, _ = env.reset(seed=0)
    start, goal = obs["state"].copy(), obs["goal_state"].copy()
    env.step(np.array([1.0, 0.0], np.float32))
    moved = env.core.state()
    assert not np.array_equal(moved, start)
    env.set_state(start)
    np.testing.assert_array_equal(env.core.state(), start)
    obs, _ = env.reset(options={"state": start, "goal_state": start})
    np.testing.assert_array_equal(obs["goal_state"], start)
    assert env.is_success() and obs["proprio"].shape == (2,)
    assert env.render().shape == (48, 48, 3) and obs["pixels"].shape == (32, 32, 3)
    # The goal frame is the goal state drawn: the start drawn at its own goal.
    np.testing.assert_array_equal(obs["goal"], obs["pixels"])
    env.set_state(moved, goal_state=goal)
    np.testing.assert_array_equal(env.core.goal_state(), goal)


def test_bad_input_is_a_value_error():
    with pytest.raises(ValueError, match="unknown environment 'three-room'"):
        fastlewm.FastlewmEnv("three-room")
    env = fastlewm.FastlewmEnv("reacher")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action of length 3"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="state of length 1"):
        env.set_state([0.0])
    with pytest.raises(ValueError, match="reset options need both"):
        env.reset(options={"state": env.core.state()})
    with pytest.raises(ValueError, match="render size 0"):
        fastlewm.FastlewmEnv("cube", image_size=0)
    with pytest.raises(ValueError, match="render_mode"):
        fastlewm.FastlewmEnv("cube", render_mode="human")
