r"""The reward transfer benchmark's rewards: the env's own and K held-out goal rewards.

A held-out reward is a radial basis function of a task feature φ(s) around a goal g_k,

.. math:: r_k(s) = \exp\!\left(-\frac{\lVert \phi(s) - g_k \rVert^2}{2\sigma^2}\right) \in (0, 1],

a reward of the state left (departure convention, no action term), so that the policy's value
for it is Q_k(s, a) = r_k(s) + γ/(1−γ) E_{s_e∼μ(·|s, a; γ)}[r_k(s_e)]. Features and goals:

* Pendulum: φ = (cos θ, sin θ), the pole's direction; goals at angles drawn uniformly.
* Acrobot: φ = the tip's position (x, y) = (sin θ0 + sin(θ0+θ1), −cos θ0 − cos(θ0+θ1)), with
  unit links; goals drawn uniformly in the disk of radius 2 it reaches.
* Reacher: φ = the fingertip's position (target + (fingertip − target)); goals drawn uniformly
  in the disk of radius 0.2 the two links (0.1 + 0.11) reach.

Goals come from a fixed seed (:func:`goals_for`), never from the data or a model: no method
sees them before it is evaluated on them (the critics are trained for them, but only once
they are fixed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule

from benchmarks.prediction.truth import prediction_reward

__all__ = ["FEATURES", "goal_rewards", "goals_for", "reward_family"]


def _pendulum(obs: torch.Tensor) -> torch.Tensor:
    return obs[..., 0:2]


def _acrobot_tip(obs: torch.Tensor) -> torch.Tensor:
    c0, s0, c1, s1 = (obs[..., i] for i in range(4))
    c01, s01 = c0 * c1 - s0 * s1, s0 * c1 + c0 * s1  # cos, sin of θ0 + θ1
    return torch.stack([s0 + s01, -c0 - c01], -1)


def _reacher_fingertip(obs: torch.Tensor) -> torch.Tensor:
    return obs[..., 4:6] + obs[..., 8:10]


@dataclass(frozen=True)
class Feature:
    """A task feature φ(s) ``[*B, 2]``, how its goals are drawn and the RBF width σ."""

    fn: object
    goals: str  # "circle": unit vectors at uniform angles; "disk": uniform in a disk
    radius: float  # of the circle or disk
    sigma: float


FEATURES = {
    "pendulum": Feature(_pendulum, "circle", 1.0, 0.5),
    "acrobot": Feature(_acrobot_tip, "disk", 2.0, 0.5),
    "reacher": Feature(_reacher_fingertip, "disk", 0.2, 0.05),
}


def _feature(env: str) -> Feature:
    if env not in FEATURES:
        raise ValueError(f"no held-out rewards for env {env!r}; choose from {sorted(FEATURES)}")
    return FEATURES[env]


def goals_for(env: str, num_goals: int, seed: int = 0) -> torch.Tensor:
    """``num_goals`` goals ``[K, 2]`` for ``env``'s feature, drawn with ``seed``.

    Example:
        >>> g = goals_for("acrobot", 16)
        >>> g.shape, bool(g.norm(dim=-1).max() <= 2.0)
        (torch.Size([16, 2]), True)
        >>> torch.equal(g, goals_for("acrobot", 16))  # a fixed seed: the same goals
        True
    """
    if not (isinstance(num_goals, int) and num_goals >= 0):
        raise ValueError(f"num_goals must be an integer >= 0, got {num_goals!r}")
    feature = _feature(env)
    g = torch.Generator().manual_seed(seed)
    angle = torch.rand(num_goals, generator=g, dtype=torch.float64) * 2 * math.pi
    radius = torch.full_like(angle, feature.radius)
    if feature.goals == "disk":  # uniform in area
        radius = feature.radius * torch.rand(num_goals, generator=g, dtype=torch.float64).sqrt()
    return torch.stack([radius * angle.cos(), radius * angle.sin()], -1).float()


def goal_rewards(env: str, obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """r_k(s) ``[*B, K]`` of observations ``[*B, obs_dim]`` for goals ``[K, 2]``.

    Example:
        >>> obs = torch.tensor([[1.0, 0.0, 0.0]])  # Pendulum, upright
        >>> r = goal_rewards("pendulum", obs, torch.tensor([[1.0, 0.0], [-1.0, 0.0]]))
        >>> r[0, 0].item(), round(r[0, 1].item() / math.exp(-8), 6)  # chord 2, σ = 0.5
        (1.0, 1.0)
    """
    feature = _feature(env)
    phi = feature.fn(obs)  # [*B, 2]
    d2 = (phi.unsqueeze(-2) - goals).pow(2).sum(-1)  # [*B, K]
    return torch.exp(-d2 / (2 * feature.sigma**2))


def reward_family(env: str, num_goals: int, seed: int = 0) -> TensorDictModule:
    """The benchmark's rewards as one module writing ``reward`` ``[*B, 1 + K]``: column 0 the
    env's own reward (:func:`~benchmarks.prediction.truth.prediction_reward`, the one the
    prediction benchmark's value metric uses), columns 1..K the held-out goal rewards.

    Example:
        >>> from tensordict import TensorDict
        >>> rewards = reward_family("pendulum", 16)
        >>> td = TensorDict(observation=torch.randn(5, 3), action=torch.zeros(5, 1),
        ...                 batch_size=[5])
        >>> rewards(td)["reward"].shape
        torch.Size([5, 17])
    """
    own = prediction_reward(env)
    goals = goals_for(env, num_goals, seed)
    own_key = own.out_keys[0]

    def rewards(observation, action):
        from tensordict import TensorDict

        td = TensorDict(observation=observation, action=action, batch_size=observation.shape[:-1])
        return torch.cat([own(td).get(own_key), goal_rewards(env, observation, goals)], -1)

    return TensorDictModule(rewards, in_keys=["observation", "action"], out_keys=["reward"])
