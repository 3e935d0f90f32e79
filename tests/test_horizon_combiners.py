"""The horizon combiners of `functional/horizon_weights.py`: exact values on hand-checkable
candidates, their weights, the registry and what each combiner declares it needs."""

import pytest
import torch

from torchrl_gamma.functional.horizon_weights import (
    COMBINERS,
    HORIZON_WEIGHTINGS,
    check_horizon_weighting,
    combine_fixed,
    combine_inverse_variance,
    combine_last,
    combine_mean,
    combine_shrinkage,
    horizon_combiner,
    horizons_read,
    resolve_combiner,
)

# [H + 1 = 3, M = 2, B = 2]: rollout m's candidates V̂_h^(m) for two transitions
SAMPLES = torch.tensor(
    [
        [[1.0, 0.0], [3.0, 0.0]],  # V̂_0: means (2, 0)
        [[2.0, 1.0], [2.0, 3.0]],  # V̂_1: means (2, 2)
        [[2.0, 4.0], [6.0, 4.0]],  # V̂_2: means (4, 4)
    ]
)
MEANS = torch.tensor([[2.0, 0.0], [2.0, 2.0], [4.0, 4.0]])


def test_last_is_the_h_step_candidate_with_all_the_weight():
    value, weights = combine_last(SAMPLES)
    assert torch.equal(value, torch.tensor([4.0, 4.0]))
    assert torch.equal(weights, torch.tensor([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]))


def test_mean_averages_the_candidates():
    value, weights = combine_mean(SAMPLES)
    torch.testing.assert_close(value, torch.tensor([8 / 3, 2.0]), rtol=0, atol=1e-6)
    torch.testing.assert_close(weights, torch.full((3, 2), 1 / 3), rtol=0, atol=0)


def test_inverse_variance_weights_each_candidate_by_its_precision():
    variances = torch.tensor([[1.0, 2.0], [3.0, 2.0], [1.5, 4.0]])
    value, weights = combine_inverse_variance(SAMPLES, variances)
    precision = 1 / variances
    expected_w = precision / precision.sum(0)  # column 0: (1/2, 1/6, 1/3)
    torch.testing.assert_close(weights, expected_w, rtol=0, atol=0)
    torch.testing.assert_close(weights[:, 0], torch.tensor([1 / 2, 1 / 6, 1 / 3]))
    torch.testing.assert_close(value, (expected_w * MEANS).sum(0), rtol=0, atol=0)
    # column 0 by hand: 2/2 + 2/6 + 4/3 = 8/3
    torch.testing.assert_close(value[0], torch.tensor(8 / 3))


