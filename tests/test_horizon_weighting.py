"""Horizon weighting of γ-MVE targets: MVE's mean, STEVE's inverse variance, and the
shrinkage of the expansion's correction towards TD(0)."""

import pytest
import torch
from _sac import ACT, OBS, reward_module, sac_estimator, small_flow, transitions
from tensordict.nn import TensorDictModule

from torchrl_gamma import GammaModelModule, GammaMVEEstimator
from torchrl_gamma.functional.horizon_weights import (
    combine_inverse_variance,
    inverse_variance_weights,
    shrinkage_weight,
)
from torchrl_gamma.validation import FiniteMDP

torch.set_num_threads(1)


# ---------------------------------------------------------------- functional
def test_inverse_variance_weights_formula():
    var = torch.tensor([[1.0, 4.0], [2.0, 4.0], [4.0, 2.0]])
    w = inverse_variance_weights(var, dim=0)
    inv = 1 / var
    torch.testing.assert_close(w, inv / inv.sum(0), rtol=0, atol=0)
    torch.testing.assert_close(w.sum(0), torch.ones(2))


def test_zero_variance_takes_all_the_weight_exactly():
    var = torch.tensor([[0.0, 0.0, 1e-30], [5.0, 0.0, 1.0], [1e-12, 3.0, 2.0]])
    w = inverse_variance_weights(var, dim=0)
    expected = torch.tensor([[1.0, 0.5, 1.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.0]])
    expected[1:, 2] = (1 / var[1:, 2]) / (1 / var[:, 2]).sum()  # tiny, not zero: the formula
    expected[0, 2] = 1 - expected[1:, 2].sum()
    torch.testing.assert_close(w, expected, rtol=1e-6, atol=0)
    assert torch.equal(w[:, :2], expected[:, :2])  # exact zeros share the weight exactly


@pytest.mark.parametrize("bad", [torch.tensor([-1.0, 1.0]), torch.tensor([float("nan"), 1.0])])
def test_bad_variances_raise_when_validated(bad):
    with pytest.raises(ValueError, match="finite and non-negative"):
        inverse_variance_weights(bad, validate=True)
    # unvalidated (the update path: no host sync), an invalid input gives invalid weights
    assert not bool(torch.isfinite(inverse_variance_weights(bad)).all()) or bool(
        (inverse_variance_weights(bad) < 0).any()
    )


def test_inverse_variance_needs_variances_of_the_candidates_shape():
    samples = torch.zeros(2, 4, 3)  # H = 1, M = 4, B = 3
    with pytest.raises(ValueError, match="inverse_variance needs variances"):
        combine_inverse_variance(samples, None)
    with pytest.raises(ValueError, match="inverse_variance needs variances"):
        combine_inverse_variance(samples, torch.ones(3))


def all_candidates(est, obs):
    """``(candidates, variances, value)`` of one expansion with every candidate computed."""
    out = est.expand(obs, all_horizons=True)
    return out.candidates, out.variances, out.value


# ----------------------------------------------------------------- estimator
def _expand(est, obs):
    """All candidates of one expansion, their variances, the value and the batch-mean weights."""
    out = est.expand(obs, all_horizons=True)
    return out.candidates, out.variances, out.value, out.weights.flatten(1).mean(1)


