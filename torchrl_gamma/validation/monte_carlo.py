"""Monte-Carlo ground truth for γ-models: exact samples of μ(·|s, a; γ) from a simulator."""

from __future__ import annotations

import copy
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from torchrl_gamma._checks import check_gamma, check_model_gamma, check_positive_int

__all__ = [
    "STATE_SETTERS",
    "monte_carlo_occupancy",
    "monte_carlo_value",
    "set_state",
    "simulate",
]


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


def _env_copies(env, n: int) -> list:
    if callable(env) and not isinstance(env, gym.Env):
        return [env() for _ in range(n)]
    return [env] + [copy.deepcopy(env) for _ in range(n - 1)]


def simulate(
    env,
    policy: Callable[[np.ndarray], np.ndarray],
    states,
    actions,
    lengths,
    *,
    discount: float = 1.0,
    seed: int = 0,
    num_envs: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Run one rollout per start, batched over env copies: the engine of the estimators here.

    Rollout ``i`` puts an env in ``states[i]`` (see :func:`set_state`), steps with
    ``actions[i]``, then follows ``policy`` for ``lengths[i]`` steps in all. A rollout that
    terminates stops there (absorbing). Time limits are ignored (the simulator keeps going).
    ``policy`` is called once per step on the stacked observations of all live rollouts.

    Args:
        env: a Gymnasium env whose state can be set, or a zero-argument factory of one (needed
            for envs that cannot be deep-copied, e.g. MuJoCo).
        policy: observations ``[n, obs_dim]`` -> actions ``[n, act_dim]``.
        states: ``[R, state_dim]`` simulator states; actions: ``[R, act_dim]`` first actions.
        lengths: ``[R]`` steps per rollout (>= 1).
        discount: γ of the returned discounted reward sums.
        seed: seeds the envs' resets.
        num_envs: env copies stepped together.

    Returns:
        ``(last_obs [R, obs_dim], returns [R])`` with ``returns[i] = Σ_t discount^t r_t``.
    """
    states, actions = np.asarray(states), np.asarray(actions)
    lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
    if not (len(states) == len(actions) == len(lengths)):
        raise ValueError(
            f"need one action per state (and one length), got {len(states)} states, "
            f"{len(actions)} actions, {len(lengths)} lengths"
        )
    if len(lengths) and lengths.min() < 1:
        raise ValueError(f"lengths must be >= 1, got min {lengths.min()}")
    rng = np.random.default_rng(seed)
    n = len(states)
    envs = _env_copies(env, max(1, min(num_envs, n)))
    obs, returns = None, np.zeros(n)
    order = np.argsort(lengths, kind="stable")  # chunks of similar lengths
    for chunk in np.array_split(order, max(1, -(-n // len(envs)))):
        live = []
        for e, i in zip(envs, chunk, strict=False):
            e.reset(seed=int(rng.integers(2**31)))
            set_state(e, states[i])
            o, r, terminated, _, _ = e.step(actions[i])
            if obs is None:
                obs = np.empty((n, len(o)), dtype=np.float64)
            obs[i], returns[i] = o, r
            if not terminated and lengths[i] > 1:
                live.append((e, i))
        t = 1
        while live:
            acts = np.asarray(policy(np.stack([obs[i] for _, i in live])))
            still = []
            for (e, i), a in zip(live, acts, strict=True):
                o, r, terminated, _, _ = e.step(a)
                obs[i] = o
                returns[i] += discount**t * r
                if not terminated and lengths[i] > t + 1:
                    still.append((e, i))
            live, t = still, t + 1
    return obs, returns


def monte_carlo_occupancy(
    env,
    policy: Callable[[np.ndarray], np.ndarray],
    states,
    actions,
    model_gamma: float,
    num_samples: int,
    *,
    seed: int = 0,
    max_delay: int | None = None,
    num_envs: int = 256,
) -> np.ndarray:
    r"""Exact samples of the γ-occupancy by simulation: ``s_Δ`` with ``Δ ~ Geom(1-γ)``.

    .. math:: s_e = s_{\Delta},\quad \Delta \sim \mathrm{Geom}(1-\gamma) \text{ on } \{1, 2, …\},
              \quad s_0 = s,\; a_0 = a,\; a_t \sim \pi(s_t)

    For every start ``(s, a)`` and sample, the environment is put in ``s`` (see
    :func:`set_state`), steps with ``a``, then follows ``policy``; the observation after Δ
    steps is kept. An episode that terminates before Δ stays in its terminal observation
    (absorbing, as in training). Time limits are ignored (the simulator keeps going).

    Args:
        env: a Gymnasium env whose state can be set (or a factory of one, see :func:`simulate`).
        policy: observations ``[n, obs_dim]`` -> actions ``[n, act_dim]`` (batched).
        states: ``[K, state_dim]`` simulator states to start from.
        actions: ``[K, act_dim]`` first actions.
        model_gamma: the γ-model's discount γ.
        num_samples: samples per start.
        seed: seeds the delays and the env's resets.
        max_delay: cap on Δ (default: the 1 - 1e-6 quantile of Geom(1-γ)).
        num_envs: env copies stepped together (policy batch size).

    Returns:
        ``[K, num_samples, obs_dim]`` float array.

    Example:
        >>> from torchrl_gamma.validation.monte_carlo import LinearGaussianEnv
        >>> env = LinearGaussianEnv()
        >>> x = monte_carlo_occupancy(env, lambda o: np.zeros((len(o), 1)), np.zeros((2, 2)),
        ...                           np.zeros((2, 1)), model_gamma=0.5, num_samples=3)
        >>> x.shape
        (2, 3, 2)
    """
    gamma = check_model_gamma(model_gamma)
    num_samples = check_positive_int(num_samples, "num_samples")
    states, actions = np.asarray(states), np.asarray(actions)
    if len(states) != len(actions):
        raise ValueError(f"need one action per state, got {len(states)} and {len(actions)}")
    rng = np.random.default_rng(seed)
    if max_delay is None:
        max_delay = 1 if gamma == 0 else int(np.ceil(np.log(1e-6) / np.log(gamma)))
    delays = np.minimum(rng.geometric(1 - gamma, size=(len(states), num_samples)), max_delay)
    rep = np.repeat(np.arange(len(states)), num_samples)
    obs, _ = simulate(
        env, policy, states[rep], actions[rep], delays.reshape(-1), seed=seed, num_envs=num_envs
    )
    return obs.reshape(len(states), num_samples, -1)


def monte_carlo_value(
    env,
    policy: Callable[[np.ndarray], np.ndarray],
    states,
    actions,
    gamma: float,
    num_rollouts: int,
    *,
    tolerance: float = 1e-3,
    seed: int = 0,
    num_envs: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Monte-Carlo action values :math:`Q(s, a) = E \sum_{t \ge 0} \gamma^t r_t` (departure
    rewards, the env's own), truncated where :math:`\gamma^T <` ``tolerance``.

    Returns:
        ``(mean [K], standard error [K])`` over ``num_rollouts`` rollouts per start.

    Example:
        >>> from torchrl_gamma.envs import make_gym_env
        >>> q, se = monte_carlo_value(make_gym_env("pendulum"), lambda o: np.zeros((len(o), 1)),
        ...                           [[0.0, 0.0]], [[0.0]], gamma=0.5, num_rollouts=2)
        >>> float(q[0]), float(se[0])  # upright and still: no cost, ever
        (0.0, 0.0)
    """
    gamma = check_gamma(gamma)
    num_rollouts = check_positive_int(num_rollouts, "num_rollouts")
    states, actions = np.asarray(states), np.asarray(actions)
    horizon = 1 if gamma == 0 else int(np.ceil(np.log(tolerance) / np.log(gamma)))
    rep = np.repeat(np.arange(len(states)), num_rollouts)
    lengths = np.full(len(rep), horizon)
    _, ret = simulate(
        env,
        policy,
        states[rep],
        actions[rep],
        lengths,
        discount=gamma,
        seed=seed,
        num_envs=num_envs,
    )
    ret = ret.reshape(len(states), num_rollouts)
    se = ret.std(1, ddof=1) / np.sqrt(num_rollouts) if num_rollouts > 1 else np.zeros(len(ret))
    return ret.mean(1), se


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
