"""Longer horizons by composition (Theorem 1): the truncated weights, `ComposedGammaModel`, and
`GammaModelValue` at γ̃ > γ without a value network, against closed forms."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_gamma import ComposedGammaModel, GammaModelModule, GammaModelValue, GammaMVEEstimator
from torchrl_gamma.functional import (
    composition_weights,
    horizon_for_tail,
    rollout_weights,
    terminal_weight,
)
from torchrl_gamma.validation import FiniteMDP, LinearGaussianSystem

G, GT = 0.5, 0.9  # the base model's discount and the composed one


# -------------------------------------------------------------------- weights
@pytest.mark.parametrize("g,gt,h", [(0.5, 0.9, 1), (0.5, 0.9, 6), (0.95, 0.99, 21), (0.8, 0.8, 3)])
def test_composition_weights_are_theorem_1s_with_the_tail_on_the_last_step(g, gt, h):
    beta = composition_weights(g, gt, h)
    alpha, w_h = rollout_weights(g, gt, h), terminal_weight(g, gt, h)
    torch.testing.assert_close(beta[:-1], alpha[:-1], rtol=0, atol=0)
    torch.testing.assert_close(beta[-1], alpha[-1] + w_h, rtol=0, atol=1e-15)
    torch.testing.assert_close(beta.sum(), torch.tensor(1.0, dtype=torch.float64))


@pytest.mark.parametrize("g,gt,tail", [(0.95, 0.99, 0.01), (0.5, 0.9, 0.05), (0.0, 0.99, 1e-3)])
def test_horizon_for_tail_is_the_smallest_that_meets_it(g, gt, tail):
    h = horizon_for_tail(g, gt, tail)
    assert float(terminal_weight(g, gt, h)) <= tail
    assert h == 1 or float(terminal_weight(g, gt, h - 1)) > tail


def test_composition_errors():
    with pytest.raises(ValueError, match="horizon >= 1"):
        composition_weights(0.5, 0.9, 0)
    with pytest.raises(ValueError, match="tail_weight must lie in"):
        horizon_for_tail(0.5, 0.9, 0.0)
    mdp = FiniteMDP.random(3, 2, seed=0)
    with pytest.raises(ValueError, match="exactly one of horizon"):
        ComposedGammaModel(mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=GT)
    with pytest.raises(ValueError, match="exactly one of horizon"):
        ComposedGammaModel(
            mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=GT, horizon=3, tail_weight=0.1
        )
    with pytest.raises(ValueError, match=r"must be >= model_gamma"):
        ComposedGammaModel(mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=0.4, horizon=3)
    with pytest.raises(ValueError, match="gamma_model must be a GammaModelModule"):
        ComposedGammaModel(object(), mdp.actor(), model_gamma=G, gamma=GT, horizon=3)


# ---------------------------------------------------------------- finite MDP
def step_laws(mdp, g, h):
    """μ_n(·|s, a), n = 1..H, of the exact γ-model's rollout: ``[H, S, A, S]``."""
    first = mdp.state_action_occupancy(g)  # μ_1 = μ(·|s, a; γ)
    kernel = mdp.gamma_model_matrix(g)  # s^n -> s^{n+1} under a^n ~ π
    laws = [first]
    for _ in range(h - 1):
        laws.append(laws[-1] @ kernel)
    return torch.stack(laws)


def rule_law(mdp, g, gt, h):
    """The composed law Σ_n β_n μ_n ``[S, A, S]``."""
    beta = composition_weights(g, gt, h)
    return torch.einsum("n,nsat->sat", beta, step_laws(mdp, g, h))


@pytest.mark.parametrize("h", [1, 4, 31])
def test_the_rule_law_is_within_the_tail_weight_of_the_gamma_tilde_occupancy(h):
    mdp = FiniteMDP.random(5, 2, seed=1)
    law, exact = rule_law(mdp, G, GT, h), mdp.state_action_occupancy(GT)
    tv = 0.5 * (law - exact).abs().sum(-1)
    w_h = float(terminal_weight(G, GT, h))
    assert bool((tv <= w_h + 1e-12).all()), (tv.max(), w_h)
    if h == 31:  # 0.8^31 < 0.001
        assert w_h < 0.001 and float(tv.max()) < 0.001


