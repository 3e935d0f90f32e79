"""The public surface: one name per discount, what was removed stays removed, clear errors."""

import inspect

import pytest
import torch
from _sac import ACT, OBS, make_sac_loss, reward_module, transitions
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

import torchrl_gamma
from torchrl_gamma import (
    GammaModelLoss,
    GammaModelValue,
    GammaMVEEstimator,
    RewardModel,
    RewardModelLoss,
    functional,
    validation,
)
from torchrl_gamma.functional import horizon_weights
from torchrl_gamma.validation import FiniteMDP, LinearGaussianSystem, SimulatorGammaModel


def _public_callables():
    """Every public function, class and method of the package's namespaces."""
    seen = {}
    for namespace in (torchrl_gamma, functional, validation, torchrl_gamma.value):
        for name in namespace.__all__:
            obj = getattr(namespace, name)
            if callable(obj):
                seen[f"{namespace.__name__}.{name}"] = obj
                if inspect.isclass(obj):
                    for attr, member in vars(obj).items():
                        if callable(member) and not attr.startswith("_") or attr == "__init__":
                            seen[f"{namespace.__name__}.{name}.{attr}"] = member
    return seen


def _parameters(obj):
    try:
        return inspect.signature(obj).parameters
    except (TypeError, ValueError):
        return {}


def test_no_public_signature_spells_a_discount_value_gamma():
    offenders = [n for n, obj in _public_callables().items() if "value_gamma" in _parameters(obj)]
    assert offenders == []


# what takes the γ-model's discount: `model_gamma`, never `gamma`
MODEL_DISCOUNT = [
    GammaModelLoss.__init__,
    SimulatorGammaModel.__init__,
    validation.ExactGammaModel.__init__,
    FiniteMDP.gamma_model,
    FiniteMDP.gamma_model_matrix,
    FiniteMDP.state_action_occupancy,
    LinearGaussianSystem.occupancy_components,
    LinearGaussianSystem.sample_occupancy,
    LinearGaussianSystem.occupancy_log_prob,
    validation.monte_carlo_occupancy,
    functional.bootstrap_weight,
    functional.negative_binomial_pmf,
]
# what takes both: `model_gamma` and `gamma` (the value discount γ̃)
BOTH = [
    GammaMVEEstimator.__init__,
    GammaMVEEstimator.from_sac_loss,
    GammaModelValue.__init__,
    functional.rollout_weights,
    functional.terminal_weight,
    functional.gamma_mve_value,
    FiniteMDP.expanded_value,
]
# what takes the value discount alone: `gamma`
VALUE_DISCOUNT = [FiniteMDP.values, validation.monte_carlo_value]


@pytest.mark.parametrize("fn", MODEL_DISCOUNT, ids=lambda f: f.__qualname__)
def test_the_gamma_models_discount_is_model_gamma(fn):
    params = _parameters(fn)
    assert "model_gamma" in params and "gamma" not in params


@pytest.mark.parametrize("fn", BOTH + VALUE_DISCOUNT, ids=lambda f: f.__qualname__)
def test_gamma_is_the_value_discount(fn):
    params = _parameters(fn)
    assert "gamma" in params
    assert ("model_gamma" in params) == (fn in BOTH)


def test_the_loss_buffer_and_output_are_model_gamma():
    loss = GammaModelLoss(
        torchrl_gamma.FlowGammaModel(OBS, ACT, num_layers=1, hidden_sizes=(8,)),
        actor_network=make_sac_loss().actor_network,
        model_gamma=0.7,
    )
    assert "model_gamma" in dict(loss.named_buffers()) and not hasattr(loss, "gamma")
    loss.model_gamma = 0.5  # a schedulable buffer: assigned in place
    td = TensorDict(
        {
            "observation": torch.randn(4, OBS),
            "action": torch.rand(4, ACT),
            ("next", "observation"): torch.randn(4, OBS),
            ("next", "terminated"): torch.zeros(4, 1, dtype=torch.bool),
        },
        [4],
    )
    assert float(loss(td)["model_gamma"]) == pytest.approx(0.5)


def test_removed_names_stay_removed():
    for name in ("expanded_value", "horizon_candidates"):
        assert not hasattr(GammaMVEEstimator, name)
    for name in ("combine_horizons", "SAMPLED_WEIGHTINGS", "WEIGHTING_ALIASES"):
        assert not hasattr(functional, name) and not hasattr(horizon_weights, name)
    assert "none" not in horizon_weights.HORIZON_WEIGHTINGS
    assert [f.name for f in RewardModelLoss._AcceptedKeys.__dataclass_fields__.values()] == [
        "reward"
    ]


def test_a_missing_input_is_named_with_what_the_module_reads():
    mdp = FiniteMDP.random(4, 2, seed=0)
    value = GammaModelValue(
        mdp.gamma_model(0.5), mdp.actor(), mdp.reward_module(), model_gamma=0.5, num_samples=4
    )
    td = TensorDict(observation=mdp.one_hot(torch.arange(4)), batch_size=[4])
    with pytest.raises(KeyError, match=r"reads \['observation', 'action'\].*no \['action'\]"):
        value(td)
    est = GammaMVEEstimator.from_sac_loss(
        make_sac_loss(),
        gamma_model=torchrl_gamma.FlowGammaModel(OBS, ACT, num_layers=1, hidden_sizes=(8,)),
        reward_network=reward_module(),
        model_gamma=0.8,
    )
    batch = transitions()
    del batch["next", "observation"]
    with pytest.raises(KeyError, match=r"expands the next state .*next.*observation"):
        est.value_estimate(batch)


def test_a_reward_network_writing_one_dim_too_few_is_refused_by_our_check():
    mdp = FiniteMDP.random(4, 2, seed=0)
    flat = TensorDictModule(lambda o, a: o.sum(-1), ["observation", "action"], ["reward"])  # [*B]
    value = GammaModelValue(mdp.gamma_model(0.5), mdp.actor(), flat, model_gamma=0.5)
    s = mdp.one_hot(torch.arange(4))
    a = torch.nn.functional.one_hot(torch.zeros(4, dtype=torch.long), 2).float()
    with pytest.raises(ValueError, match=r"reward_network must write 'reward' of shape \[\*T, K\]"):
        value(TensorDict(observation=s, action=a, batch_size=[4]))


def test_the_reward_loss_reads_its_networks_keys():
    net = RewardModel(OBS, ACT, hidden_sizes=(8,))
    loss = RewardModelLoss(net)
    assert {n for n, _ in loss.named_parameters()} == {
        f"reward_network.{n}" for n, _ in net.named_parameters()
    }
    with pytest.raises(ValueError):
        loss.set_keys(observation="obs")  # no such key: the network's in_keys decide
    td = transitions()
    del td["action"]
    with pytest.raises(KeyError, match=r"network reads .*observation.*action.*has no .*action"):
        loss(td)
