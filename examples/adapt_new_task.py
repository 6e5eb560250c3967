"""Load a meta-trained VIBMetaSAC and solve a held-out task from one episode of its experience, no gradient step.

    python examples/adapt_new_task.py [demo_output/pointgoal_vibmeta.zip] [--task 0] [--episodes 3]

The first episode acts on the prior; after each episode the model infers the task from everything it has seen
on it (MultiTaskVecEnv.get_context) and acts on that posterior in the next one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stable_baselines3.common.env_util import make_vec_env

from sb3_vib import MultiTaskVecEnv, VIBMetaSAC


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", type=Path, nargs="?", default=Path("demo_output/pointgoal_vibmeta.zip"))
    parser.add_argument("--env", default="PointGoal-v0", help="the task family the model was trained on")
    parser.add_argument("--task", type=int, default=0, help="index of the held-out (test) task")
    parser.add_argument("--episodes", type=int, default=3)
    args = parser.parse_args()
    if not args.model.exists():
        sys.exit(f"{args.model} does not exist: train one first with `python examples/quickstart.py`.")

    model = VIBMetaSAC.load(args.model)  # no env and no training buffers: prediction only
    # The same task sample as in training (task_seed), so test tasks are really held out
    env = MultiTaskVecEnv(make_vec_env(args.env), model.n_train_tasks, model.n_test_tasks, model.task_seed)
    if not 0 <= args.task < env.n_test_tasks:
        sys.exit(f"--task must be in 0..{env.n_test_tasks - 1} (the model has {env.n_test_tasks} test tasks).")
    task_id = int(env.test_task_ids[args.task])
    env.set_task_ids([task_id])
    print(f"held-out task {task_id}: {env.tasks[task_id]}")
    for episode in range(args.episodes):
        obs, done, episode_return = env.reset(), False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, dones, _ = env.step(action)
            episode_return, done = episode_return + float(reward[0]), bool(dones[0])
        context = env.get_context(0)  # every transition seen on this task so far
        source = "prior" if episode == 0 else f"posterior of {episode} episode{'s' if episode > 1 else ''}"
        print(f"episode {episode + 1} ({source}): return {episode_return:.2f}")
        model.adapt(context)


if __name__ == "__main__":
    main()
