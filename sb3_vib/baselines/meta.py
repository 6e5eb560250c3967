"""What MAML-TRPO and ProMP share: the meta-iteration's sampling, the adaptation, and the meta-test protocol.

One meta-iteration: sample ``meta_batch_size`` train tasks; on each, sample episodes with the meta-parameters
``theta`` (pre-update), take one inner policy-gradient step to ``theta'_i``, sample episodes with ``theta'_i``
(post-update); then the subclass's :meth:`MetaPolicyGradient.outer_update` changes ``theta`` from both batches.

Meta-test (MAML's and ProMP's protocol): on every held-out test task, sample episodes with ``theta``, take one
inner step, sample episodes with ``theta'``; the score is the mean post-update episode return over test tasks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sb3_vib.baselines.inner import inner_step
from sb3_vib.baselines.policy import GaussianMLPPolicy, Params
from sb3_vib.baselines.sampler import Episodes, TaskBatch, TaskSampler, process_episodes


@dataclass
class MetaBatch:
    """The data of one meta-iteration: per task, the processed pre- and post-update batches."""

    pre: list[TaskBatch]
    post: list[TaskBatch]
    pre_return: float
    post_return: float


class MetaPolicyGradient:
    """Base of the gradient-based meta-RL baselines.

    :param sampler: the episode sampler of the task family (its meta-batch is ``sampler.tasks_per_batch``)
    :param hidden_sizes: hidden layers of the Gaussian MLP policy (papers: (64, 64))
    :param inner_lr: step size of the inner policy-gradient step (papers: 0.1)
    :param inner_kind: inner objective, ``"log_likelihood"`` or ``"likelihood_ratio"`` (see ``inner.py``)
    :param gamma: discount of the advantages (papers: 0.99)
    :param seed: seed of the policy's initialisation and of the task draws
    """

    def __init__(
        self,
        sampler: TaskSampler,
        hidden_sizes: tuple[int, ...] = (64, 64),
        inner_lr: float = 0.1,
        inner_kind: str = "log_likelihood",
        gamma: float = 0.99,
        seed: int = 0,
    ):
        torch.manual_seed(seed)
        self.sampler = sampler
        self.policy = GaussianMLPPolicy(sampler.env.obs_dim, sampler.env.action_dim, hidden_sizes)
        self.inner_lr = inner_lr
        self.inner_kind = inner_kind
        self.gamma = gamma
        self.rng = np.random.default_rng(seed)
        self.meta_train_env_steps = 0
        self.iterations = 0

    @property
    def meta_batch_size(self) -> int:
        return self.sampler.tasks_per_batch

    def adapt(self, pre: list[TaskBatch], params: Params | None = None, create_graph: bool = True) -> list[Params]:
        """One inner step per task from ``params`` (default: the meta-parameters)."""
        params = self.policy.params() if params is None else params
        return [inner_step(self.policy, params, b, self.inner_lr, self.inner_kind, create_graph) for b in pre]

    def _process(self, episodes: list[Episodes], params: list[Params] | None) -> list[TaskBatch]:
        params = params if params is not None else [None] * len(episodes)  # type: ignore[list-item]
        return [process_episodes(self.policy, e, p, self.gamma) for e, p in zip(episodes, params, strict=True)]

    def sample_adapted(self, task_ids: np.ndarray) -> MetaBatch:
        """Pre-update episodes, the inner step, and post-update episodes on each of ``task_ids``."""
        pre_episodes = self.sampler.sample(self.policy, task_ids)
        pre = self._process(pre_episodes, None)
        adapted = self.adapt(pre, create_graph=False)
        post_episodes = self.sampler.sample(self.policy, task_ids, adapted)
        post = self._process(post_episodes, adapted)
        return MetaBatch(pre, post, _mean_return(pre_episodes), _mean_return(post_episodes))

    def train_iteration(self) -> dict[str, Any]:
        """One meta-iteration on ``meta_batch_size`` train tasks, drawn without replacement; a family with fewer
        train tasks (AntFwdBack's 2 directions) fills the batch with repeats, as the original's ``sample_tasks``
        draws its tasks (with replacement), so that an iteration samples as many episodes on every family."""
        ids = self.sampler.train_task_ids
        task_ids = self.rng.choice(ids, size=self.meta_batch_size, replace=len(ids) < self.meta_batch_size)
        steps_before = self.sampler.total_env_steps
        batch = self.sample_adapted(task_ids)
        self.meta_train_env_steps += self.sampler.total_env_steps - steps_before
        info = self.outer_update(batch)
        self.iterations += 1
        return {"pre_return": batch.pre_return, "post_return": batch.post_return, **info}

    def meta_test(self) -> dict[str, float]:
        """The papers' meta-test on every held-out test task: mean return before and after one inner step."""
        steps_before = self.sampler.total_env_steps
        batch = self.sample_adapted(self.sampler.test_task_ids)
        return {
            "return": batch.post_return,
            "pre_update_return": batch.pre_return,
            "env_steps": self.sampler.total_env_steps - steps_before,
        }

    def outer_update(self, batch: MetaBatch) -> dict[str, float]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """What meta-training continues from: the meta-parameters, the counters and every random state it draws
        from (task draws, the sampler's, torch's global generator); plain tensors, dicts and numbers, so that
        ``torch.load(..., weights_only=True)`` reads it back. Subclasses add their optimiser's state."""
        return {
            "policy": self.policy.state_dict(),
            "iterations": self.iterations,
            "meta_train_env_steps": self.meta_train_env_steps,
            "task_draws": self.rng.bit_generator.state,
            "sampler": self.sampler.rng_state(),
            "torch": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` of a learner built with the same sampler config and hyperparameters."""
        self.policy.load_state_dict(state["policy"])
        self.iterations = int(state["iterations"])
        self.meta_train_env_steps = int(state["meta_train_env_steps"])
        self.rng.bit_generator.state = state["task_draws"]
        self.sampler.set_rng_state(state["sampler"])
        torch.set_rng_state(state["torch"])


def post_update_log_ratio(
    policy: GaussianMLPPolicy, adapted: list[Params], post: list[TaskBatch]
) -> list[torch.Tensor]:
    """Per task, ``log pi_theta'(a|s) - log pi_sampling(a|s)`` on the post-update samples."""
    return [policy.log_prob(b.obs, b.actions, p) - b.old_log_prob for p, b in zip(adapted, post, strict=True)]


def mean_kl(policy: GaussianMLPPolicy, params: list[Params] | Params, batches: list[TaskBatch]) -> torch.Tensor:
    """Mean over tasks of the mean ``KL(sampling || pi_params)`` on each task's batch (one dict for all or one each)."""
    per_task = params if isinstance(params, list) else [params] * len(batches)
    kls = [policy.kl_from(b.obs, b.old_mean, b.old_log_std, p).mean() for p, b in zip(per_task, batches, strict=True)]
    return torch.stack(kls).mean()


def _mean_return(episodes: list[Episodes]) -> float:
    return float(np.mean([e.returns().mean() for e in episodes]))
