"""Sample efficiency on new tasks: VIBMetaSAC's adaptation vs SAC learning each held-out task from scratch.

The paper's claim (abstract, Table 3): on a new task the method needs 200-5000x fewer samples. Per env and seed:

1. meta-train VIBMetaSAC with the stated budget (env steps, wall time and updates recorded);
2. meta-test on every held-out task (``evaluate_adaptation``): return after 0, 1, 2, ... episodes of context,
   with the posterior re-inferred after every episode (PEARL's protocol) and, as a variant, after every step;
3. SAC from scratch (SB3's SAC, the same nets and gamma, the task not observed) on several held-out tasks,
   evaluated on a log-spaced schedule of env steps: the steps it needs to match VIBMetaSAC's adapted return on
   that task (a lower bound "> budget" if it never does);
4. "no inference" (the same VIBMetaSAC, z held at the prior) and an "oracle" (SAC with the task parameters
   appended to the observation, trained on the train tasks) as the ceiling;
5. the ratio "SAC steps to match / VIBMetaSAC steps on the new task (episodes of context x horizon)".

Every return is also given as a normalised score: 0 = the best task-agnostic behaviour, 1 = the oracle. On
PointGoal both are computed exactly (a controller that heads for the best fixed point, and one that heads
straight for the known goal); elsewhere 1 = the oracle SAC and 0 = the oracle SAC told the best single train task.

    python benchmarks/adaptation/sample_efficiency.py --env PointGoal-v0 --seeds 0 1 2
    python benchmarks/adaptation/sample_efficiency.py --env HalfCheetahVel-v0 --seeds 0 --time-budget 4000

Writes ``benchmarks/results/sample_efficiency_<env>.md``, ``.json`` (every number, rewritten after each phase,
so an interrupted or time-limited run leaves a partial result) and the PNGs ``..._adaptation.png`` and
``..._from_scratch.png``. ``--reuse-baselines FILE.json`` takes the SAC and oracle runs from an earlier result
(they do not depend on VIBMetaSAC), so that a new meta-training config costs only its own training.
"""

from __future__ import annotations

import argparse
import copy
import datetime
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: common puts its folders on the path
import sample_efficiency_report as report
from common import machine
from meta_configs import meta_config

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import MultiTaskVecEnv, VIBMetaSAC, evaluate_adaptation
from sb3_vib.envs.presets import get_preset

# the from-scratch comparison's settings, on top of the family's meta-training config (meta_configs.py)
CONFIGS: dict[str, dict[str, Any]] = {
    "PointGoal-v0": dict(
        **meta_config("PointGoal-v0"),
        meta_steps=50_000,
        episodes=3,
        sac_steps=20_000,
        sac_tasks=3,
        oracle_steps=20_000,
        eval_episodes=1,
        sac_learning_rate=1e-3,
    ),
    "HalfCheetahVel-v0": dict(
        **meta_config("HalfCheetahVel-v0"),
        meta_steps=200_000,
        episodes=3,
        sac_steps=50_000,
        sac_tasks=3,
        oracle_steps=50_000,
        eval_episodes=2,
        sac_learning_rate=1e-3,
    ),
    # issue 48's Walker2dVel study: can SAC with the target velocity observed walk at speed in 300k env steps?
    # (SB3's default lr 3e-4, as rl-zoo's Walker2d SAC)
    "Walker2dVel-v0": dict(
        **meta_config("Walker2dVel-v0"),
        meta_steps=300_000,
        episodes=3,
        sac_steps=100_000,
        sac_tasks=3,
        oracle_steps=300_000,
        eval_episodes=2,
        sac_learning_rate=3e-4,
    ),
}


# -- helpers ---------------------------------------------------------------------------------------------------
def flat_task(task: dict[str, Any]) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for _, v in sorted(task.items())])


class TaskInObservation(gym.Wrapper):
    """The oracle's env: the task parameters appended to the observation; a random train task every reset
    (or always ``fixed``)."""

    def __init__(
        self, env: gym.Env, tasks: list[dict], seed: int = 0, fixed: dict | None = None, shown: dict | None = None
    ):
        super().__init__(env)
        self.tasks, self.fixed, self.shown = tasks, fixed, shown
        self.rng = np.random.default_rng(seed)
        self.task_vec = flat_task(tasks[0])
        low = np.concatenate([env.observation_space.low, np.full(len(self.task_vec), -np.inf)])
        self.observation_space = gym.spaces.Box(low.astype(np.float32), -low.astype(np.float32), dtype=np.float32)

    def reset(self, **kwargs: Any):
        task = self.fixed if self.fixed is not None else self.tasks[int(self.rng.integers(len(self.tasks)))]
        self.env.unwrapped.set_task(task)
        self.task_vec = flat_task(self.shown if self.shown is not None else task)
        obs, info = self.env.reset(**kwargs)
        return self._obs(obs), info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._obs(obs), reward, terminated, truncated, info

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self.task_vec]).astype(np.float32)


