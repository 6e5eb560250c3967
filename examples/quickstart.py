"""Meta-train VIBMetaSAC on PointGoal-v0, then adapt to the 20 held-out goals with no gradient step.

This is what `make demo` runs (about 3-4 minutes on 2 CPU cores). It prints, for each held-out task, the return
of the first episode (z from the prior) and of the episodes after adapting to 1 and 2 episodes of context, and
writes the adaptation curve to demo_output/adaptation_curve.png.

    python examples/quickstart.py [--timesteps 50000] [--out demo_output]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_vib import VIBMetaSAC, evaluate_adaptation
from sb3_vib.envs.presets import pointgoal_cpu_kwargs
from sb3_vib.plotting import plot_adaptation_curve

# Small, fast settings for a 2-core demo (the paper's Table 2 defaults are for MuJoCo and a GPU).
DEMO_KWARGS = pointgoal_cpu_kwargs()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=50_000, help="meta-training env steps, all tasks together")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per held-out task (the first on the prior)")
    parser.add_argument("--out", type=Path, default=Path("demo_output"), help="folder for the model and the plot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 is fastest at these sizes)")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    env = make_vec_env("PointGoal-v0", n_envs=10, seed=args.seed)  # 10 tasks collected side by side
    model = VIBMetaSAC("MlpPolicy", env, seed=args.seed, verbose=0, **DEMO_KWARGS)
    print(f"Meta-training VIBMetaSAC on PointGoal-v0: {model.n_train_tasks} train tasks, {args.timesteps} steps ...")
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=False)
    train_time = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "pointgoal_vibmeta.zip")

    result = evaluate_adaptation(model, n_episodes=args.episodes)
    print(f"\nMeta-test on {len(result.task_ids)} held-out tasks (no gradient step; goal = (x, y)):\n")
    header = "| task | goal | episode 1 (prior) | " + " | ".join(
        f"after {k} episode{'s' if k > 1 else ''}" for k in range(1, args.episodes)
    )
    print(header + " |")
    print("|" + "---|" * (2 + args.episodes))
    for task_id, task, row in zip(result.task_ids, result.tasks, result.returns, strict=True):
        goal = "({:+.2f}, {:+.2f})".format(*task["goal"])
        print(f"| {task_id} | {goal} | " + " | ".join(f"{r:.2f}" for r in row) + " |")
    print("| **mean** | | " + " | ".join(f"**{r:.2f}**" for r in result.curve) + " |")
    gain = result.adapted_return - result.prior_return
    print(f"\nadapted return {result.adapted_return:.2f} vs prior {result.prior_return:.2f} (gain {gain:+.2f});")
    print(f"meta-training took {train_time:.0f} s for {model.num_timesteps} env steps and {model._n_updates} updates.")
    plot = plot_adaptation_curve(result, args.out / "adaptation_curve.png", "VIBMetaSAC on held-out PointGoal tasks")
    print(f"model: {args.out / 'pointgoal_vibmeta.zip'}   plot: {plot}")


if __name__ == "__main__":
    main()