@pytest.mark.parametrize("horizon", [1, 3])
def test_last_candidate_is_todays_gamma_mve_value(horizon):
    """Same random draws: V̂_H of the candidates is the plain estimator's V̂ (float rounding:
    the mean over rollouts is taken after, not before, the linear γ-MVE formula)."""
    obs = transitions()["next", "observation"]
    _, plain = sac_estimator("last", horizon)
    _, combined = sac_estimator("mean", horizon)
    torch.manual_seed(5)
    expected = plain.expand(obs).value
    torch.manual_seed(5)
    cands, var, mean, weights = _expand(combined, obs)
    assert cands.shape == var.shape == (horizon + 1, 32)
    torch.testing.assert_close(cands[-1], expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(mean, cands.mean(0))
    assert (var > 0).all()  # M = 4 rollouts × 2 critics spread
    # the candidates differ: the test can tell a wrong horizon from the right one
    assert (cands[0] - cands[-1]).abs().mean() > 1e-2
    torch.testing.assert_close(weights, torch.full((horizon + 1,), 1 / (horizon + 1)))


def test_sac_value_ensemble_brackets_the_min():
    """SACSoftValue writes each target critic's soft value; the value it returns is their min."""
    loss, est = sac_estimator("inverse_variance")
    td = transitions()[:8].select("observation")
    out = est.value_network(est.actor_network(td))
    members = out["state_value_ensemble"]
    assert members.shape == (8, 2)
    torch.testing.assert_close(out["state_value"], members.min(-1, keepdim=True)[0], rtol=0, atol=0)
    assert (members[:, 0] != members[:, 1]).all()  # two different critics


def _deterministic_estimator(weighting, m=4, horizon=1, value_noise=0.0):
    """Deterministic actor and value (K = 1), a random γ-model: V̂_0 has zero variance
    (unless ``value_noise`` makes the value itself random)."""

    def value(o):
        v = o.sum(-1, keepdim=True)
        return v + value_noise * torch.randn_like(v) if value_noise else v

    return GammaMVEEstimator(
        gamma_model=small_flow(),
        actor_network=TensorDictModule(
            lambda o: torch.tanh(o[..., :ACT]), ["observation"], ["action"]
        ),
        value_network=TensorDictModule(value, ["observation"], ["state_value"]),
        reward_network=reward_module(),
        gamma=0.99,
        model_gamma=0.8,
        horizon=horizon,
        num_samples=m,
        horizon_weighting=weighting,
    )


def test_zero_variance_candidate_gets_all_the_weight():
    est = _deterministic_estimator("inverse_variance", horizon=2)
    obs = transitions()["next", "observation"]
    cands, var, combined, weights = _expand(est, obs)
    assert torch.equal(var[0], torch.zeros(32))  # the same a' = π(s') in every rollout
    assert (var[1:] > 0).all()
    assert torch.equal(combined, cands[0])
    assert torch.equal(weights, torch.tensor([1.0, 0.0, 0.0]))
    # value_estimate uses it: y = r + γ̃ V(s', π(s'))
    td = transitions()
    y = est.value_estimate(td)
    v0 = td["next", "observation"].sum(-1, keepdim=True)
    torch.testing.assert_close(y, td["next", "reward"] + 0.99 * v0, rtol=0, atol=1e-5)


def test_inverse_variance_weights_follow_the_candidates_variances():
    est = _deterministic_estimator("inverse_variance", horizon=1, value_noise=1.0)
    obs = transitions()["next", "observation"]
    torch.manual_seed(0)
    cands, var, combined = all_candidates(est, obs)
    assert (var > 0).all()
    w = (1 / var) / (1 / var).sum(0)
    torch.testing.assert_close(combined, (w * cands).sum(0))


def _exact_finite_mdp_estimator(weighting, horizon, m, gt=0.9, g=0.6):
    """A random 5-state MDP with its exact γ-model and true value (departure rewards)."""
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 3, seed=3)
    v_true = mdp.values(gt, "departure")
    est = GammaMVEEstimator(
        gamma_model=mdp.gamma_model(g),
        actor_network=mdp.actor(),
        value_network=mdp.value_module(v_true),
        reward_network=mdp.reward_module("departure"),
        gamma=gt,
        model_gamma=g,
        horizon=horizon,
        num_samples=m,
        horizon_weighting=weighting,
    )
    return mdp, v_true, est


def test_exact_gamma_model_candidates_are_all_unbiased():
    """With exact γ-model samples and the true value, every candidate's mean is V(s)."""
    mdp, v_true, est = _exact_finite_mdp_estimator("mean", horizon=3, m=4)
    rows = 400
    states = torch.arange(5).repeat_interleave(rows)
    cands = all_candidates(est, mdp.one_hot(states))[0].double().reshape(4, 5, rows)
    mean, sem = cands.mean(-1), cands.std(-1) / rows**0.5
    # 5 standard errors + float32 slack: a false failure has probability < 1e-6 per entry
    assert ((mean - v_true).abs() <= 5 * sem + 1e-4).all(), (mean, v_true)


