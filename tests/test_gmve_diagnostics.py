"""What `GammaMVEEstimator` returns for diagnostics: `target` with explicit settings (pure),
`expand`'s candidates and weights, `recording` around a loss, callable combiners, the old "none"
alias refused, SAC's α read without touching the loss, and the recipe's oracle diagnostic."""

import pytest
import torch
from _sac import make_sac_loss, sac_estimator, transitions
from _update_fixture import build

from torchrl_gamma.functional.horizon_weights import combine_mean
from torchrl_gamma.value import GammaMVEExpansion, GammaMVETarget, sac_alpha


def _settings(est):
    return est.horizon, est.num_samples, est.td0_weight, est.horizon_weighting


def _seeded(fn, seed=3):
    torch.manual_seed(seed)
    return fn()


def test_target_returns_the_value_estimate_and_its_expansion():
    _, est = sac_estimator("inverse_variance")
    td = transitions()
    y = _seeded(lambda: est.value_estimate(td.clone()))
    out = _seeded(lambda: est.target(td.clone()))
    assert isinstance(out, GammaMVETarget) and isinstance(out.expansion, GammaMVEExpansion)
    assert torch.equal(out.value_target, y) and out.td0_weight == 0.0
    e = out.expansion
    assert e.horizons == range(3) and e.candidates.shape == e.variances.shape == (3, 32)
    assert e.weights.shape == (3, 32) and not e.weights.requires_grad
    torch.testing.assert_close(e.weights.sum(0), torch.ones(32))
    torch.testing.assert_close(e.value, (e.weights * e.candidates).sum(0))
    expected = td["next", "reward"] + 0.99 * e.value.unsqueeze(-1)
    torch.testing.assert_close(out.value_target, expected, rtol=0, atol=1e-5)


def test_explicit_settings_apply_to_one_call_and_change_nothing():
    """target(horizon=, num_samples=, td0_weight=, horizon_weighting=) equals the estimator
    with those settings, on the same draws, and leaves the estimator as it was."""
    _, est = sac_estimator("inverse_variance")
    _, other = sac_estimator("mean", horizon=1, m=3)
    other.td0_weight = 0.25
    td = transitions()
    before = _settings(est)
    got = _seeded(
        lambda: est.target(
            td.clone(), horizon=1, num_samples=3, td0_weight=0.25, horizon_weighting="mean"
        )
    )
    assert _settings(est) == before
    want = _seeded(lambda: other.target(td.clone()))
    assert torch.equal(got.value_target, want.value_target)
    assert torch.equal(got.expansion.weights, torch.full((2, 32), 0.5))
    assert got.td0_weight == 0.25
    # and the settings do change the result: the check can fail
    assert not torch.allclose(
        got.value_target, _seeded(lambda: est.target(td.clone())).value_target
    )


@pytest.mark.parametrize("override", [{"td0_weight": 1.0}, {"horizon": 0}])
def test_a_td0_target_has_no_expansion_and_draws_nothing(override):
    _, est = sac_estimator("inverse_variance")
    td = transitions()
    td["next", "state_value"] = torch.randn(32, 1)
    state = torch.get_rng_state()
    out = est.target(td.clone(), **override)
    assert out.expansion is None and torch.equal(torch.get_rng_state(), state)
    expected = td["next", "reward"] + 0.99 * td["next", "state_value"]
    torch.testing.assert_close(out.value_target, expected, rtol=0, atol=1e-6)


def test_the_plain_weighting_computes_the_h_step_candidate_only():
    """ "last" evaluates the bootstrap at s_H alone; its V̂_H is the one every candidate
    expansion computes on the same draws."""
    _, est = sac_estimator("last", horizon=2, m=4)
    obs = transitions()["next", "observation"]
    plain = _seeded(lambda: est.expand(obs))
    full = _seeded(lambda: est.expand(obs, all_horizons=True))
    assert plain.horizons == range(2, 3) and plain.candidates.shape == (1, 32)
    assert torch.equal(plain.weights, torch.tensor([0.0, 0.0, 1.0])[:, None].expand(3, 32))
    assert full.horizons == range(3)
    torch.testing.assert_close(plain.candidates[0], full.candidates[-1], rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(plain.value, full.value, rtol=1e-6, atol=1e-6)
    assert (full.candidates[0] - full.candidates[-1]).abs().mean() > 1e-2  # rows differ


def test_the_old_none_alias_is_refused():
    # "none" was the old name of "last"; the estimator now accepts "last" only
    with pytest.raises(ValueError, match=r"horizon_weighting must be one of .*got 'none'"):
        sac_estimator("none", m=1)


def test_a_callable_combiner_is_used_as_given():
    _, by_name = sac_estimator("mean")
    _, by_fn = sac_estimator(lambda samples, variances: combine_mean(samples, variances))
    obs = transitions()["next", "observation"]
    assert torch.equal(
        _seeded(lambda: by_fn.expand(obs).value), _seeded(lambda: by_name.expand(obs).value)
    )

    def bad(samples, variances):
        return samples.mean(1), variances[:1]

    by_fn.horizon_weighting = bad
    with pytest.raises(ValueError, match=r"must return \(value \(32,\), weights \(3, 32\)\), got"):
        by_fn.expand(obs)


def test_recording_hands_back_what_the_loss_trained_on():
    loss, est = sac_estimator("inverse_variance")
    loss.make_value_estimator(est)
    td = transitions()
    with est.recording() as targets:
        loss(td.clone())
        loss(td.clone())
    assert len(targets) == 2 and all(isinstance(t, GammaMVETarget) for t in targets)
    assert targets[0].expansion.weights.shape == (3, 32)
    loss(td.clone())  # outside the block: nothing kept
    assert len(targets) == 2 and est._records is None
    est.td0_weight = 1.0
    with est.recording() as targets:
        loss(td.clone())
    assert len(targets) == 1 and targets[0].expansion is None  # a TD(0) target


def test_sac_alpha_reads_the_clamped_alpha_without_writing():
    loss = make_sac_loss(2)
    with torch.no_grad():
        loss.log_alpha.fill_(0.3)
    assert torch.equal(sac_alpha(loss), loss._alpha)
    assert not sac_alpha(loss).requires_grad
    loss.max_log_alpha = torch.tensor(0.1)  # as SACLoss(max_alpha=...) stores it
    with torch.no_grad():
        loss.log_alpha.fill_(0.3)
    assert torch.equal(sac_alpha(loss), torch.tensor(0.1).exp())
    assert loss.log_alpha.item() == pytest.approx(0.3)  # not clamped in place
    assert torch.equal(sac_alpha(loss), loss._alpha)  # SACLoss's own reading agrees


def test_oracle_diagnostic_changes_neither_estimator():
    from torchrl_gamma.recipes.oracle import oracle_diagnostic

    cfg, parts, buffer = build("gmve_flow", ["gmve.oracle_diagnostic=true"])
    est, oracle = parts.sac_loss.value_estimator, parts.oracle_estimator
    est.td0_weight = 0.5  # mid-ramp: the diagnostic still compares the γ-MVE targets
    before = _settings(est), _settings(oracle)
    batch = buffer.sample()
    state = torch.get_rng_state()
    metrics = oracle_diagnostic(est, oracle, batch, num_samples=4)
    assert (_settings(est), _settings(oracle)) == before
    assert torch.equal(torch.get_rng_state(), state)  # a forked random stream
    assert {"gmve_diag/target_bias", "gmve_diag/td0_rmse_vs_oracle"} <= set(metrics)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    assert metrics["gmve_diag/target_noise_rmse"] > 0  # two independent estimates differ
