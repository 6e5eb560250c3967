"""The policy and the baseline of the gradient-based meta-RL baselines (MAML-TRPO, ProMP).

- :class:`GaussianMLPPolicy`: a tanh-free diagonal Gaussian over actions, mean from an MLP with tanh hidden layers
  and a state-independent learned log standard deviation (the policy of MAML's and ProMP's papers: hidden sizes
  (64, 64), initial std 1). Every computation takes an optional parameter dict, evaluated with
  ``torch.func.functional_call``, so that an adapted parameter set (the result of an inner step, still attached to
  the graph of the meta-parameters) is a plain dict of tensors.
- :class:`LinearFeatureBaseline`: the value baseline of Duan et al. 2016, a ridge regression of the discounted
  return on ``[s, s^2, t, t^2, t^3, 1]`` (``s`` clipped to [-10, 10], ``t`` = time step / 100), fitted per task.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import torch
from torch import nn
from torch.func import functional_call

Params = dict[str, torch.Tensor]


class GaussianMLPPolicy(nn.Module):
    """A diagonal Gaussian policy ``N(mu(s), diag(exp(log_std))^2)`` with no squashing.

    :param obs_dim: observation size
    :param action_dim: action size
    :param hidden_sizes: hidden layer widths (``()`` gives a linear-Gaussian policy)
    :param init_std: initial standard deviation of every action dimension
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: tuple[int, ...] = (64, 64), init_std: float = 1.0):
        super().__init__()
        if init_std <= 0:
            raise ValueError(f"init_std must be > 0, got {init_std}.")
        layers: list[nn.Module] = []
        width = obs_dim
        for size in hidden_sizes:
            layers += [nn.Linear(width, size), nn.Tanh()]
            width = size
        layers.append(nn.Linear(width, action_dim))
        self.mean_net = nn.Sequential(*layers)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(np.log(init_std))))
        self.obs_dim = obs_dim
        self.action_dim = action_dim

    def params(self) -> Params:
        """The meta-parameters as a dict (the tensors themselves, not copies)."""
        return dict(self.named_parameters())

    def _forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.mean_net(obs), self.log_std.expand(*obs.shape[:-1], self.action_dim)

    def mean_log_std(self, obs: torch.Tensor, params: Params | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std of the action distribution at ``obs`` under ``params`` (default: the module's own)."""
        if params is None:
            return self._forward(obs)
        return functional_call(self, params, (obs,), kwargs=None, strict=True)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # used by functional_call
        return self._forward(obs)

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor, params: Params | None = None) -> torch.Tensor:
        """Log density of ``actions`` at ``obs`` (summed over action dimensions)."""
        mean, log_std = self.mean_log_std(obs, params)
        return gaussian_log_prob(mean, log_std, actions)

    def kl_from(
        self, obs: torch.Tensor, old_mean: torch.Tensor, old_log_std: torch.Tensor, params: Params | None = None
    ) -> torch.Tensor:
        """Per-sample ``KL(old || pi_params)`` at ``obs``, for an old distribution given by its mean and log std."""
        mean, log_std = self.mean_log_std(obs, params)
        return gaussian_kl(old_mean, old_log_std, mean, log_std)


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Log density of a diagonal Gaussian, summed over the last dimension."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)


def gaussian_kl(mean_p: torch.Tensor, log_std_p: torch.Tensor, mean_q: torch.Tensor, log_std_q: torch.Tensor):
    """``KL(p || q)`` of two diagonal Gaussians, summed over the last dimension."""
    var_p, var_q = torch.exp(2 * log_std_p), torch.exp(2 * log_std_q)
    return (log_std_q - log_std_p + (var_p + (mean_p - mean_q).pow(2)) / (2 * var_q) - 0.5).sum(-1)


class LinearFeatureBaseline:
    """Duan et al.'s linear-feature value baseline, fitted by damped least squares on one task's episodes.

    :param reg_coeff: ridge coefficient; multiplied by 10 (up to 5 times) while the damped Gram matrix is not
        positive definite or the solution not finite (after 5 failures the baseline stays unfitted: zeros)
    """

    def __init__(self, reg_coeff: float = 1e-5):
        self.reg_coeff = reg_coeff
        self.coeffs: np.ndarray | None = None

    @staticmethod
    def features(obs: np.ndarray) -> np.ndarray:
        """Features of time-major observations ``(T, n_episodes, obs_dim)`` -> ``(T, n_episodes, 2 obs_dim + 4)``."""
        obs = np.clip(obs, -10.0, 10.0)
        t = np.broadcast_to((np.arange(obs.shape[0]) / 100.0)[:, None, None], (*obs.shape[:2], 1))
        return np.concatenate([obs, obs**2, t, t**2, t**3, np.ones_like(t)], axis=-1)

    def fit(self, obs: np.ndarray, returns: np.ndarray, mask: np.ndarray) -> None:
        """Fit on the valid steps (``mask``) of ``obs`` ``(T, n, d)`` to the discounted ``returns`` ``(T, n)``."""
        feats = self.features(obs)[mask]
        target = returns[mask]
        gram, rhs = feats.T @ feats, feats.T @ target
        reg = self.reg_coeff
        self.coeffs = None
        for _ in range(5):
            try:  # gram + reg I is symmetric positive definite: a Cholesky solve, several times faster than lstsq
                coeffs = scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram + reg * np.eye(len(gram))), rhs)
            except np.linalg.LinAlgError:
                coeffs = None
            if coeffs is not None and np.all(np.isfinite(coeffs)):
                self.coeffs = coeffs
                return
            reg *= 10

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """Baseline values ``(T, n)``; zeros before the first fit."""
        if self.coeffs is None:
            return np.zeros(obs.shape[:2])
        return self.features(obs) @ self.coeffs
