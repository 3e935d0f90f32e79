"""Environments whose reward is one goal reward of the reward transfer family, registered so
that the SAC recipe (and every env builder of the library) can train and evaluate on them.

A goal env is its base env (dynamics, episode length, starts) with the reward replaced by
r_k(s) = exp(−‖φ(s) − g_k‖² / 2σ²) of the state left (:mod:`benchmarks.transfer.rewards`), the
goal g_k the k-th of :func:`~benchmarks.transfer.rewards.goals_for` drawn with ``seed``
(seed 0: the reward transfer benchmark's held-out goals).

Example:
    >>> name = register_goal_env("pendulum", seed=0, index=3, num_goals=16)
    >>> name
    'pendulum_goal_s0_3'
    >>> from torchrl_gamma.envs import make_env
    >>> td = make_env(name, seed=0).rollout(3)
    >>> bool(((td["next", "reward"] > 0) & (td["next", "reward"] <= 1)).all())
    True
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from benchmarks.transfer.rewards import goal_rewards, goals_for
from torchrl_gamma import AnalyticReward
from torchrl_gamma.envs import ENVIRONMENTS

__all__ = ["goal_env_name", "goal_reward_module", "register_goal_env"]


def goal_env_name(env: str, seed: int, index: int) -> str:
    return f"{env}_goal_s{seed}_{index}"


def goal_reward_module(env: str, goal: torch.Tensor) -> AnalyticReward:
    """r(s) of one goal ``[2]`` as a reward module writing ``reward [*B, 1]``."""
    goal = torch.as_tensor(goal, dtype=torch.float32).reshape(1, 2)
    return AnalyticReward(lambda o, a: goal_rewards(env, o, goal.to(o.device)))


def register_goal_env(env: str, seed: int, index: int, num_goals: int) -> str:
    """Register (once) and return the name of ``env`` with the goal reward ``index`` of the
    ``num_goals`` drawn with ``seed``."""
    if not 0 <= index < num_goals:
        raise ValueError(f"goal index {index} is not among the {num_goals} goals")
    name = goal_env_name(env, seed, index)
    if name not in ENVIRONMENTS:
        goal = goals_for(env, num_goals, seed)[index]

        def shaping(obs, goal=goal):
            o = torch.as_tensor(np.asarray(obs), dtype=torch.float32).reshape(1, -1)
            return float(goal_rewards(env, o, goal.reshape(1, 2))[0, 0])

        base = ENVIRONMENTS[env]
        ENVIRONMENTS[name] = dataclasses.replace(
            base,
            name=name,
            description=f"{base.description}; reward: goal {index} of seed {seed} ({goal.tolist()})",
            shaping=shaping,
            analytic_reward=lambda goal=goal: goal_reward_module(env, goal),
        )
    return name
