"""Monte-Carlo ground-truth sampler: exact on a system with a known occupancy."""

import numpy as np
import pytest
import torch

from torchrl_gamma.envs import make_gym_env
from torchrl_gamma.functional import energy_distance
from torchrl_gamma.validation import (
    LinearGaussianEnv,
    LinearGaussianSystem,
    monte_carlo_occupancy,
    monte_carlo_value,
    set_state,
    simulate,
)


def test_matches_closed_form_occupancy_of_linear_gaussian_system():
    """Energy distance between simulated and closed-form samples is at sampling-noise level
    (measured ~0.003 with 800 samples each; 0.02 allowed) and far above it for a wrong γ."""
    system = LinearGaussianSystem.default()
    env = LinearGaussianEnv(system)
    rng = np.random.default_rng(0)
    K = system.K.numpy()

    def policy(obs):  # batched: [n, 2] -> [n, 1]
        return obs @ K.T + system.policy_std * rng.standard_normal((len(obs), 1))

    starts = np.array([[1.0, -0.5], [-1.5, 0.5]])
    actions = np.array([[0.3], [-0.2]])
    mc = monte_carlo_occupancy(
        env, policy, starts, actions, model_gamma=0.8, num_samples=800, seed=1
    )
    torch.manual_seed(0)
    for k in range(2):
        s, a = torch.tensor(starts[k : k + 1]).float(), torch.tensor(actions[k : k + 1]).float()
        exact = system.sample_occupancy(s, a, 0.8, 800)[:, 0].double()
        wrong = system.sample_occupancy(s, a, 0.3, 800)[:, 0].double()
        sim = torch.tensor(mc[k])
        assert float(energy_distance(sim, exact)) < 0.02
        assert float(energy_distance(sim, wrong)) > 0.05


def test_gamma_zero_is_one_step_of_the_simulator():
    env = make_gym_env("pendulum")
    env.reset(seed=0)
    state, action = np.array([0.3, -1.0]), np.array([1.5], dtype=np.float32)
    mc = monte_carlo_occupancy(
        env,
        lambda o: np.zeros((len(o), 1), np.float32),
        [state],
        [action],
        model_gamma=0.0,
        num_samples=3,
    )
    env.reset(seed=0)
    set_state(env, state)
    expected, *_ = env.step(action)
    np.testing.assert_allclose(mc[0], np.repeat(expected[None], 3, 0), rtol=1e-6)


@pytest.mark.parametrize(
    "name,state,obs",
    [
        ("pendulum", [0.0, 0.5], [1.0, 0.0, 0.5]),
        ("mountaincar", [-0.5, 0.01], [-0.5, 0.01]),
        ("acrobot", [0.0, 0.0, 0.1, -0.1], [1.0, 0.0, 1.0, 0.0, 0.1, -0.1]),
    ],
)
def test_set_state(name, state, obs):
    env = make_gym_env(name)
    env.reset(seed=0)
    np.testing.assert_allclose(set_state(env, state), obs, atol=1e-6)


def test_set_state_mujoco_and_errors():
    env = make_gym_env("reacher")
    env.reset(seed=0)
    base = env.unwrapped
    qpos, qvel = base.init_qpos.copy(), base.init_qvel.copy()
    qpos[0] = 0.5
    obs = set_state(env, np.concatenate([qpos, qvel]))
    assert obs[0] == pytest.approx(np.cos(0.5))
    with pytest.raises(ValueError, match="need one action per state"):
        monte_carlo_occupancy(env, lambda o: o, np.zeros((2, 4)), np.zeros((1, 2)), 0.5, 1)


def _pd_policy(obs):  # deterministic, batched: a PD controller on Pendulum
    theta = np.arctan2(obs[:, 1], obs[:, 0])
    return np.clip(-2.0 * theta - 0.5 * obs[:, 2], -2, 2)[:, None].astype(np.float32)


def test_batched_simulation_equals_one_env_at_a_time():
    """The batching bookkeeping (chunks sorted by length, live sets) changes nothing."""
    starts = np.random.default_rng(0).uniform(-2, 2, (5, 2))
    actions = np.linspace(-1, 1, 5)[:, None].astype(np.float32)
    one = monte_carlo_occupancy(
        make_gym_env("pendulum"), _pd_policy, starts, actions, 0.9, 20, num_envs=1
    )
    many = monte_carlo_occupancy(
        lambda: make_gym_env("pendulum"), _pd_policy, starts, actions, 0.9, 20, num_envs=37
    )
    np.testing.assert_array_equal(one, many)


def test_monte_carlo_value_equals_a_hand_rolled_discounted_return():
    gamma, state, action = 0.9, np.array([2.5, 0.3]), np.array([0.7], dtype=np.float32)
    q, se = monte_carlo_value(make_gym_env("pendulum"), _pd_policy, [state], [action], gamma, 3)
    env = make_gym_env("pendulum")
    env.reset(seed=0)
    set_state(env, state)
    obs, r, *_ = env.step(action)
    expected, t = r, 1
    while gamma**t >= 1e-3:
        obs, r, *_ = env.step(_pd_policy(obs[None])[0])
        expected += gamma**t * r
        t += 1
    np.testing.assert_allclose(q, [expected], rtol=1e-10)
    assert se[0] == 0.0  # deterministic system and policy
    with pytest.raises(ValueError, match="lengths must be >= 1"):
        simulate(make_gym_env("pendulum"), _pd_policy, [state], [action], [0])
    # gamma is the value discount γ̃ here (monte_carlo_occupancy's is model_gamma)
    with pytest.raises(ValueError, match=r"gamma \(the value discount γ̃\) must lie in \[0, 1\)"):
        monte_carlo_value(make_gym_env("pendulum"), _pd_policy, [state], [action], 1.0, 3)
