"""Task families, registered as gymnasium environments on ``import sb3_vib``."""

from __future__ import annotations

import gymnasium as gym

from sb3_vib.envs.point import PointGoalEnv
from sb3_vib.envs.task_api import TASK_API_METHODS, Task, TaskEnvMixin, missing_task_methods

# id -> (entry point, max_episode_steps, kwargs)
ENV_SPECS: dict[str, tuple[str, int, dict]] = {
    "PointGoal-v0": ("sb3_vib.envs.point:PointGoalEnv", 20, {}),
    "PointGoalSparse-v0": ("sb3_vib.envs.point:PointGoalEnv", 20, {"sparse": True}),
    # MuJoCo families on gymnasium's v5 models, horizon 200 (the paper's maximum path length)
    "HalfCheetahVel-v0": ("sb3_vib.envs.velocity:HalfCheetahVelEnv", 200, {}),
    "HalfCheetahFwdBack-v0": ("sb3_vib.envs.direction:HalfCheetahFwdBackEnv", 200, {}),
    "Walker2dVel-v0": ("sb3_vib.envs.velocity:Walker2dVelEnv", 200, {}),
    "AntFwdBack-v0": ("sb3_vib.envs.direction:AntFwdBackEnv", 200, {}),
    "AntDir-v0": ("sb3_vib.envs.direction:AntDirEnv", 200, {}),
    "AntGoal-v0": ("sb3_vib.envs.goal:AntGoalEnv", 200, {}),
    "HumanoidDir-v0": ("sb3_vib.envs.direction:HumanoidDirEnv", 200, {}),
    "HopperParams-v0": ("sb3_vib.envs.params:HopperParamsEnv", 200, {}),
    "Walker2dParams-v0": ("sb3_vib.envs.params:Walker2dParamsEnv", 200, {}),
    "AntParams-v0": ("sb3_vib.envs.params:AntParamsEnv", 200, {}),
}


def register_envs() -> None:
    """Register every task family with gymnasium (idempotent)."""
    for env_id, (entry_point, horizon, kwargs) in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry_point, max_episode_steps=horizon, kwargs=kwargs)


__all__ = [
    "ENV_SPECS",
    "TASK_API_METHODS",
    "PointGoalEnv",
    "Task",
    "TaskEnvMixin",
    "missing_task_methods",
    "register_envs",
]
