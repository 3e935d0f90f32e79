"""Environments of the paper (Appendix D) with their analytic rewards, as TorchRL envs."""

from torchrl_gamma.envs.acrobot import ContinuousAcrobotEnv, acrobot_shaped_reward
from torchrl_gamma.envs.registry import (
    ENVIRONMENTS,
    EnvironmentSpec,
    make_env,
    make_gym_env,
    reward_module_for,
)
from torchrl_gamma.envs.shaping import DepartureShapedReward
from torchrl_gamma.envs.workers import WORKER_SEED_STRIDE, WorkerEnv

__all__ = [
    "ENVIRONMENTS",
    "ContinuousAcrobotEnv",
    "DepartureShapedReward",
    "EnvironmentSpec",
    "WORKER_SEED_STRIDE",
    "WorkerEnv",
    "acrobot_shaped_reward",
    "make_env",
    "make_gym_env",
    "reward_module_for",
]