def test_sac_loss_trains_on_combined_targets():
    loss, est = sac_estimator("inverse_variance", horizon=1)
    loss.make_value_estimator(est)
    with est.recording() as targets:
        out = loss(transitions())
    out["loss_qvalue"].backward()
    assert all(p.grad is not None for p in loss.qvalue_network_params.values(True, True))
    assert all(p.grad is None for p in loss.target_qvalue_network_params.values(True, True))
    assert len(targets) == 1  # SACLoss computes its target once
    w = targets[0].expansion.weights.flatten(1).mean(1)
    assert w.shape == (2,) and torch.isclose(w.sum(), torch.tensor(1.0))


def test_inverse_variance_needs_two_samples():
    with pytest.raises(ValueError, match="needs num_samples >= 2, got 1"):
        sac_estimator("inverse_variance", m=1)
    with pytest.raises(ValueError, match="horizon_weighting must be one of"):
        sac_estimator("steve")


# ------------------------------------------------------------- shrinkage
def test_shrinkage_weight_formula_and_limits():
    d = torch.tensor([[1.0, 3.0, 2.0, 2.0], [0.5, -0.5, 0.5, -0.5], [2.0, 2.0, 2.0, 2.0]])
    beta = shrinkage_weight(d, dim=1)
    mean, var = d.mean(1), d.var(1)  # unbiased
    expected = (1 - (var / 4) / mean**2).clamp_min(0)
    expected[1] = 0.0  # mean 0: all noise
    torch.testing.assert_close(beta, expected)
    assert beta[0] == 1 - (2 / 3 / 4) / 4 and beta[1] == 0 and beta[2] == 1  # exact limits
    # within its own noise (mean² ≤ var / M): dropped entirely, never negative
    assert shrinkage_weight(torch.tensor([1.0, -0.6, 0.2, -0.2])) == 0
    with pytest.raises(ValueError, match="needs M >= 2 samples along dim 0, got 1"):
        shrinkage_weight(torch.ones(1, 3))
    with pytest.raises(ValueError, match="differences must be finite"):
        shrinkage_weight(torch.tensor([1.0, float("nan")]), validate=True)


class _Shifted(GammaModelModule):
    """Every rollout lands at the same state, s + 0.5: a γ-model without sampling noise."""

    def sample(self, observation, action, num_samples=None):
        out = observation + 0.5
        return out if num_samples is None else out.expand(num_samples, *out.shape)


def test_shrinkage_keeps_a_noiseless_correction_whole():
    """Deterministic actor and value, and rollouts that all agree: the correction V̂_H - V̂_0
    has no noise, so shrinkage returns V̂_H exactly (β = 1), and STEVE's weights, which see
    zero variance in both candidates, split them equally instead."""
    obs = transitions()["next", "observation"]
    est = _deterministic_estimator("shrinkage", horizon=1)
    est.__dict__["gamma_model"] = _Shifted(OBS, ACT)
    cands, var, combined, weights = _expand(est, obs)
    assert torch.equal(var, torch.zeros_like(var)) and (cands[1] != cands[0]).all()
    assert torch.equal(combined, cands[1])
    assert torch.equal(weights, torch.tensor([0.0, 1.0]))


def test_shrinkage_combines_the_paired_rollout_differences():
    """Same draws as the plain estimator: the target is V̂_0 + β (V̂_H - V̂_0), β from the M
    per-rollout differences of the value network's own values (not the ensemble)."""
    obs = transitions()["next", "observation"]
    _, mean = sac_estimator("mean", horizon=2)
    _, shrink = sac_estimator("shrinkage", horizon=2)
    torch.manual_seed(3)
    cands, var, _ = all_candidates(mean, obs)
    torch.manual_seed(3)
    cands2, var2, combined, w = _expand(shrink, obs)
    torch.testing.assert_close(cands2, cands, rtol=0, atol=0)
    gap = cands[-1] - cands[0]
    beta = (combined - cands[0]) / gap
    assert ((beta >= -1e-5) & (beta <= 1 + 1e-5)).all()
    assert (beta < 0.99).any() and (beta > 1e-3).any()  # neither all TD(0) nor all V̂_H
    torch.testing.assert_close(w[1], torch.tensor(0.0))  # the middle candidate is unused
    torch.testing.assert_close(w[2], beta.mean(), rtol=1e-4, atol=1e-4)


