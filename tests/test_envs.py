"""Environments build, their analytic rewards equal the environments' own, bounds hold."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_gamma.envs import ENVIRONMENTS, make_env, make_gym_env, reward_module_for


@pytest.mark.parametrize("name", sorted(ENVIRONMENTS))
def test_env_builds_and_steps(name):
    env = make_env(name, seed=0)
    td = env.rollout(5)
    assert td["observation"].dtype == torch.float32 and td["next", "reward"].shape == (5, 1)


@pytest.mark.parametrize("name", ["pendulum", "mountaincar", "acrobot"])
def test_analytic_reward_matches_environment(name):
    env = make_gym_env(name)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    low, high = env.action_space.low, env.action_space.high
    rows = []
    for _ in range(300):
        action = rng.uniform(low, high).astype(np.float32)
        nxt, reward, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, reward))
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
    td = TensorDict(
        observation=torch.tensor(np.array([r[0] for r in rows]), dtype=torch.float32),
        action=torch.tensor(np.array([r[1] for r in rows])),
        batch_size=[len(rows)],
    )
    got = reward_module_for(name)(td)["reward"][:, 0].double()
    expected = torch.tensor([r[2] for r in rows], dtype=torch.float64)
    torch.testing.assert_close(got, expected, atol=1e-4, rtol=1e-5)


def test_mountaincar_reward_is_shaped_position():
    env = make_gym_env("mountaincar")
    obs, _ = env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert reward == pytest.approx(float(obs[0]))
    assert "original_reward" in info


def test_continuous_acrobot_action_bounds():
    env = make_gym_env("acrobot")
    assert env.action_space.shape == (1,)
    assert float(env.action_space.low[0]) == -1.0 and float(env.action_space.high[0]) == 1.0
    trajectories = []
    for action in (1.0, 5.0):  # out-of-range torque is clipped to the bound
        env.reset(seed=3)
        states = [env.step(np.array([action], dtype=np.float32))[0] for _ in range(20)]
        trajectories.append(np.array(states))
    np.testing.assert_allclose(trajectories[0], trajectories[1])
    env.reset(seed=3)
    zero = np.array([env.step(np.array([0.0], dtype=np.float32))[0] for _ in range(20)])
    assert not np.allclose(zero, trajectories[0])
    assert env.observation_space.shape == (6,)


def test_acrobot_never_terminates_and_truncates_at_500():
    env = make_gym_env("acrobot")
    env.reset(seed=0)
    flags = [env.step(np.array([1.0], dtype=np.float32))[2:4] for _ in range(500)]
    assert not any(terminated for terminated, _ in flags)
    assert [truncated for _, truncated in flags] == [False] * 499 + [True]


def test_unknown_env_and_missing_reward():
    with pytest.raises(ValueError, match="unknown environment 'cartpole'"):
        make_env("cartpole")
    with pytest.raises(ValueError, match="no analytic reward .* use the learned reward model"):
        reward_module_for("halfcheetah")


@pytest.mark.parametrize("name", [n for n, s in sorted(ENVIRONMENTS.items()) if s.angle_pairs])
def test_angle_pairs_are_cos_sin_pairs(name):
    """Every declared (i_cos, i_sin) pair is on the unit circle in real observations."""
    env = make_env(name, seed=0)
    obs = env.rollout(30)["next", "observation"]
    for i, j in ENVIRONMENTS[name].angle_pairs:
        torch.testing.assert_close(obs[:, i] ** 2 + obs[:, j] ** 2, torch.ones(len(obs)))


@pytest.mark.parametrize(
    "name", [n for n, s in sorted(ENVIRONMENTS.items()) if s.state_from_observation]
)
def test_state_from_observation_round_trips_through_set_state(name):
    """Observation -> simulator state -> set_state reproduces the observation."""
    from torchrl_gamma.validation import set_state

    env = make_gym_env(name)
    obs, _ = env.reset(seed=3)
    env.action_space.seed(0)
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
    state = ENVIRONMENTS[name].state_from_observation(obs)
    other = make_gym_env(name)
    other.reset(seed=4)
    atol = np.full_like(obs, 1e-5)
    if name == "reacher":  # its fingertip − target entries are computed by MuJoCo before the
        atol[8:] = 1e-2  # step's last substep (stale by one substep); set_state's are fresh
    np.testing.assert_array_less(np.abs(set_state(other, state) - obs), atol)
    # the whole state, not only what the observation shows: both envs move alike from there
    for _ in range(10):
        action = env.action_space.sample()
        np.testing.assert_allclose(other.step(action)[0], env.step(action)[0], atol=1e-4)
