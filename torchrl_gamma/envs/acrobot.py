"""Acrobot with a 1-D continuous torque and the paper's shaped reward (Appendix D)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv, bound, rk4, wrap

__all__ = ["ContinuousAcrobotEnv", "acrobot_shaped_reward"]


def acrobot_shaped_reward(observation):
    r"""Shaped reward :math:`-\cos\theta_0 - \cos(\theta_0 + \theta_1)` of an Acrobot observation
    ``[cos θ0, sin θ0, cos θ1, sin θ1, θ̇0, θ̇1]`` (numpy or torch, any batch dims)."""
    c0, s0, c1, s1 = (observation[..., i] for i in range(4))
    return -c0 - (c0 * c1 - s0 * s1)


class ContinuousAcrobotEnv(AcrobotEnv):
    """Gymnasium's Acrobot with torque ``u ∈ [-1, 1]`` (continuous, clipped) and shaped reward.

    Reward (departure convention: of the state the step leaves):
    ``r_t = -cos θ0 - cos(θ0 + θ1)`` at s_t. There is no terminal state: the reward already
    pays for height, and ending the episode at the top would punish reaching it. Episodes are
    truncated by the registered time limit (500 steps). Observation: 6-D, as Gymnasium's.
    """

    def __init__(self, render_mode=None):
        super().__init__(render_mode=render_mode)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def step(self, action):
        s = self.state
        if s is None:
            raise RuntimeError("call reset before step")
        reward = float(acrobot_shaped_reward(self._get_ob()))
        torque = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        if self.torque_noise_max > 0:
            torque += self.np_random.uniform(-self.torque_noise_max, self.torque_noise_max)
        ns = rk4(self._dsdt, np.append(s, torque), [0, self.dt])
        ns[0] = wrap(ns[0], -np.pi, np.pi)
        ns[1] = wrap(ns[1], -np.pi, np.pi)
        ns[2] = bound(ns[2], -self.MAX_VEL_1, self.MAX_VEL_1)
        ns[3] = bound(ns[3], -self.MAX_VEL_2, self.MAX_VEL_2)
        self.state = ns
        return self._get_ob(), reward, False, False, {}