def test_shrinkage_of_a_pure_noise_correction_is_td0():
    """A γ-model that lands where TD(0) already points: with the true value of a finite MDP and
    exact γ-model samples, every candidate's mean is V(s), so the corrections are mostly noise
    and shrinkage returns V̂_0 for most states — and V̂_0 exactly wherever β = 0."""
    mdp, _, est = _exact_finite_mdp_estimator("shrinkage", horizon=1, m=8)
    states = mdp.one_hot(torch.arange(5).repeat_interleave(200))
    cands, _, combined = all_candidates(est, states)
    dropped = combined == cands[0]
    assert dropped.float().mean() > 0.5  # an unbiased correction rarely stands out of its noise
    assert torch.equal(combined[dropped], cands[0][dropped])


def test_shrinkage_needs_two_samples():
    with pytest.raises(ValueError, match="='shrinkage' estimates variances from the M rollouts"):
        sac_estimator("shrinkage", m=1)


# ------------------------------------------------------------- fixed weights
def test_fixed_weights_combine_the_same_candidates():
    """(½, ½) at H = 1 is "mean" on the same draws; (0.25, 0.75) weighs those candidates."""
    obs = transitions()["next", "observation"]
    _, mean = sac_estimator("mean", horizon=1)
    _, half = sac_estimator([0.5, 0.5], horizon=1)
    _, skew = sac_estimator((0.25, 0.75), horizon=1)
    assert half.horizon_weighting == (0.5, 0.5)
    outs = []
    for est in (mean, half, skew):
        torch.manual_seed(3)
        outs.append(_expand(est, obs))
    torch.testing.assert_close(outs[1][2], outs[0][2], rtol=0, atol=1e-6)
    cands = outs[2][0]
    torch.testing.assert_close(outs[2][2], 0.25 * cands[0] + 0.75 * cands[1], rtol=0, atol=1e-6)
    assert torch.equal(outs[2][3], torch.tensor([0.25, 0.75]))
    assert (cands[0] - cands[1]).abs().mean() > 1e-2  # the weights can be told apart


def test_fixed_td0_weights_average_v_over_the_rollouts_next_actions():
    """(1, 0): y = r + γ̃ V̂_0 with V̂_0 the mean over the M rollouts' a' ~ π(s') of SAC's soft
    value, whatever the γ-model predicts (the control for STEVE)."""
    td = transitions()
    ys = []
    for model_seed in (0, 1):  # two different γ-models (same sampling shapes: same draws)
        loss, est = sac_estimator([1.0, 0.0], horizon=1, model=small_flow(model_seed))
        torch.manual_seed(4)
        ys.append(est.value_estimate(td.clone()))
        torch.manual_seed(4)
        cands = all_candidates(est, td["next", "observation"])[0]
    torch.testing.assert_close(ys[0], ys[1], rtol=0, atol=0)
    torch.testing.assert_close(ys[1], td["next", "reward"] + 0.99 * cands[0].unsqueeze(-1))
    _, full = sac_estimator([0.0, 1.0], horizon=1, model=small_flow(1))
    torch.manual_seed(4)
    assert (full.value_estimate(td.clone()) - ys[1]).abs().mean() > 1e-2  # the model matters


@pytest.mark.parametrize(
    "bad, match",
    [
        ([0.5, 0.6], "must sum to 1"),
        ([1.5, -0.5], "finite and >= 0"),
        ([float("nan"), 1.0], "finite and >= 0"),
        ([1.0], "horizon \\+ 1 = 2, got 1"),
        (["a", "b"], "fixed weights \\(numbers\\)"),
    ],
)
def test_bad_fixed_weights_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        sac_estimator(bad, horizon=1)


def test_fixed_weights_checked_again_when_the_horizon_changes():
    _, est = sac_estimator([0.5, 0.5], horizon=1)
    est.horizon = 2
    with pytest.raises(ValueError, match="horizon \\+ 1 = 3, got 2"):
        all_candidates(est, transitions()["next", "observation"])
