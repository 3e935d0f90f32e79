"""Monte-Carlo ground truth for γ-models: exact samples of μ(·|s, a; γ) from a simulator."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from torchrl_gamma._checks import check_model_gamma, check_positive_int

__all__ = ["STATE_SETTERS", "monte_carlo_occupancy", "set_state"]


def _set_classic(env: gym.Env, state) -> np.ndarray:
    base = env.unwrapped
    base.state = np.array(state, dtype=np.float64)
    for getter in ("_get_obs", "_get_ob"):
        if hasattr(base, getter):
            return getattr(base, getter)()
    return np.array(base.state, dtype=np.float32)  # MountainCar: the observation is the state


def _set_mujoco(env: gym.Env, state) -> np.ndarray:
    base = env.unwrapped
    nq = base.model.nq
    state = np.asarray(state, dtype=np.float64)
    base.set_state(state[:nq], state[nq:])
    return base._get_obs()


STATE_SETTERS: dict[str, Callable] = {
    "LinearGaussian": _set_classic,
    "Pendulum": _set_classic,  # state (θ, θ̇)
    "Acrobot": _set_classic,  # state (θ0, θ1, θ̇0, θ̇1)
    "ContinuousAcrobot": _set_classic,
    "Continuous_MountainCar": _set_classic,  # state (x, ẋ)
    "Reacher": _set_mujoco,  # state (qpos, qvel)
    "HalfCheetah": _set_mujoco,
}


def set_state(env: gym.Env, state) -> np.ndarray:
    """Put ``env`` (already reset) in the simulator ``state``; return its observation."""
    name = type(env.unwrapped).__name__.removesuffix("Env")
    for key, setter in STATE_SETTERS.items():
        if name.startswith(key):
            return setter(env, state)
    if hasattr(env.unwrapped, "set_state"):
        return env.unwrapped.set_state(state)
    raise ValueError(
        f"don't know how to set the state of {type(env.unwrapped).__name__}; supported: "
        f"{sorted(STATE_SETTERS)} or an env with a set_state(state) method"
    )


def monte_carlo_occupancy(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    states,
    actions,
    gamma: float,
    num_samples: int,
    *,
    seed: int = 0,
    max_delay: int | None = None,
) -> np.ndarray:
    r"""Exact samples of the γ-occupancy by simulation: ``s_Δ`` with ``Δ ~ Geom(1-γ)``.

    .. math:: s_e = s_{\Delta},\quad \Delta \sim \mathrm{Geom}(1-\gamma) \text{ on } \{1, 2, …\},
              \quad s_0 = s,\; a_0 = a,\; a_t \sim \pi(s_t)

    For every start ``(s, a)`` and sample, the environment is put in ``s`` (see
    :func:`set_state`), steps with ``a``, then follows ``policy``; the observation after Δ
    steps is kept. An episode that terminates before Δ stays in its terminal observation
    (absorbing, as in training). Time limits are ignored (the simulator keeps going).

    Args:
        env: a Gymnasium env whose state can be set.
        policy: observation ``[obs_dim]`` -> action.
        states: ``[K, state_dim]`` simulator states to start from.
        actions: ``[K, act_dim]`` first actions.
        gamma: the γ-model's discount.
        num_samples: samples per start.
        seed: seeds the delays and the env's resets.
        max_delay: cap on Δ (default: the 1 - 1e-6 quantile of Geom(1-γ)).

    Returns:
        ``[K, num_samples, obs_dim]`` float array.

    Example:
        >>> from torchrl_gamma.validation.monte_carlo import LinearGaussianEnv
        >>> env = LinearGaussianEnv()
        >>> x = monte_carlo_occupancy(env, lambda o: np.zeros(1), np.zeros((2, 2)),
        ...                           np.zeros((2, 1)), gamma=0.5, num_samples=3)
        >>> x.shape
        (2, 3, 2)
    """
    gamma = check_model_gamma(gamma, "gamma")
    num_samples = check_positive_int(num_samples, "num_samples")
    states, actions = np.asarray(states), np.asarray(actions)
    if len(states) != len(actions):
        raise ValueError(f"need one action per state, got {len(states)} and {len(actions)}")
    rng = np.random.default_rng(seed)
    if max_delay is None:
        max_delay = 1 if gamma == 0 else int(np.ceil(np.log(1e-6) / np.log(gamma)))
    delays = np.minimum(rng.geometric(1 - gamma, size=(len(states), num_samples)), max_delay)
    out = None
    env.reset(seed=seed)
    for k, (state, action) in enumerate(zip(states, actions, strict=True)):
        for j in range(num_samples):
            env.reset(seed=int(rng.integers(2**31)))
            set_state(env, state)
            obs, _, terminated, _, _ = env.step(action)
            for _ in range(int(delays[k, j]) - 1):
                if terminated:
                    break
                obs, _, terminated, _, _ = env.step(policy(obs))
            if out is None:
                out = np.empty((len(states), num_samples, len(obs)), dtype=np.float64)
            out[k, j] = obs
    return out


class LinearGaussianEnv(gym.Env):
    """The :class:`LinearGaussianSystem` as a Gymnasium env (state = observation), for tests."""

    def __init__(self, system=None) -> None:
        from torchrl_gamma.validation.linear_gaussian import LinearGaussianSystem

        self.system = LinearGaussianSystem.default() if system is None else system
        d, u = self.system.observation_dim, self.system.action_dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (d,), np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (u,), np.float64)
        self.state = np.zeros(d)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = np.zeros(self.observation_space.shape)
        return self.state.copy(), {}

    def _get_obs(self):
        return self.state.copy()

    def step(self, action):
        A, B = self.system.A.numpy(), self.system.B.numpy()
        noise = self.np_random.normal(0, self.system.process_std, self.state.shape)
        self.state = A @ self.state + B @ np.asarray(action, dtype=np.float64) + noise
        return self.state.copy(), 0.0, False, False, {}