def task_env(env_id: str, task: dict[str, Any]) -> gym.Env:
    env = gym.make(env_id)
    env.unwrapped.set_task(task)
    return env


def mean_return(model: Any, env: gym.Env, n_episodes: int, seed: int) -> float:
    total = 0.0
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
    return total / n_episodes


class Deadline(BaseCallback):
    """Stops learn() at a wall-clock deadline; optionally evaluates at given env steps."""

    def __init__(self, deadline: float, schedule: list[int] | None = None, evaluate: Any = None):
        super().__init__()
        self.deadline, self.schedule, self.evaluate = deadline, list(schedule or []), evaluate
        self.curve: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        if self.schedule and self.num_timesteps >= self.schedule[0]:
            self.schedule.pop(0)
            self.curve.append((self.num_timesteps, float(self.evaluate(self.model))))
        return time.time() < self.deadline


def log_schedule(budget: int, first: int, n: int = 14) -> list[int]:
    return sorted({int(np.round(s)) for s in np.geomspace(first, budget, n)})


def sac_model(env: gym.Env, cfg: dict[str, Any], seed: int) -> SAC:
    meta = cfg["meta_kwargs"]
    arch = meta.get("policy_kwargs", {}).get("net_arch", [300, 300, 300])
    return SAC(
        "MlpPolicy",
        env,
        learning_rate=cfg["sac_learning_rate"],
        gamma=meta.get("gamma", 0.99),
        policy_kwargs=dict(net_arch=list(arch)),
        seed=seed,
        device=cfg["device"],
        verbose=0,
    )


# -- phases ----------------------------------------------------------------------------------------------------
def meta_train_and_test(env_id: str, cfg: dict[str, Any], seed: int, deadline: float, out: Path) -> dict[str, Any]:
    env = make_vec_env(env_id, n_envs=cfg["n_envs"], seed=seed)
    model = VIBMetaSAC("MlpPolicy", env, seed=seed, device=cfg["device"], **copy.deepcopy(cfg["meta_kwargs"]))
    start = time.time()
    model.learn(cfg["meta_steps"], callback=Deadline(deadline))
    wall = time.time() - start
    model.save(out / f"vibmeta_{env_id}_seed{seed}.zip")
    entry: dict[str, Any] = {
        "train": {
            "wall_s": wall,
            "env_steps": int(model.num_timesteps),
            "updates": int(model._n_updates),
            "budget": cfg["meta_steps"],
            "stopped_early": model.num_timesteps < cfg["meta_steps"],
        },
    }
    entry.update(meta_test(model, env, cfg["episodes"], seed))
    return entry


VARIANTS = {
    "episode": dict(),  # the paper's Algorithm 2
    "pearl": dict(n_exploration_episodes=2),  # PEARL's: the last of 3 episodes after 2 on the prior
    "first": dict(sample_latent="first"),
    "step": dict(infer_every_step=True),
    "step_first": dict(infer_every_step=True, sample_latent="first"),
    "no_inference": dict(infer=False),
    "no_inference_mean": dict(infer=False, sample_latent=False),
}


def meta_test(model: VIBMetaSAC, env: Any, episodes: int, seed: int) -> dict[str, Any]:
    """Every protocol variant on every held-out task (seeded, so reruns give the same numbers)."""
    return {
        name: evaluate_adaptation(model, env, n_episodes=episodes, seed=1000 + seed, **kwargs).to_dict()
        for name, kwargs in VARIANTS.items()
    }


def sac_from_scratch(env_id: str, cfg: dict[str, Any], task_id: int, task: dict, seed: int, deadline: float):
    horizon = gym.spec(env_id).max_episode_steps
    eval_env = task_env(env_id, task)
    model = sac_model(task_env(env_id, task), cfg, seed)
    schedule = log_schedule(cfg["sac_steps"], horizon)
    callback = Deadline(deadline, schedule, lambda m: mean_return(m, eval_env, cfg["eval_episodes"], seed))
    start = time.time()
    model.learn(cfg["sac_steps"], callback=callback)
    return {
        "task_id": task_id,
        "task": task,
        "seed": seed,
        "learning_rate": cfg["sac_learning_rate"],
        "curve": callback.curve,
        "wall_s": time.time() - start,
        "env_steps": int(model.num_timesteps),
    }


