"""Learning: after a short meta-training on PointGoal, adaptation on held-out goals clearly beats the prior.

A broken encoder (one that ignores its context) cannot pass: the test also feeds each held-out task the
context of a *different* held-out task, which must do worse than the task's own context.
"""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_vib import MultiTaskVecEnv, VIBMetaSAC, evaluate_adaptation
from sb3_vib.envs.presets import pointgoal_cpu_kwargs


def _episode_return(model, env, task_id, context):
    env.set_task_ids([task_id])
    model.reset_latent()
    model.adapt(context)
    obs, total, done = env.reset(), 0.0, False
    while not done:
        obs, reward, dones, _ = env.step(model.predict(obs, deterministic=True)[0])
        total, done = total + float(reward[0]), bool(dones[0])
    return total


@pytest.mark.slow
def test_adaptation_beats_prior_on_held_out_goals():
    model = VIBMetaSAC("MlpPolicy", make_vec_env("PointGoal-v0", n_envs=10, seed=0), seed=0, **pointgoal_cpu_kwargs())
    model.learn(40_000)

    result = evaluate_adaptation(model, make_vec_env("PointGoal-v0", n_envs=10, seed=1), n_episodes=3)
    no_inference = evaluate_adaptation(model, n_episodes=1, sample_latent=False)  # z = 0, the prior mean
    assert result.adapted_return > result.prior_return + 3.0, result.table()
    assert result.adapted_return > no_inference.adapted_return + 3.0, (result.table(), no_inference.table())

    # Each held-out task's own context must beat another task's context: the encoder reads the task
    env = MultiTaskVecEnv(make_vec_env("PointGoal-v0"), model.n_train_tasks, model.n_test_tasks, model.task_seed)
    test_ids = env.test_task_ids
    contexts = {}
    for task_id in test_ids:  # one prior-sample episode per task, as in the first meta-test episode
        env.set_task_ids([task_id])
        model.reset_latent()
        model.adapt(np.zeros((0, 7), np.float32), sample=True)
        obs, done = env.reset(), False
        while not done:
            obs, _, dones, _ = env.step(model.predict(obs, deterministic=True)[0])
            done = bool(dones[0])
        contexts[task_id] = env.get_context(0)
    own = np.mean([_episode_return(model, env, t, contexts[t]) for t in test_ids])
    # the most distant goal's context: goals are on the half-circle, so the reversed order pairs far goals
    by_angle = sorted(test_ids, key=lambda t: np.arctan2(*env.tasks[t]["goal"][::-1]))
    swapped = np.mean(
        [_episode_return(model, env, t, contexts[s]) for t, s in zip(by_angle, by_angle[::-1], strict=True)]
    )
    assert own > swapped + 3.0, (own, swapped)