def test_zero_variance_candidate_takes_all_the_weight():
    variances = torch.tensor([[1.0, 2.0], [0.0, 2.0], [1.5, 0.0]])
    value, weights = combine_inverse_variance(SAMPLES, variances)
    assert torch.equal(weights, torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    assert torch.equal(value, torch.tensor([2.0, 4.0]))  # V̂_1 of column 0, V̂_2 of column 1


def test_inverse_variance_needs_variances_of_the_candidates_shape():
    with pytest.raises(ValueError, match=r"needs variances of the candidates' shape \(3, 2\)"):
        combine_inverse_variance(SAMPLES, torch.ones(2, 2))


def test_shrinkage_beta_formula():
    """d = V̂_2^(m) - V̂_0^(m): column 0 (1, 3): mean 2, s² = 2, β = 1 - (2/2)/4 = 0.75;
    column 1 (4, 4): no noise, β = 1."""
    value, weights = combine_shrinkage(SAMPLES)
    beta = torch.tensor([0.75, 1.0])
    assert torch.equal(weights, torch.stack([1 - beta, torch.zeros(2), beta]))
    assert torch.equal(value, torch.tensor([0.25 * 2 + 0.75 * 4, 4.0]))  # V̂_0 + β (V̂_2 - V̂_0)


def test_shrinkage_of_a_pure_noise_correction_is_v0_exactly():
    samples = torch.tensor([[[1.0], [3.0]], [[2.0], [2.0]]])  # d = (1, -1): mean 0
    value, weights = combine_shrinkage(samples)
    assert torch.equal(value, torch.tensor([2.0])) and torch.equal(
        weights[:, 0], torch.tensor([1.0, 0.0])
    )


def test_shrinkage_at_horizon_zero_keeps_the_one_candidate():
    value, weights = combine_shrinkage(SAMPLES[:1])
    assert torch.equal(value, MEANS[0]) and torch.equal(weights, torch.ones(1, 2))


def test_fixed_weights_reproduce_the_weighted_sum():
    value, weights = combine_fixed(SAMPLES, weights=(0.5, 0.25, 0.25))
    assert torch.equal(value, 0.5 * MEANS[0] + 0.25 * MEANS[1] + 0.25 * MEANS[2])
    assert torch.equal(value, torch.tensor([2.5, 1.5]))
    assert torch.equal(weights[:, 1], torch.tensor([0.5, 0.25, 0.25]))
    with pytest.raises(ValueError, match=r"horizon \+ 1 = 3, got 2"):
        combine_fixed(SAMPLES, weights=(0.5, 0.5))


@pytest.mark.parametrize("name", sorted(COMBINERS))
def test_every_combiner_is_the_convex_combination_of_its_weights(name):
    torch.manual_seed(0)
    samples = torch.randn(4, 5, 7)  # H = 3, M = 5, B = 7
    variances = torch.rand(4, 7) + 0.1
    value, weights = COMBINERS[name](samples, variances)
    assert value.shape == (7,) and weights.shape == (4, 7)
    assert (weights >= 0).all()
    torch.testing.assert_close(weights.sum(0), torch.ones(7))
    torch.testing.assert_close(value, (weights * samples.mean(1)).sum(0))


def test_registry_names_and_no_old_alias():
    assert set(COMBINERS) == {"last", "mean", "inverse_variance", "shrinkage"}
    assert "none" not in HORIZON_WEIGHTINGS  # the old name of "last" is gone
    with pytest.raises(ValueError, match=r"horizon_weighting must be one of .*got 'none'"):
        check_horizon_weighting("none")
    assert resolve_combiner("last") is combine_last
    assert resolve_combiner("mean") is combine_mean
    fixed = resolve_combiner([0.25, 0.75], horizon=1)
    assert torch.equal(fixed(SAMPLES[:2])[0], 0.25 * MEANS[0] + 0.75 * MEANS[1])

    def mine(samples, variances):
        return combine_mean(samples, variances)

    assert resolve_combiner(mine) is mine and check_horizon_weighting(mine) is mine
    with pytest.raises(ValueError, match=r"horizon_weighting must be one of .*got 'steve'"):
        resolve_combiner("steve")


def test_horizons_read_follows_what_the_combiner_declares():
    assert horizons_read(resolve_combiner("last"), 2) == range(2, 3)
    assert horizons_read(combine_last, 2) == range(2, 3)  # the callable itself: the same
    assert horizons_read(resolve_combiner("shrinkage"), 2) == range(3)
    assert horizons_read(resolve_combiner((0.25, 0.25, 0.5), 2), 2) == range(3)
    assert horizons_read(lambda s, v: combine_mean(s, v), 2) == range(3)  # undeclared: all
    assert horizons_read(combine_last, 0) == range(0, 1)


@pytest.mark.parametrize(
    "weighting,needs",
    [
        ("last", 1),
        ("mean", 1),
        ("inverse_variance", 2),
        ("shrinkage", 2),
        ((0.5, 0.5), 1),
        (combine_inverse_variance, 2),
        (combine_shrinkage, 2),
        (combine_mean, 1),
    ],
)
def test_named_and_callable_combiners_are_checked_the_same_way(weighting, needs):
    assert resolve_combiner(weighting, 1, needs) is not None
    if needs > 1:
        with pytest.raises(ValueError, match=f"needs num_samples >= {needs}, got 1"):
            resolve_combiner(weighting, 1, 1)


def test_a_user_combiner_declares_its_needs():
    @horizon_combiner(min_samples=3, last_only=True)
    def mine(samples, variances):
        return combine_last(samples, variances)

    assert resolve_combiner(mine, 2, 3) is mine
    assert horizons_read(mine, 2) == range(2, 3)
    with pytest.raises(ValueError, match=r"horizon_weighting=mine .* needs num_samples >= 3"):
        resolve_combiner(mine, 2, 2)


def test_the_combiners_on_one_rollout_are_their_values_on_the_means():
    """A candidate mean is a one-rollout sample: the combiners that read only means (and the
    variances given) give the same value on ``means.unsqueeze(1)`` as on the rollouts."""
    variances = torch.tensor([[1.0, 2.0], [3.0, 2.0], [1.5, 4.0]])
    for combiner in (combine_mean, combine_inverse_variance, combine_last):
        torch.testing.assert_close(
            combiner(MEANS.unsqueeze(1), variances)[0],
            combiner(SAMPLES, variances)[0],
            rtol=0,
            atol=1e-6,
        )
    fixed = combine_fixed(MEANS.unsqueeze(1), weights=(0.0, 0.0, 1.0))[0]
    assert torch.equal(fixed, MEANS[2])
