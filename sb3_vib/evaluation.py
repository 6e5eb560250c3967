"""The meta-test protocol (Algorithm 2): adapt to each held-out task from its own experience, no gradient step."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_vib.vec_env import MultiTaskVecEnv, find_multitask_wrapper

if TYPE_CHECKING:
    from sb3_vib.vib_meta_sac import VIBMetaSAC


@dataclass
class AdaptationResult:
    """Every (task, episode) return of a meta-test run.

    ``returns[t, k]`` is the return of episode ``k`` on task ``task_ids[t]``: episode 0 acts on the prior, episode
    ``k`` on the posterior of the first ``k`` episodes' transitions.
    """

    task_ids: np.ndarray
    returns: np.ndarray
    episode_lengths: np.ndarray
    tasks: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n_episodes(self) -> int:
        return int(self.returns.shape[1])

    @property
    def prior_return(self) -> float:
        """Mean over tasks of the first episode's return (z from the prior)."""
        return float(self.returns[:, 0].mean())

    @property
    def adapted_return(self) -> float:
        """Mean over tasks of the last episode's return (PEARL's AverageReturn_all_test_tasks)."""
        return float(self.returns[:, -1].mean())

    @property
    def curve(self) -> np.ndarray:
        """Mean return per episode of context."""
        return self.returns.mean(axis=0)

    @property
    def curve_ci95(self) -> np.ndarray:
        """Half-width of the 95% confidence interval of :attr:`curve` (normal approximation over tasks)."""
        n = len(self.task_ids)
        return 1.96 * self.returns.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(self.n_episodes)

    @property
    def steps_per_task(self) -> np.ndarray:
        """Env steps spent on each new task, cumulated per episode (mean over tasks)."""
        return self.episode_lengths.cumsum(axis=1).mean(axis=0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "task_ids": self.task_ids.tolist(),
            "tasks": self.tasks,
            "returns": self.returns.tolist(),
            "episode_lengths": self.episode_lengths.tolist(),
            "prior_return": self.prior_return,
            "adapted_return": self.adapted_return,
            "curve": self.curve.tolist(),
            "curve_ci95": self.curve_ci95.tolist(),
            "steps_per_task": self.steps_per_task.tolist(),
        }

    def table(self) -> str:
        """A markdown table of the per-episode curve."""
        lines = ["| episode | context steps | mean return | 95% CI |", "|---:|---:|---:|---:|"]
        steps = np.concatenate([[0], self.steps_per_task[:-1]])
        for k in range(self.n_episodes):
            label = f"{k + 1}" + (" (prior)" if k == 0 else "")
            lines.append(f"| {label} | {steps[k]:.0f} | {self.curve[k]:.2f} | ±{self.curve_ci95[k]:.2f} |")
        return "\n".join(lines)


def parameter_fingerprint(model: BaseAlgorithm) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.state_dict().values()]


def make_task_env(model: VIBMetaSAC, env: Any) -> MultiTaskVecEnv:
    """The MultiTaskVecEnv in ``env`` or, for an env id / gym env / plain VecEnv, one with the model's tasks."""
    if env is None:
        env = model.get_env()
        if env is None:
            raise ValueError("The model has no env: pass env= (an env id, a gym env or a VecEnv of the task family).")
    if not isinstance(env, VecEnv):
        env = model._wrap_env(env if not isinstance(env, str) else __import__("gymnasium").make(env), 0)
    wrapper = find_multitask_wrapper(env)
    if wrapper is None:
        wrapper = MultiTaskVecEnv(env, model.n_train_tasks, model.n_test_tasks, model.task_seed)
    return wrapper