def test_composed_samples_follow_the_rule_law():
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 2, seed=1)
    h, n = 4, 40_000
    composed = ComposedGammaModel(
        mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=GT, horizon=h
    )
    s, a = torch.tensor([0, 3]), torch.tensor([1, 0])
    obs, act = mdp.one_hot(s), torch.nn.functional.one_hot(a, 2).float()
    samples = composed.sample(obs, act, num_samples=n)  # [n, 2, S] one-hot
    freq = samples.double().mean(0)
    law = rule_law(mdp, G, GT, h)[s, a]
    # each frequency has sd ≤ 0.5 / √n = 0.0025: 5 sd
    torch.testing.assert_close(freq, law, rtol=0, atol=0.0125)
    exact = mdp.state_action_occupancy(GT)[s, a]
    assert float((freq - law).abs().max()) < float((freq - exact).abs().max()) + 0.0125


def q_rule(mdp, g, gt, h, convention):
    """Q at γ̃ with the tail on step H, closed form ``[S, A]``."""
    law = rule_law(mdp, g, gt, h)
    if convention == "departure":
        return mdp.R + gt / (1 - gt) * law @ mdp.policy_rewards
    return law @ mdp.arrival_rewards / (1 - gt)


def q_exact(mdp, gt, convention):
    law = mdp.state_action_occupancy(gt)
    if convention == "departure":
        return mdp.R + gt / (1 - gt) * law @ mdp.policy_rewards
    return law @ mdp.arrival_rewards / (1 - gt)


@pytest.mark.parametrize("convention", ["departure", "arrival"])
def test_exact_q_from_occupancies_is_the_mdps_own(convention):
    """The truth used below agrees with FiniteMDP's values (an independent formula)."""
    mdp = FiniteMDP.random(5, 2, seed=1)
    if convention == "departure":
        expected = mdp.R + GT * mdp.P @ mdp.values(GT)
    else:
        expected = mdp.P @ (mdp.arrival_rewards + GT * mdp.values(GT, "arrival"))
    torch.testing.assert_close(q_exact(mdp, GT, convention), expected)


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize("h", [1, 3, 10])
def test_gamma_model_value_without_a_value_network(convention, h):
    """γ̃ > γ and no value network: the closed form with the tail on step H, within the
    Monte-Carlo tolerance, and that within the stated bound of the exact Q at γ̃."""
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 2, seed=1)
    value = GammaModelValue(
        mdp.gamma_model(G),
        mdp.actor(),
        mdp.reward_module(convention),
        model_gamma=G,
        gamma=GT,
        horizon=h,
        num_samples=4000,
        reward_convention=convention,
    )
    assert value.composed and value.tail_weight == pytest.approx(float(terminal_weight(G, GT, h)))
    s, a = torch.arange(5).repeat_interleave(2), torch.arange(2).repeat(5)
    td = TensorDict(
        observation=mdp.one_hot(s),
        action=torch.nn.functional.one_hot(a, 2).float(),
        batch_size=[10],
    )
    q = value(td)["state_action_value"][:, 0].double()
    rule = q_rule(mdp, G, GT, h, convention)[s, a]
    r = mdp.policy_rewards if convention == "departure" else mdp.arrival_rewards
    scale = GT / (1 - GT) if convention == "departure" else 1 / (1 - GT)
    # one rollout's estimate spans at most scale · range(r) (plus r(s, a)): its sd ≤ half that
    sd = 0.5 * scale * float(r.max() - r.min()) / 4000**0.5
    torch.testing.assert_close(q, rule, rtol=0, atol=5 * sd)
    bound = scale * value.tail_weight * float(r.max() - r.min())
    gap = (rule - q_exact(mdp, GT, convention)[s, a]).abs()
    assert bool((gap <= bound + 1e-9).all()), (gap.max(), bound)


