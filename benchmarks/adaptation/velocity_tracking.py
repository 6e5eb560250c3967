"""Does the posterior separate the target velocities? Per held-out task of a velocity family, the forward velocity a
saved VIBMetaSAC reaches before and after adaptation, against the target.

    python benchmarks/adaptation/velocity_tracking.py --model pearl_curve_models/vibmeta_Walker2dVel-v0_seed0.zip \
        --env Walker2dVel-v0

On Walker2dVel-v0 the tracking term ``-|v_x - v*|`` (capped at 3) is small beside the healthy reward of 4 a step, so
a return can look good while the walker ignores the target. This meta-tests the model in PEARL's protocol
(``evaluate_adaptation``, 2 exploration episodes on the prior, then one on the posterior) with every step's
``x_velocity`` recorded, and writes per task the target, the mean velocity and the mean ``|v_x - v*|`` of the first
(prior) and the last (posterior) episode, and over tasks the slope and correlation of the posterior episode's mean
velocity on the target: a posterior that tells the targets apart gives a slope near 1; one that does not, near 0.
Writes ``benchmarks/results/velocity_tracking_<family><tag>.md`` (and ``.json``; ``--tag _lr3e-4`` tells several
models of one family apart).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import common
from table3_record import run_metadata

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC, evaluate_adaptation


class VelocityRecorder(gym.Wrapper):
    """Records each episode's forward velocities (``info["x_velocity"]``) and the task's target velocity."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.episodes: list[dict[str, Any]] = []

    def reset(self, **kwargs: Any):
        out = super().reset(**kwargs)
        self.episodes.append({"target": float(self.env.unwrapped.get_task()["velocity"]), "velocities": []})
        return out

    def step(self, action: Any):
        out = super().step(action)
        self.episodes[-1]["velocities"].append(float(out[4]["x_velocity"]))
        return out


def track(model: VIBMetaSAC, env_id: str, n_episodes: int, n_exploration_episodes: int, seed: int) -> dict[str, Any]:
    """Meta-test ``model`` on ``env_id``'s test tasks with velocities recorded: per task and over tasks."""
    recorder = VelocityRecorder(gym.make(env_id))
    result = evaluate_adaptation(
        model,
        DummyVecEnv([lambda: recorder]),
        n_episodes=n_episodes,
        n_exploration_episodes=n_exploration_episodes,
        seed=seed,
    )
    episodes = [e for e in recorder.episodes if e["velocities"]]  # the vec env's closing reset holds no steps
    tasks = []
    for i, task_id in enumerate(result.task_ids):
        own = episodes[i * n_episodes : (i + 1) * n_episodes]
        first, last = (np.array(own[k]["velocities"]) for k in (0, -1))
        target = own[0]["target"]
        tasks.append(
            {
                "task_id": int(task_id),
                "target": target,
                "prior_velocity": float(first.mean()),
                "prior_error": float(np.abs(first - target).mean()),
                "posterior_velocity": float(last.mean()),
                "posterior_error": float(np.abs(last - target).mean()),
                "posterior_return": float(result.returns[i, -1]),
            }
        )
    targets = np.array([t["target"] for t in tasks])
    reached = np.array([t["posterior_velocity"] for t in tasks])
    slope = float(np.polyfit(targets, reached, 1)[0]) if len(tasks) > 1 else float("nan")
    correlation = float(np.corrcoef(targets, reached)[0, 1]) if len(tasks) > 1 and reached.std() > 0 else 0.0
    return {
        "tasks": tasks,
        "prior_error": float(np.mean([t["prior_error"] for t in tasks])),
        "posterior_error": float(np.mean([t["posterior_error"] for t in tasks])),
        "slope": slope,
        "correlation": correlation,
    }


def markdown(env_id: str, model_path: Path, data: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [
        f"# Velocity tracking on {env_id}: does the posterior separate the targets?",
        "",
        f"Command: `{meta['command']}`  ",
        f"Model: `{model_path}`  ",
        f"Machine: {meta['machine']}  ",
        f"Date: {meta['date']}, commit {meta['commit'][:12]}",
        "",
        f"Over the {len(data['tasks'])} test tasks: mean |v_x - v*| {data['prior_error']:.2f} on the prior (episode "
        f"1), {data['posterior_error']:.2f} on the posterior (last episode); the posterior episode's mean velocity "
        f"against the target: slope {data['slope']:.2f}, correlation {data['correlation']:.2f} (1 and 1: the "
        "posterior tells the targets apart; 0: it ignores them).",
        "",
        "| task | target v* | prior: mean v_x | prior: mean error | posterior: mean v_x | posterior: mean error "
        "| posterior return |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for t in sorted(data["tasks"], key=lambda t: t["target"]):
        lines.append(
            f"| {t['task_id']} | {t['target']:.2f} | {t['prior_velocity']:.2f} | {t['prior_error']:.2f} | "
            f"{t['posterior_velocity']:.2f} | {t['posterior_error']:.2f} | {t['posterior_return']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="a VIBMetaSAC .zip of a velocity family")
    parser.add_argument("--env", help="the model's family, e.g. Walker2dVel-v0")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--exploration-episodes", type=int, default=2, help="2: PEARL's protocol, 1: Algorithm 2")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=common.RESULTS)
    parser.add_argument("--tag", default="", help="suffix of the file names (one model of several per family)")
    args = parser.parse_args(argv)
    model = VIBMetaSAC.load(args.model, device="cpu")
    env_id = args.env or getattr(model, "env_id", None)  # a model that records its family needs no --env
    if not env_id or "Vel" not in env_id:
        raise SystemExit(f"--env {env_id!r}: give a target-velocity family, e.g. Walker2dVel-v0 or HalfCheetahVel-v0")
    data = track(model, env_id, args.episodes, args.exploration_episodes, args.seed)
    meta = run_metadata(" ".join(["python", "benchmarks/adaptation/velocity_tracking.py", *(argv or sys.argv[1:])]))
    stem = f"velocity_tracking_{env_id.removesuffix('-v0')}{args.tag}"  # a tag may hold "."
    (args.out / f"{stem}.json").write_text(json.dumps({**meta, "env_id": env_id, "model": str(args.model), **data}))
    text = markdown(env_id, args.model, data, meta)
    (args.out / f"{stem}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
