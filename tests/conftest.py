"""Shared fixtures: tiny VIBMetaSAC models on PointGoal-v0 that train in seconds."""

from __future__ import annotations

from typing import Any

import pytest
import torch as th

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib import VIBMetaSAC

th.set_num_threads(1)

TINY: dict[str, Any] = dict(
    initial_steps_per_task=20,
    prior_steps=20,
    posterior_steps=20,
    tasks_per_iteration=2,
    gradient_steps=4,
    meta_batch_size=4,
    batch_size=16,
    context_batch_size=8,
    n_train_tasks=6,
    n_test_tasks=3,
    use_next_obs_in_context=True,
    policy_kwargs=dict(net_arch=[16, 16], encoder_net_arch=[16, 16]),
)


def tiny_model(env: Any = "PointGoal-v0", **overrides: Any) -> VIBMetaSAC:
    kwargs = {**TINY, "seed": 0, **overrides}
    return VIBMetaSAC("MlpPolicy", env, **kwargs)


@pytest.fixture
def trained_tiny() -> VIBMetaSAC:
    model = tiny_model()
    model.learn(300)
    return model
