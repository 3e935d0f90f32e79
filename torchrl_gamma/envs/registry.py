"""The environments of the paper's experiments (Appendix D), as TorchRL envs with their rewards."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import Compose, DoubleToFloat, GymWrapper, RewardSum, StepCounter, TransformedEnv

from torchrl_gamma.envs.acrobot import acrobot_shaped_reward
from torchrl_gamma.envs.shaping import DepartureShapedReward
from torchrl_gamma.modules.reward import AnalyticReward, PendulumReward

__all__ = ["ENVIRONMENTS", "EnvironmentSpec", "make_env", "make_gym_env", "reward_module_for"]

ACROBOT_ID = "torchrl_gamma/ContinuousAcrobot-v0"
if ACROBOT_ID not in gym.registry:
    gym.register(
        id=ACROBOT_ID,
        entry_point="torchrl_gamma.envs.acrobot:ContinuousAcrobotEnv",
        max_episode_steps=500,
    )


@dataclass(frozen=True)
class EnvironmentSpec:
    """How to build one environment and, if its reward is a known function of (s, a), that."""

    name: str
    gym_id: str
    description: str
    shaping: Callable | None = None  # departure-convention reward replacing the env's own
    analytic_reward: Callable[[], AnalyticReward] | None = None
    angle_pairs: tuple = ()  # (i_cos, i_sin) observation entries encoding an angle
    constant_dims: tuple = ()  # observation entries the dynamics never change in an episode
    # observation tensor [..., obs_dim] -> the same with the entries that are functions of the
    # others recomputed (a valid state is left unchanged)
    derived: Callable | None = None
    # observation [..., obs_dim] (numpy) -> simulator state, for set_state / Monte Carlo
    state_from_observation: Callable | None = None
    requires: str | None = None  # the simulator package an extra installs (e.g. mujoco)

    def check_installed(self) -> None:
        """Raise a clear error when the simulator this env needs is not installed."""
        if self.requires is not None and importlib.util.find_spec(self.requires) is None:
            raise gym.error.DependencyNotInstalled(
                f"environment {self.name!r} ({self.gym_id}) is simulated by {self.requires}, "
                f"which is not installed: python -m pip install 'torchrl-gamma[{self.requires}]'"
            )

    def make_gym(self, **kwargs) -> gym.Env:
        self.check_installed()
        env = gym.make(self.gym_id, **kwargs)
        return DepartureShapedReward(env, self.shaping) if self.shaping is not None else env


def _reacher_state(o: np.ndarray) -> np.ndarray:
    """Reacher-v5's MuJoCo state (qpos, qvel) ``[..., 8]`` from its observation ``[..., 10]``
    = (cos θ, sin θ, target xy, θ̇, fingertip − target xy): qpos = (θ0, θ1, target xy), qvel =
    (θ̇0, θ̇1, 0, 0) — the target never moves (its joints start at rest and have no actuator)."""
    return np.concatenate(
        [
            np.arctan2(o[..., 2:4], o[..., 0:2]),
            o[..., 4:6],
            o[..., 6:8],
            np.zeros_like(o[..., :2]),
        ],
        -1,
    )


REACHER_LINKS = (0.1, 0.11)  # Reacher-v5's link lengths: shoulder to elbow, elbow to fingertip


def reacher_derived(x: torch.Tensor) -> torch.Tensor:
    """Reacher-v5 observations ``[..., 10]`` with ``fingertip − target`` recomputed from the
    joint angles by forward kinematics, tip = l₀ (cos θ₀, sin θ₀) + l₁ (cos(θ₀+θ₁), sin(θ₀+θ₁)):
    a γ-model's sample keeps its arm and its fingertip consistent.

    Example:
        >>> o = torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 9.0, 9.0]])
        >>> [round(v, 4) for v in reacher_derived(o)[0, 8:].tolist()]  # tip (0.21, 0) − target
        [0.11, 0.0]
    """
    c0, c1, s0, s1 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    c01, s01 = c0 * c1 - s0 * s1, s0 * c1 + c0 * s1
    (l0, l1) = REACHER_LINKS
    tip = torch.stack([l0 * c0 + l1 * c01, l0 * s0 + l1 * s01], -1)
    return torch.cat([x[..., :8], tip - x[..., 4:6]], -1)


ENVIRONMENTS: dict[str, EnvironmentSpec] = {
    spec.name: spec
    for spec in [
        EnvironmentSpec(
            "pendulum",
            "Pendulum-v1",
            "swing-up, 3-D obs, 1-D torque, 200 steps",
            analytic_reward=PendulumReward,
            angle_pairs=((0, 1),),
            state_from_observation=lambda o: np.stack(
                [np.arctan2(o[..., 1], o[..., 0]), o[..., 2]], -1
            ),
        ),
        EnvironmentSpec(
            "mountaincar",
            "MountainCarContinuous-v0",
            "2-D obs, 1-D force, shaped reward r = x of the state left, 999 steps",
            shaping=lambda o: o[0],
            analytic_reward=lambda: AnalyticReward(lambda o, a: o[..., 0]),
            state_from_observation=lambda o: np.array(o, dtype=np.float64),
        ),
        EnvironmentSpec(
            "acrobot",
            ACROBOT_ID,
            "continuous-torque Acrobot, 6-D obs, shaped reward -cos θ0 - cos(θ0+θ1), 500 steps",
            analytic_reward=lambda: AnalyticReward(lambda o, a: acrobot_shaped_reward(o)),
            angle_pairs=((0, 1), (2, 3)),
            state_from_observation=lambda o: np.stack(
                [
                    np.arctan2(o[..., 1], o[..., 0]),
                    np.arctan2(o[..., 3], o[..., 2]),
                    o[..., 4],
                    o[..., 5],
                ],
                -1,
            ),
        ),
        EnvironmentSpec(
            "reacher",
            "Reacher-v5",
            "MuJoCo 2-link arm, 10-D obs; reward paid on the state arrived at: learned reward",
            angle_pairs=((0, 2), (1, 3)),
            constant_dims=(4, 5),  # the target
            derived=reacher_derived,
            state_from_observation=_reacher_state,
            requires="mujoco",
        ),
        EnvironmentSpec(
            "halfcheetah",
            "HalfCheetah-v5",
            "MuJoCo, 17-D obs, 6-D action; reward uses x-displacement: learned reward",
            requires="mujoco",
        ),
    ]
}


def _spec(name: str) -> EnvironmentSpec:
    if name not in ENVIRONMENTS:
        raise ValueError(
            f"unknown environment {name!r}; choose one of {sorted(ENVIRONMENTS)} "
            "(e.g. env=pendulum on the recipe's command line)"
        )
    return ENVIRONMENTS[name]


def make_gym_env(name: str, **kwargs) -> gym.Env:
    """The Gymnasium env (with its shaping) of ``name``."""
    return _spec(name).make_gym(**kwargs)


def make_env(name: str, *, seed: int | None = None, device="cpu") -> TransformedEnv:
    """TorchRL env for ``name``: float32 observations, step counter, episode return sum."""
    env = GymWrapper(make_gym_env(name), device=device)
    env = TransformedEnv(env, Compose(DoubleToFloat(), StepCounter(), RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    return env


def reward_module_for(name: str) -> AnalyticReward:
    """The analytic reward module of ``name`` (departure convention), or a clear error."""
    spec = _spec(name)
    if spec.analytic_reward is None:
        raise ValueError(
            f"environment {name!r} has no analytic reward of (observation, action) "
            f"({spec.description}); use the learned reward model (gmve.reward=learned)"
        )
    return spec.analytic_reward()