def oracle(env_id: str, cfg: dict[str, Any], tasks: list[dict], n_train: int, seed: int, deadline: float):
    train, test = tasks[:n_train], tasks[n_train:]
    model = sac_model(TaskInObservation(gym.make(env_id), train, seed), cfg, seed)
    start = time.time()
    model.learn(cfg["oracle_steps"], callback=Deadline(deadline))
    wall = time.time() - start
    per_task = [
        mean_return(model, TaskInObservation(gym.make(env_id), [t], fixed=t), cfg["eval_episodes"], 7) for t in test
    ]
    # task-agnostic reference: the oracle told one fixed train task (the best of a few spread over the family)
    order = np.argsort([flat_task(t)[0] for t in train])
    candidates = [train[i] for i in order[np.linspace(0, len(order) - 1, 7).round().astype(int)[1:-1]]]
    agnostic = []
    for cand in candidates:
        told = [TaskInObservation(gym.make(env_id), [t], fixed=t, shown=cand) for t in test]
        returns = [mean_return(model, env, 1, 7) for env in told]
        agnostic.append({"told": cand, "mean": float(np.mean(returns)), "per_task": returns})
    return {
        "wall_s": wall,
        "env_steps": int(model.num_timesteps),
        "per_task": per_task,
        "mean": float(np.mean(per_task)),
        "agnostic": agnostic,
    }


