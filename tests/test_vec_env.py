"""MultiTaskVecEnv: tasks per sub-env, train/test split, context recording, task_id in infos."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_vib import MultiTaskVecEnv
from tests.conftest import tiny_model


def test_split_ids_and_task_assignment():
    env = MultiTaskVecEnv(make_vec_env("PointGoal-v0", n_envs=3), task_seed=1)
    assert (env.n_train_tasks, env.n_test_tasks) == (80, 20)
    assert len(env.train_tasks) == 80 and len(env.test_tasks) == 20
    assert set(env.train_task_ids).isdisjoint(env.test_task_ids)
    env.set_task_ids([81, 5, 99])
    env.reset()
    goals = env.env_method("get_task")
    assert goals == [env.tasks[81], env.tasks[5], env.tasks[99]]
    _, _, _, infos = env.step(np.zeros((3, 2), dtype=np.float32))
    assert [info["task_id"] for info in infos] == [81, 5, 99]
    np.testing.assert_array_equal(env.task_ids, [81, 5, 99])


def test_same_seed_same_tasks():
    a = MultiTaskVecEnv(make_vec_env("PointGoal-v0"), task_seed=7)
    b = MultiTaskVecEnv(make_vec_env("PointGoal-v0"), task_seed=7)
    c = MultiTaskVecEnv(make_vec_env("PointGoal-v0"), task_seed=8)
    assert a.tasks == b.tasks and a.tasks != c.tasks


def test_context_records_transitions_since_task_set():
    env = MultiTaskVecEnv(make_vec_env("PointGoal-v0", n_envs=2), n_train_tasks=4, n_test_tasks=2)
    env.set_task_ids([4, 5])
    obs = env.reset()
    action = np.full((2, 2), 0.5, dtype=np.float32)
    new_obs, rewards, _, _ = env.step(action)
    context = env.get_context(0)
    assert context.shape == (1, 2 + 2 + 1 + 2)
    np.testing.assert_allclose(context[0], np.concatenate([obs[0], action[0], [rewards[0]], new_obs[0]]))
    for _ in range(25):  # crosses an episode end: the context keeps the terminal observation
        env.step(action)
    assert len(env.get_context(1)) == 26
    env.set_task_ids([4, 1])
    assert len(env.get_context(0)) == 0 and len(env.get_context(1)) == 0


def test_nothing_is_recorded_while_not_recording_and_recording_resumes_at_reset():
    env = MultiTaskVecEnv(make_vec_env("PointGoal-v0", n_envs=2), n_train_tasks=4, n_test_tasks=2)
    env.set_task_ids([4, 5])
    action = np.full((2, 2), 0.5, dtype=np.float32)
    with env.not_recording():
        env.reset()
        env.step(action)
        env.step(action)
    assert len(env.get_context(0)) == 0
    env.step(action)  # mid-episode after the block: its s is unknown, so nothing yet
    assert len(env.get_context(0)) == 0
    obs = env.reset()
    new_obs, rewards, _, infos = env.step(action)
    assert [info["task_id"] for info in infos] == [4, 5]
    np.testing.assert_allclose(env.get_context(1)[0], np.concatenate([obs[1], action[1], [rewards[1]], new_obs[1]]))


def test_learn_records_no_context_in_the_wrapper():
    """learn()'s collection keeps the context in the replay buffer only; the wrapper records again after it."""
    model = tiny_model()
    model.learn(60)
    env = model.task_env
    assert model.replay_buffer.context_sizes.sum() > 0
    assert all(len(c) == 0 for c in env.get_context())
    env.reset()
    env.step(np.zeros((env.num_envs, env.action_dim), dtype=np.float32))
    assert all(len(c) == 1 for c in env.get_context())


def test_env_without_task_api_is_refused_by_name():
    with pytest.raises(TypeError, match="sample_tasks, set_task, get_task"):
        MultiTaskVecEnv(make_vec_env("Pendulum-v1"))


def test_bad_task_ids():
    env = MultiTaskVecEnv(make_vec_env("PointGoal-v0"), n_train_tasks=3, n_test_tasks=1)
    with pytest.raises(ValueError, match="out of range"):
        env.set_task_ids([4])
    with pytest.raises(ValueError, match="one per sub-env"):
        env.set_task_ids([0, 1])


def test_gym_registration():
    assert gym.spec("PointGoal-v0").max_episode_steps == 20


def test_tasks_of_a_benchmarks_test_split_never_land_in_train_slots():
    """A family that tags its tasks with Meta-World's split: a wrapper split that puts test-split tasks into train
    slots is refused."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tests.conftest import SpacesTaskEnv

    class SplitEnv(SpacesTaskEnv):
        default_n_test_tasks = 4

        def sample_tasks(self, n, seed=None):
            return [{"split": "train" if i < n - 4 else "test", "index": i} for i in range(n)]

    make = lambda: SplitEnv(spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (2,)))  # noqa: E731
    wrapper = MultiTaskVecEnv(DummyVecEnv([make]), n_train_tasks=6)  # the family's 4 test tasks: fine
    assert all(t["split"] == "test" for t in wrapper.test_tasks)
    with pytest.raises(ValueError, match="test split"):
        MultiTaskVecEnv(DummyVecEnv([make]), n_train_tasks=8, n_test_tasks=2)
