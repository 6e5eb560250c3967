"""Checks of VIBMetaSAC's arguments, run before anything is built: errors name the problem and the fix."""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING

from gymnasium import spaces

if TYPE_CHECKING:
    from sb3_vib.vib_meta_sac import VIBMetaSAC


def validate_hyperparameters(model: VIBMetaSAC) -> None:
    """Raise early, naming the problem and the fix, on hyperparameters VIBMetaSAC cannot train with."""
    if not isinstance(model.action_space, spaces.Box):
        raise ValueError(
            f"VIBMetaSAC needs a continuous Box action space, got {model.action_space}: it is a soft actor-critic "
            "for continuous control; use a continuous-action version of the task family."
        )
    if not isinstance(model.observation_space, spaces.Box) or len(model.observation_space.shape) != 1:
        raise ValueError(
            f"VIBMetaSAC needs a flat Box observation space, got {model.observation_space}: Dict and image "
            "observations are not supported yet; flatten them with gymnasium.wrappers.FlattenObservation."
        )
    sizes = (
        "batch_size",
        "meta_batch_size",
        "context_batch_size",
        "tasks_per_iteration",
        "latent_dim",
        "buffer_size",
        "target_update_interval",
    )
    for name in sizes:
        if int(getattr(model, name)) <= 0:
            raise ValueError(f"{name} must be a positive integer, got {getattr(model, name)}.")
    for name in ("initial_steps_per_task", "prior_steps", "posterior_steps", "gradient_steps"):
        if int(getattr(model, name)) < 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(model, name)}.")
    if model.target_kl is not None and model.target_kl <= 0:
        raise ValueError(f"target_kl (I_c) must be > 0 nats, got {model.target_kl}; use None to keep beta fixed.")
    if model.kl_weight < 0:
        raise ValueError(f"kl_weight (beta) must be >= 0, got {model.kl_weight}.")
    if model.initial_steps_per_task == 0 and model.prior_steps == 0:
        raise ValueError("initial_steps_per_task and prior_steps are both 0: the encoder would never get context.")
    known = set(inspect.signature(model.policy_class.__init__).parameters) - {
        "self",
        "observation_space",
        "action_space",
        "lr_schedule",
    }
    own = {"latent_dim", "use_next_obs_in_context"}
    unknown = sorted(set(model.policy_kwargs) - (known - own))
    if unknown:
        hint = " (set it as a VIBMetaSAC argument instead)" if set(unknown) & own else ""
        raise ValueError(
            f"Unknown policy_kwargs {unknown}{hint}; {model.policy_class.__name__} accepts {sorted(known - own)}."
        )


def check_context_supply(model: VIBMetaSAC) -> None:
    """The context batch must fit what collection gives a task."""
    supply = max(model.initial_steps_per_task, model.prior_steps)
    if model.context_batch_size > max(supply, 1) * 10:
        raise ValueError(
            f"context_batch_size={model.context_batch_size} is far above the {supply} context transitions that "
            "collection gives a task (max(initial_steps_per_task, prior_steps)); lower context_batch_size."
        )
