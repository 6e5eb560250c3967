"""ProMP (Rothfuss et al. 2019): MAML with the low-variance-curvature inner objective and a clipped outer objective.

Per meta-iteration, ``n_steps`` Adam steps on the same samples, each re-running the inner step from the current
``theta`` with the LVC objective ``J_in_i(theta) = mean pi_theta(a|s) / pi_old(a|s) A_i`` (pre-update samples)::

    r_i(theta)      = pi_theta'_i(a|s) / pi_old'_i(a|s)                                  (post-update samples)
    J_ProMP(theta)  = mean_i mean min(r_i A'_i, clip(r_i, 1 - eps, 1 + eps) A'_i)
                      - eta * mean_i mean_s KL(pi_old(.|s) || pi_theta(.|s))            (pre-update samples)

At the sampling parameters (first step: ``r_i = 1``, the KL at its minimum) its gradient is the paper's LVC
meta-gradient ``mean_i (I + lr * H_LVC_i) grad_theta' J_post_i`` with ``H_LVC_i = mean((hess log pi +
grad log pi grad log pi^T) A_i)``; the clip and the KL penalty keep later steps near the sampling policies
(a trust region without second-order optimisation). Defaults from ProMP's MuJoCo run script: inner step 0.1,
Adam 1e-3, 5 steps, eps 0.3, fixed eta 5e-4, meta-batch 40, 20 episodes per task.
"""

from __future__ import annotations

from typing import Any

import torch

from sb3_vib.baselines.meta import MetaBatch, MetaPolicyGradient, mean_kl, post_update_log_ratio
from sb3_vib.baselines.sampler import TaskSampler


class ProMP(MetaPolicyGradient):
    """ProMP's clipped LVC meta-objective with a KL penalty on the pre-update policy.

    :param sampler: the episode sampler of the task family (its meta-batch is ``sampler.tasks_per_batch``)
    :param learning_rate: Adam step size of the meta-parameters (ProMP code: 1e-3)
    :param n_steps: optimisation steps per meta-iteration on the same samples (``num_promp_steps``: 5)
    :param clip_eps: clipping range of the post-update likelihood ratio (0.3)
    :param inner_kl_penalty: ``eta``, the weight of the pre-update KL penalty (``init_inner_kl_penalty``: 5e-4,
        not adapted, as in the run script)
    :param kwargs: passed to :class:`~sb3_vib.baselines.meta.MetaPolicyGradient` (``inner_lr``, ``hidden_sizes``,
        ``gamma``, ``seed``; the inner objective is ``"likelihood_ratio"``, the LVC objective)
    """

    def __init__(
        self,
        sampler: TaskSampler,
        learning_rate: float = 1e-3,
        n_steps: int = 5,
        clip_eps: float = 0.3,
        inner_kl_penalty: float = 5e-4,
        **kwargs: Any,
    ):
        kwargs.setdefault("inner_kind", "likelihood_ratio")
        super().__init__(sampler, **kwargs)
        self.n_steps = n_steps
        self.clip_eps = clip_eps
        self.inner_kl_penalty = inner_kl_penalty
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=learning_rate)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.optimizer.load_state_dict(state["optimizer"])

    def objective(self, batch: MetaBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(``J_ProMP(theta)`` to maximise, the mean pre-update KL), both differentiable in ``theta``."""
        adapted = self.adapt(batch.pre)
        log_ratios = post_update_log_ratio(self.policy, adapted, batch.post)
        terms = []
        for log_ratio, b in zip(log_ratios, batch.post, strict=True):
            ratio = torch.exp(log_ratio)
            clipped = torch.clamp(ratio, 1 - self.clip_eps, 1 + self.clip_eps)
            terms.append(torch.minimum(ratio * b.advantages, clipped * b.advantages).mean())
        inner_kl = mean_kl(self.policy, self.policy.params(), batch.pre)
        return torch.stack(terms).mean() - self.inner_kl_penalty * inner_kl, inner_kl

    def outer_update(self, batch: MetaBatch) -> dict[str, float]:
        first = last = 0.0
        inner_kl = torch.zeros(())
        for step in range(self.n_steps):
            objective, inner_kl = self.objective(batch)
            self.optimizer.zero_grad()
            (-objective).backward()
            self.optimizer.step()
            first = float(objective.detach()) if step == 0 else first
            last = float(objective.detach())
        return {"objective_first": first, "objective_last": last, "inner_kl": float(inner_kl.detach())}
