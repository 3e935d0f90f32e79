"""Reward modules: analytic rewards agree with the environment, the learned one learns."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_gamma import AnalyticReward, PendulumReward, RewardModel, RewardModelLoss


def test_pendulum_reward_matches_gymnasium():
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    observations, actions, rewards = [], [], []
    for _ in range(300):
        action = rng.uniform(-3.0, 3.0, size=(1,)).astype(np.float32)  # beyond bounds: clipped
        nxt, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
    td = TensorDict(
        observation=torch.tensor(np.array(observations)),
        action=torch.tensor(np.array(actions)),
        batch_size=[300],
    )
    got = PendulumReward()(td)["reward"][:, 0].double()
    torch.testing.assert_close(
        got, torch.tensor(rewards, dtype=torch.float64), atol=1e-4, rtol=1e-5
    )


def test_analytic_reward_shapes():
    r = AnalyticReward(lambda o, a: o.sum(-1, keepdim=True))
    td = r(
        TensorDict(observation=torch.ones(2, 5, 3), action=torch.ones(2, 5, 1), batch_size=[2, 5])
    )
    assert td["reward"].shape == (2, 5, 1)
    bad = AnalyticReward(lambda o, a: o)
    with pytest.raises(
        ValueError, match=r"reward function returned shape \[4, 3\], expected \[4\]"
    ):
        bad(TensorDict(observation=torch.ones(4, 3), action=torch.ones(4, 1), batch_size=[4]))
    with pytest.raises(ValueError, match="fn must be callable"):
        AnalyticReward(3)


def test_reward_model_learns_and_gradients_reach_only_it():
    torch.manual_seed(0)
    model = RewardModel(3, 1, hidden_sizes=(64, 64))
    loss = RewardModelLoss(model)
    assert {id(p) for p in loss.parameters()} == {id(p) for p in model.parameters()}
    opt = torch.optim.Adam(loss.parameters(), 3e-3)

    def batch(n=256):
        obs, act = torch.randn(n, 3), torch.rand(n, 1) * 4 - 2
        reward = PendulumReward.reward(obs, act)[:, None]
        return TensorDict({"observation": obs, "action": act, ("next", "reward"): reward}, [n])

    first = float(loss(batch())["reward_rmse"])
    for _ in range(600):
        out = loss(batch())
        opt.zero_grad()
        out["loss_reward"].backward()
        opt.step()
    final = float(loss(batch(2000))["reward_rmse"])
    # targets have std ~ 1.5; an RMSE under 0.25 is a fit, not the mean
    assert final < 0.25 < first


def test_reward_model_loss_keys():
    loss = RewardModelLoss(RewardModel(3, 1, hidden_sizes=(8,)))
    assert loss.tensor_keys.reward == ("next", "reward")
    td = TensorDict(
        {"observation": torch.randn(4, 3), "action": torch.randn(4, 1), "r": torch.randn(4, 1)}, [4]
    )
    with pytest.raises(KeyError, match="could not find the reward key"):
        loss(td)
    loss.set_keys(reward="r")
    assert torch.isfinite(loss(td)["loss_reward"])