def evaluate_adaptation(
    model: VIBMetaSAC,
    env: Any = None,
    n_episodes: int = 3,
    deterministic: bool = True,
    n_tasks: int | None = None,
    task_ids: Sequence[int] | None = None,
    tasks: str = "test",
    seed: int | None = None,
    sample_latent: bool = True,
) -> AdaptationResult:
    """Algorithm 2 on held-out tasks: per task, an episode on the prior, then after every episode the posterior of
    all the task's transitions so far; no gradient step, and no parameter changes (checked).

    :param model: a trained VIBMetaSAC
    :param env: env id, gym env or VecEnv of the family (None: the model's env); with several sub-envs, tasks
        run in parallel
    :param n_episodes: episodes per task (the first on the prior)
    :param deterministic: deterministic actions (the policy's mean action)
    :param sample_latent: act on a sample z ~ q(z|c) drawn once per episode, as PEARL does (posterior
        sampling: the first episode explores with a z from the prior); False acts on the mean, z = 0 first
    :param n_tasks: only the first ``n_tasks`` of the chosen tasks
    :param task_ids: explicit task ids (overrides ``tasks``)
    :param tasks: "test" (held-out tasks, the default) or "train"
    :param seed: seed of the env resets
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}.")
    wrapper = make_task_env(model, env)
    if task_ids is None:
        if tasks not in ("test", "train"):
            raise ValueError(f"tasks must be 'test' or 'train', got {tasks!r}.")
        task_ids = wrapper.test_task_ids if tasks == "test" else wrapper.train_task_ids
    ids = np.asarray(task_ids, dtype=np.int64)[:n_tasks]
    if len(ids) == 0:
        raise ValueError("No task to evaluate on: the env has no test tasks (n_test_tasks=0) or n_tasks=0.")
    before = parameter_fingerprint(model)
    n_envs = wrapper.num_envs
    returns = np.zeros((len(ids), n_episodes))
    lengths = np.zeros((len(ids), n_episodes), dtype=np.int64)
    if seed is not None:
        wrapper.seed(seed)
    for start in range(0, len(ids), n_envs):
        chunk = ids[start : start + n_envs]
        rows = slice(start, start + len(chunk))
        returns[rows], lengths[rows] = _adapt_on_tasks(model, wrapper, chunk, n_episodes, deterministic, sample_latent)
    model.policy.reset_latent()
    if any(not th.equal(a, b) for a, b in zip(before, parameter_fingerprint(model), strict=True)):
        raise RuntimeError("A parameter changed during meta-test; evaluate_adaptation must not train the model.")
    return AdaptationResult(ids, returns, lengths, [wrapper.tasks[i] for i in ids])


def _adapt_on_tasks(
    model: VIBMetaSAC, env: MultiTaskVecEnv, chunk: np.ndarray, n_episodes: int, deterministic: bool, sample: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Run ``n_episodes`` on each task of ``chunk`` (one per sub-env), re-inferring z after each episode."""
    n_envs, n = env.num_envs, len(chunk)
    env.set_task_ids(np.resize(chunk, n_envs))
    policy = model.policy
    policy.reset_latent(n_envs)
    empty = np.zeros((0, 2 * env.obs_dim + env.action_dim + 1), dtype=np.float32)
    contexts: list[list[np.ndarray]] = [[] for _ in range(n_envs)]
    returns, lengths = np.zeros((n, n_episodes)), np.zeros((n, n_episodes), dtype=np.int64)
    for episode in range(n_episodes):
        if sample or episode > 0:
            policy.adapt([np.stack(c) if c else empty for c in contexts], sample=sample)
        obs = env.reset()
        running = np.ones(n_envs, dtype=bool)
        while running[:n].any():
            actions, _ = policy.predict(obs, deterministic=deterministic)
            new_obs, rewards, dones, infos = env.step(actions)
            for i in np.flatnonzero(running):
                next_obs = infos[i]["terminal_observation"] if dones[i] else new_obs[i]
                contexts[i].append(np.concatenate([obs[i], actions[i], [rewards[i]], next_obs]).astype(np.float32))
                if i < n:
                    returns[i, episode] += rewards[i]
                    lengths[i, episode] += 1
            running &= ~dones
            obs = new_obs
    return returns, lengths
