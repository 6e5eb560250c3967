"""Where PointGoal-v0 adaptation after one episode fails: the goal mirrored across the first episode's heading.

On every held-out goal of a saved model: episode 1 on a prior sample of z, then episode 2 on the posterior mean of
episode 1's transitions (the benchmark's "first" protocol, with its own seeds). A task fails when episode 2 ends more
than ``--radius`` from the goal; a failure is "mirrored" when it ends nearer the goal's reflection across the line
from the origin to episode 1's end point than the goal itself: with the reward ``-||p - g||``, transitions on a
straight path from the origin determine the goal only up to that reflection.

    python benchmarks/pointgoal_failures.py /tmp/sample_efficiency_models/vibmeta_PointGoal-v0_seed*.zip
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC


def episode(model: VIBMetaSAC, env: gym.Env, z: th.Tensor, context: list[np.ndarray]) -> np.ndarray:
    """One deterministic episode on latent ``z``; appends its transitions to ``context``, returns the end point."""
    model.policy.set_latent(z)
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        action, _ = model.policy.predict(obs, deterministic=True)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        context.append(np.concatenate([obs, action, [reward], next_obs]).astype(np.float32))
        obs, done = next_obs, terminated or truncated
    return np.asarray(obs, dtype=np.float64)


def classify(path: Path, radius: float, seed: int) -> tuple[int, int, int]:
    """(tasks, failures, mirrored failures) of one saved model."""
    model = VIBMetaSAC.load(path, env="PointGoal-v0", device="cpu")
    env, generator = gym.make("PointGoal-v0"), th.Generator().manual_seed(seed)
    failures = mirrored = 0
    for task in model.task_env.test_tasks:
        env.unwrapped.set_task(task)
        goal, context = np.asarray(task["goal"]), []
        model.policy.reset_latent()
        end1 = episode(model, env, th.randn((1, model.latent_dim), generator=generator), context)
        heading = end1 / max(np.linalg.norm(end1), 1e-9)
        mirror = 2 * heading * (heading @ goal) - goal
        model.policy.adapt(np.stack(context))
        end2 = episode(model, env, model.policy.latent_mean, context)
        if np.linalg.norm(end2 - goal) > radius:
            failures += 1
            mirrored += np.linalg.norm(end2 - mirror) < np.linalg.norm(end2 - goal)
    return len(model.task_env.test_tasks), failures, mirrored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", type=Path, nargs="+", help="saved PointGoal-v0 VIBMetaSAC models (.zip)")
    parser.add_argument("--radius", type=float, default=0.3, help="episode 2 ends farther than this: a failure")
    parser.add_argument("--seed", type=int, default=7, help="seed of the prior samples of episode 1")
    args = parser.parse_args()
    th.set_num_threads(1)
    totals = np.zeros(3, dtype=np.int64)
    for path in args.models:
        counts = classify(path, args.radius, args.seed)
        totals += counts
        print(f"{path.name}: {counts[1]} of {counts[0]} tasks fail after 1 episode, {counts[2]} of them mirrored")
    print(f"all: {totals[1]} of {totals[0]} fail, {totals[2]} mirrored across episode 1's heading")


if __name__ == "__main__":
    main()