def test_sampling_the_composed_model_agrees_with_the_analytic_composition():
    """GammaModelValue on a ComposedGammaModel (N drawn per sample) and on the base model at
    γ̃ without a value network (the weights summed exactly) estimate the same Q."""
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 2, seed=1)
    h = 5
    composed = ComposedGammaModel(
        mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=GT, horizon=h
    )
    by_samples = GammaModelValue(
        composed, mdp.actor(), mdp.reward_module(), model_gamma=GT, num_samples=20_000
    )
    s, a = torch.arange(5), torch.zeros(5, dtype=torch.long)
    obs, act = mdp.one_hot(s), torch.nn.functional.one_hot(a, 2).float()
    q = by_samples.action_value(obs, act)[:, 0].double()
    rule = q_rule(mdp, G, GT, h, "departure")[s, a]
    sd = 0.5 * GT / (1 - GT) * float(mdp.policy_rewards.max() - mdp.policy_rewards.min())
    torch.testing.assert_close(q, rule, rtol=0, atol=5 * sd / 20_000**0.5)


def test_the_estimator_takes_a_composed_model_like_any_other():
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 2, seed=1)
    composed = ComposedGammaModel(
        mdp.gamma_model(G), mdp.actor(), model_gamma=G, gamma=GT, tail_weight=1e-4
    )
    est = GammaMVEEstimator(
        gamma_model=composed,
        actor_network=mdp.actor(),
        value_network=mdp.value_module(torch.zeros(5)),  # V = 0: its weight w is 0 at γ = γ̃
        reward_network=mdp.reward_module(),
        gamma=GT,
        model_gamma=GT,
        horizon=1,
        num_samples=1,
        horizon_weighting="last",
    )
    rows = 4000
    states = torch.arange(5).repeat_interleave(rows)
    v = est.expand(mdp.one_hot(states)).value.double().reshape(5, rows)
    sd = GT / (1 - GT) * float(mdp.R.max() - mdp.R.min())
    torch.testing.assert_close(v.mean(1), mdp.values(GT), rtol=0, atol=5 * sd / rows**0.5 + 1e-3)


# ------------------------------------------------------------ linear-Gaussian
class ExactLinearGaussian(GammaModelModule):
    """The linear-Gaussian system's exact γ-model (samples of its closed-form occupancy)."""

    def __init__(self, system, model_gamma):
        super().__init__(system.observation_dim, system.action_dim)
        self.system, self.model_gamma = system, model_gamma

    def _sample(self, observation, action, num_samples):
        return self.system.sample_occupancy(observation, action, self.model_gamma, num_samples)


def test_composition_on_the_linear_gaussian_system():
    torch.manual_seed(0)
    system = LinearGaussianSystem.default()
    actor = TensorDictModule(system.policy, ["observation"], ["action"])
    composed = ComposedGammaModel(
        ExactLinearGaussian(system, G), actor, model_gamma=G, gamma=GT, tail_weight=1e-3
    )
    obs, act = torch.tensor([[1.0, -0.5]]), torch.tensor([[0.3]])
    n = 20_000
    got = composed.sample(obs, act, num_samples=n)[:, 0].double()
    exact = system.sample_occupancy(obs, act, GT, n)[:, 0].double()
    short = system.sample_occupancy(obs, act, G, n)[:, 0].double()
    # means and spreads within 5 standard errors (the tail weight 1e-3 moves them by far less)
    se_mean = exact.std(0) / n**0.5
    assert bool(((got.mean(0) - exact.mean(0)).abs() <= 5 * 2**0.5 * se_mean).all())
    assert bool(((got.std(0) - exact.std(0)).abs() <= 0.05 * exact.std(0)).all())
    # and it is not the base model's occupancy
    assert bool(((short.std(0) - exact.std(0)).abs() > 0.1 * exact.std(0)).any())