def point_references(tasks: list[dict], n_train: int, max_step: float = 0.1, horizon: int = 20) -> dict[str, Any]:
    """Exact PointGoal references on the test tasks: the greedy controller toward a point (the goal itself =
    oracle; the best fixed point for the train goals = best task-agnostic; the mean goal, for comparison)."""
    goals = np.array([t["goal"] for t in tasks])
    train, test = goals[:n_train], goals[n_train:]

    def returns(target: np.ndarray, goal_set: np.ndarray) -> np.ndarray:
        p = np.zeros((len(goal_set), 2))
        total = np.zeros(len(goal_set))
        for _ in range(horizon):
            p = p + max_step * np.clip((target - p) / max_step, -1, 1)
            total -= np.linalg.norm(p - goal_set, axis=1)
        return total

    oracle_r = np.array([returns(g, g[None])[0] for g in test])
    grid = [np.array([x, y]) for x in np.linspace(-0.5, 0.5, 41) for y in np.linspace(0, 1, 41)]
    best = max(grid, key=lambda q: returns(q, train).mean())
    return {
        "high": float(oracle_r.mean()),
        "high_desc": "straight to the known goal (exact controller)",
        "low": float(returns(best, test).mean()),
        "low_desc": f"to the best fixed point ({best[0]:.2f}, {best[1]:.2f}) for the train goals",
        "mean_goal": float(returns(train.mean(axis=0), test).mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="PointGoal-v0", choices=sorted(CONFIGS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--meta-steps", type=int, help="VIBMetaSAC env steps per seed (default: the env's)")
    parser.add_argument("--meta-kwargs", type=json.loads, default={}, help="JSON overrides of VIBMetaSAC kwargs")
    parser.add_argument("--sac-steps", type=int, help="budget of each SAC-from-scratch run")
    parser.add_argument("--sac-tasks", type=int, help="held-out tasks SAC learns from scratch")
    parser.add_argument("--sac-task-ids", type=int, nargs="+", help="these held-out task ids (default: spread)")
    parser.add_argument("--oracle-steps", type=int, help="budget of the oracle SAC (0: no oracle run)")
    parser.add_argument("--sac-learning-rate", type=float, help="learning rate of SAC and the oracle")
    parser.add_argument("--episodes", type=int, help="meta-test episodes per task (the first on the prior)")
    parser.add_argument("--time-budget", type=float, default=None, help="seconds for the whole run")
    parser.add_argument("--reuse-baselines", type=Path, help="take SAC and oracle runs from this result JSON")
    parser.add_argument("--preset", action="store_true", help="VIBMetaSAC with the env's PEARL preset and budget")
    parser.add_argument("--device", default="cpu", help="torch device of VIBMetaSAC and SAC (cpu, cuda)")
    parser.add_argument(
        "--reevaluate", type=Path, help="rerun only the meta-test of the models saved by the run of this JSON"
    )
    parser.add_argument("--only", choices=("vib", "baselines"), help="run only VIBMetaSAC or only the baselines")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--models", type=Path, default=Path("/tmp/sample_efficiency_models"))
    parser.add_argument("--tag", default="", help="suffix of the result file names")
    args = parser.parse_args()
    th.set_num_threads(1)

    cfg = copy.deepcopy(CONFIGS[args.env])
    for key in ("meta_steps", "sac_steps", "sac_tasks", "oracle_steps", "episodes", "sac_learning_rate"):
        if getattr(args, key) is not None:
            cfg[key] = getattr(args, key)
    if args.preset:
        cfg["meta_kwargs"] = get_preset(args.env)
        cfg["meta_steps"] = cfg["meta_kwargs"].pop("n_timesteps") if args.meta_steps is None else args.meta_steps
    cfg["meta_kwargs"].update(args.meta_kwargs)
    cfg["device"] = args.device
    start = time.time()
    end = start + args.time_budget if args.time_budget else float("inf")
    stem = args.out / f"sample_efficiency_{args.env.split('-')[0]}{args.tag}"
    args.out.mkdir(parents=True, exist_ok=True)
    args.models.mkdir(parents=True, exist_ok=True)
    meta = cfg["meta_kwargs"]
    wrapper = MultiTaskVecEnv(make_vec_env(args.env), meta.get("n_train_tasks"), meta.get("n_test_tasks"), 0)
    tasks, n_train = wrapper.tasks, wrapper.n_train_tasks
    state: dict[str, Any] = {
        "env": args.env,
        "command": "python " + " ".join(sys.argv),
        "machine": machine(args.device),
        "date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "seeds": args.seeds,
        "config": {k: v for k, v in cfg.items() if k != "meta_kwargs"},
        "meta_kwargs": cfg["meta_kwargs"],
        "horizon": gym.spec(args.env).max_episode_steps,
        "n_train_tasks": n_train,
        "status": "running",
        "time_budget": args.time_budget,
        "vib": {},
        "sac": [],
        "oracle": None,
        "references": None,
    }
    if args.env.startswith("PointGoal"):
        state["references"] = point_references(tasks, n_train)
    if args.env.startswith("HalfCheetahVel"):  # the analytic scale: a CPU-budget oracle SAC is no ceiling
        state["references"] = report.velocity_references(args.env, n_train, state["horizon"])

    def save(status: str = "running") -> None:
        state["status"], state["elapsed_s"] = status, time.time() - start
        stem.with_suffix(".json").write_text(json.dumps(state, indent=1, default=float))
        report.write(state, stem)

    if args.reevaluate:
        state = json.loads(args.reevaluate.read_text())
        for seed, entry in state["vib"].items():
            print(f"[{time.time() - start:.0f}s] meta-test of seed {seed}", flush=True)
            model = VIBMetaSAC.load(args.models / f"vibmeta_{args.env}_seed{seed}.zip", env=None, device=args.device)
            env = make_vec_env(args.env, n_envs=cfg["n_envs"], seed=int(seed))
            entry.update(meta_test(model, env, state["config"]["episodes"], int(seed)))
        state["reevaluated"] = "python " + " ".join(sys.argv)
        stem = args.reevaluate.with_suffix("")
        stem.with_suffix(".json").write_text(json.dumps(state, indent=1, default=float))
        report.write(state, stem)
        return

    # fractions of the remaining time: meta-training gets what is left after a share for the baselines
    n_seeds = len(args.seeds)
    baseline_share = 0.0 if args.reuse_baselines or args.only == "vib" else 0.4
    for i, seed in enumerate(args.seeds if args.only != "baselines" else []):
        left = end - time.time()
        deadline = time.time() + left * (1 - baseline_share) / (n_seeds - i) if np.isfinite(left) else end
        print(f"[{time.time() - start:.0f}s] meta-training seed {seed}", flush=True)
        state["vib"][str(seed)] = meta_train_and_test(args.env, cfg, seed, deadline, args.models)
        save()
    if args.reuse_baselines:
        old = json.loads(args.reuse_baselines.read_text())
        state["sac"], state["oracle"] = old["sac"], old["oracle"]
        state["reused_baselines_from"] = str(args.reuse_baselines)
        if not args.env.startswith("PointGoal"):
            state["references"] = old["references"]
    elif args.only != "vib":
        test_ids = np.arange(n_train, len(tasks))
        picks = test_ids[np.linspace(0, len(test_ids) - 1, cfg["sac_tasks"]).round().astype(int)]
        if args.sac_task_ids:
            picks = np.array(args.sac_task_ids)
        n_runs = len(picks) + (cfg["oracle_steps"] > 0)
        for j, task_id in enumerate(picks):
            deadline = time.time() + (end - time.time()) / (n_runs - j) if np.isfinite(end) else end
            print(f"[{time.time() - start:.0f}s] SAC from scratch on task {task_id}", flush=True)
            state["sac"].append(sac_from_scratch(args.env, cfg, int(task_id), tasks[task_id], j, deadline))
            save()
        if cfg["oracle_steps"] > 0:
            print(f"[{time.time() - start:.0f}s] oracle SAC", flush=True)
            state["oracle"] = oracle(args.env, cfg, tasks, n_train, 0, end)
        if state["references"] is None and state["oracle"]:
            best = max(state["oracle"]["agnostic"], key=lambda a: a["mean"])
            state["references"] = {
                "high": state["oracle"]["mean"],
                "high_desc": "oracle SAC (task in the observation)",
                "low": best["mean"],
                "low_desc": f"oracle SAC told the fixed train task {best['told']}",
            }
    save("complete" if time.time() < end else "time budget reached")
    print(stem.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()
