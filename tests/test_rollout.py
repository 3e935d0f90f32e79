"""γ-model rollouts: shapes, the step dim, actor outputs, and the sample-only extension point."""

import pytest
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ProbabilisticActor, TanhNormal

from torchrl_gamma import FlowGammaModel, GammaModelModule, gamma_rollout


class ShiftModel(GammaModelModule):
    """Implements only `sample`: s_e = s + 1 (deterministic, so rollouts are checkable)."""

    def sample(self, observation, action, num_samples=None):
        out = observation + 1.0 + 0.0 * action.sum(-1, keepdim=True)
        return out if num_samples is None else out.expand(num_samples, *out.shape)


def linear_actor(obs_dim=3, act_dim=1):
    return TensorDictModule(torch.nn.Linear(obs_dim, act_dim), ["observation"], ["action"])


def tanh_normal_actor(obs_dim=3, act_dim=1):
    net = torch.nn.Sequential(torch.nn.Linear(obs_dim, 2 * act_dim), NormalParamExtractor())
    module = TensorDictModule(net, ["observation"], ["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        return_log_prob=True,
    )


@pytest.mark.parametrize("batch", [(), (5,), (4, 2)])
@pytest.mark.parametrize("num_samples", [1, 3])
def test_rollout_shapes(batch, num_samples):
    model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,))
    td = gamma_rollout(
        model,
        linear_actor(),
        torch.randn(*batch, 3),
        torch.randn(*batch, 1),
        4,
        num_samples=num_samples,
    )
    assert td.batch_size == (num_samples, *batch, 4)
    assert td["observation"].shape == (num_samples, *batch, 4, 3)
    assert td["action"].shape == (num_samples, *batch, 4, 1)
    assert torch.equal(td["step"][(0,) * (1 + len(batch))], torch.arange(1, 5))


def test_rollout_steps_chain_through_sample_only_subclass():
    model = ShiftModel(3, 1)
    obs = torch.zeros(2, 3)
    td = gamma_rollout(model, linear_actor(), obs, torch.zeros(2, 1), 5, num_samples=2)
    # s^n = s + n: every step fed the previous step's state to the model
    expected = torch.arange(1, 6, dtype=torch.float32)[:, None].expand(5, 3)
    assert torch.equal(td["observation"], expected.expand(2, 2, 5, 3))


def test_rollout_actions_come_from_the_actor_at_each_state():
    actor = linear_actor()
    td = gamma_rollout(ShiftModel(3, 1), actor, torch.randn(6, 3), torch.zeros(6, 1), 3)
    with torch.no_grad():
        torch.testing.assert_close(td["action"], actor.module(td["observation"]))


def test_rollout_keeps_actor_outputs_and_samples_randomly():
    actor = tanh_normal_actor()
    obs, act = torch.zeros(4, 3), torch.zeros(4, 1)
    td = gamma_rollout(ShiftModel(3, 1), actor, obs, act, 2, num_samples=8)
    assert "action_log_prob" in td.keys()
    assert td["action"].std(0).min() > 0  # RANDOM exploration: actions differ between rollouts
    td_det = gamma_rollout(
        ShiftModel(3, 1),
        actor,
        obs,
        act,
        2,
        num_samples=8,
        exploration_type=ExplorationType.DETERMINISTIC,
    )
    assert td_det["action"].std(0).max() == 0


def test_rollout_custom_keys():
    actor = TensorDictModule(torch.nn.Linear(3, 1), [("agent", "obs")], ["act"])
    td = gamma_rollout(
        ShiftModel(3, 1),
        actor,
        torch.zeros(2, 3),
        torch.zeros(2, 1),
        2,
        observation_key=("agent", "obs"),
        action_key="act",
    )
    assert td["agent", "obs"].shape == (1, 2, 2, 3) and td["act"].shape == (1, 2, 2, 1)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"horizon": 0}, r"horizon must be >= 1, got 0"),
        ({"num_samples": 0}, r"num_samples must be >= 1, got 0"),
        ({"action_key": "other"}, r"actor did not write the action key 'other'"),
    ],
)
def test_rollout_bad_arguments(kwargs, match):
    args = dict(horizon=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        gamma_rollout(
            ShiftModel(3, 1), linear_actor(), torch.zeros(2, 3), torch.zeros(2, 1), **args
        )


def test_rollout_refuses_non_gamma_models():
    with pytest.raises(ValueError, match="gamma_model must be a GammaModelModule, got Linear"):
        gamma_rollout(torch.nn.Linear(3, 3), linear_actor(), torch.zeros(3), torch.zeros(1), 1)
