"""Reward shaping wrappers (Appendix D), paying the reward of the state a step leaves."""

from __future__ import annotations

import gymnasium as gym

__all__ = ["DepartureShapedReward"]


class DepartureShapedReward(gym.Wrapper):
    """Replace the reward by ``shaping(s_t)``, the shaped value of the observation *left*.

    Departure convention (TorchRL/Gymnasium): r_t is a function of (s_t, a_t), so that the
    analytic reward module for γ-MVE is exactly ``shaping(observation)``. The original reward
    is kept in ``info["original_reward"]``.

    Example (MountainCarContinuous with ``r = x``):

        >>> import gymnasium as gym
        >>> env = DepartureShapedReward(gym.make("MountainCarContinuous-v0"), lambda o: o[0])
        >>> obs, _ = env.reset(seed=0)
        >>> _, reward, *_ = env.step([0.0])
        >>> bool(reward == obs[0])
        True
    """

    def __init__(self, env: gym.Env, shaping) -> None:
        super().__init__(env)
        self.shaping = shaping
        self._last_obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return obs, info

    def step(self, action):
        if self._last_obs is None:
            raise RuntimeError("call reset before step")
        reward = float(self.shaping(self._last_obs))
        obs, original, terminated, truncated, info = self.env.step(action)
        info = dict(info, original_reward=original)
        self._last_obs = obs
        return obs, reward, terminated, truncated, info
