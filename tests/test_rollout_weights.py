"""Theorem 1, Lemma 1 and Remark 2 of Janner et al. 2020, checked numerically in float64."""

import math

import pytest
import torch

from torchrl_gamma.functional import negative_binomial_pmf, rollout_weights, terminal_weight

PAIRS = [
    (0.0, 0.0),
    (0.0, 0.9),
    (0.5, 0.5),  # γ = γ̃
    (0.8, 0.99),
    (0.5, 0.999),
    (0.95, 0.999),
    (0.99, 0.999),
]


@pytest.mark.parametrize("model_gamma,gamma", PAIRS)
def test_theorem1_on_time_axis(model_gamma, gamma):
    """Σ_{n≤t} α_n NB_n(t) equals the Geom(1-γ̃) pmf (1-γ̃) γ̃^{t-1} for t = 1..500."""
    t_max = 500
    alpha = rollout_weights(model_gamma, gamma, t_max)
    n = torch.arange(1, t_max + 1)
    t = torch.arange(1, t_max + 1)
    nb = negative_binomial_pmf(n[:, None], t[None, :], model_gamma)  # [n, t]
    mixture = (alpha[:, None] * nb).sum(0)
    geom = (1 - gamma) * torch.tensor(gamma, dtype=torch.float64).pow(t.double() - 1.0)
    torch.testing.assert_close(mixture, geom, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("model_gamma", [0.0, 0.3, 0.9, 0.999])
def test_negative_binomial_is_a_distribution(model_gamma):
    """NB_n sums to 1 over its support t >= n and has mean n / (1-γ)."""
    n = torch.tensor([1, 2, 5])[:, None]
    t = torch.arange(0, 200_000)[None, :]
    pmf = negative_binomial_pmf(n, t, model_gamma)
    assert torch.all(pmf[:, :1] == 0)  # t = 0 < n
    torch.testing.assert_close(pmf.sum(1), torch.ones(3, dtype=torch.float64), rtol=1e-9, atol=0)
    mean = (pmf * t).sum(1)
    torch.testing.assert_close(mean, n[:, 0].double() / (1 - model_gamma), rtol=1e-7, atol=0)


def test_negative_binomial_matches_closed_form():
    """Against the binomial formula computed with exact integers."""
    g = 0.7
    for n_ in (1, 3, 7):
        for t_ in range(0, 30):
            expected = (
                math.comb(t_ - 1, t_ - n_) * g ** (t_ - n_) * (1 - g) ** n_ if t_ >= n_ else 0.0
            )
            got = float(negative_binomial_pmf(n_, t_, g))
            assert got == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_negative_binomial_gamma_zero_is_point_mass():
    pmf = negative_binomial_pmf(4, torch.arange(10), 0.0)
    expected = torch.zeros(10, dtype=torch.float64)
    expected[4] = 1.0
    assert torch.equal(pmf, expected)


def test_negative_binomial_long_times_are_finite():
    """t = 5000 with γ = 0.999: binomial coefficients near 1e1000, yet the pmf is exact."""
    n = torch.tensor([1, 5, 20])
    pmf = negative_binomial_pmf(n, 5000, 0.999)
    expected = [
        math.exp(
            math.lgamma(5000)
            - math.lgamma(5001 - k)
            - math.lgamma(k)
            + (5000 - k) * math.log(0.999)
            + k * math.log(0.001)
        )
        for k in n.tolist()
    ]
    assert torch.isfinite(pmf).all() and (pmf > 0).all()
    torch.testing.assert_close(pmf, torch.tensor(expected, dtype=torch.float64), rtol=1e-9, atol=0)


@pytest.mark.parametrize("model_gamma,gamma", PAIRS)
@pytest.mark.parametrize("horizon", [0, 1, 2, 10, 100, 1000, 5000])
def test_lemma1_terminal_weight(model_gamma, gamma, horizon):
    alpha = rollout_weights(model_gamma, gamma, horizon)
    w = terminal_weight(model_gamma, gamma, horizon)
    assert alpha.shape == (horizon,) and w.shape == ()
    assert torch.isfinite(alpha).all() and torch.isfinite(w)
    assert (alpha >= 0).all() and 0 <= w <= 1
    torch.testing.assert_close(w, 1 - alpha.sum(), rtol=0, atol=1e-12)


def test_weights_match_appendix_formula_where_it_is_stable():
    g, gt = 0.8, 0.99
    n = torch.arange(1, 51, dtype=torch.float64)
    appendix = (1 - gt) * (gt - g) ** (n - 1) / (1 - g) ** n
    torch.testing.assert_close(rollout_weights(g, gt, 50), appendix, rtol=1e-12, atol=0)


def test_weights_stable_where_appendix_formula_fails():
    """(γ̃-γ)^{n-1} underflows and (1-γ)^n underflows: the product form stays exact."""
    g, gt = 0.999, 0.9999
    alpha = rollout_weights(g, gt, 5000)
    n = torch.arange(1, 5001, dtype=torch.float64)
    naive = (1 - gt) * (gt - g) ** (n - 1) / (1 - g) ** n
    assert not torch.isfinite(naive).all()  # the appendix form breaks here ...
    ratio = (gt - g) / (1 - g)
    log_expected = math.log((1 - gt) / (1 - g)) + (n - 1) * math.log(ratio)
    torch.testing.assert_close(
        alpha.log(), log_expected, rtol=1e-12, atol=1e-9
    )  # ... ours does not


def test_remark2_gamma_zero():
    gt = 0.97
    alpha = rollout_weights(0.0, gt, 20)
    n = torch.arange(1, 21, dtype=torch.float64)
    torch.testing.assert_close(alpha, (1 - gt) * gt ** (n - 1), rtol=1e-13, atol=0)
    torch.testing.assert_close(
        terminal_weight(0.0, gt, 20), torch.tensor(gt**20, dtype=torch.float64)
    )


def test_equal_discounts_put_all_weight_on_first_step():
    alpha = rollout_weights(0.8, 0.8, 4)
    assert torch.equal(alpha, torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64))
    assert terminal_weight(0.8, 0.8, 0) == 1 and terminal_weight(0.8, 0.8, 3) == 0


def test_dtype_and_tensor_arguments():
    alpha = rollout_weights(torch.tensor(0.5), torch.tensor(0.75), 2, dtype=torch.float32)
    assert alpha.dtype == torch.float32
    assert terminal_weight(0.5, 0.75, 2, dtype=torch.float32).dtype == torch.float32


def test_keyword_names_are_model_gamma_and_gamma():
    # model_gamma: the γ-model's discount γ; gamma: the value discount γ̃ (TorchRL's meaning)
    torch.testing.assert_close(
        rollout_weights(model_gamma=0.5, gamma=0.75, horizon=3), rollout_weights(0.5, 0.75, 3)
    )
    assert terminal_weight(model_gamma=0.5, gamma=0.75, horizon=3) == terminal_weight(0.5, 0.75, 3)


@pytest.mark.parametrize("fn", [rollout_weights, terminal_weight])
@pytest.mark.parametrize(
    "args,match",
    [
        ((-0.1, 0.5, 1), r"model_gamma .* must lie in \[0, 1\), got -0.1"),
        ((1.0, 1.0, 1), r"model_gamma .* must lie in \[0, 1\), got 1.0"),
        ((float("nan"), 0.5, 1), r"model_gamma .* must lie in \[0, 1\), got nan"),
        (
            (0.9, 0.5, 1),
            r"gamma \(the value discount γ̃=0.5\) must be >= model_gamma \(the γ-model's "
            r"discount γ=0.9\)",
        ),
        ((0.5, 1.0, 1), r"gamma \(the value discount γ̃\) must be < 1, got 1.0"),
        ((0.5, 1.5, 1), r"gamma \(the value discount γ̃\) must be < 1, got 1.5"),
        ((0.5, 0.9, -1), r"horizon must be >= 0, got -1"),
        ((0.5, 0.9, 2.5), r"horizon must be an integer, got 2.5"),
        ((0.5, 0.9, 2.0), r"horizon must be an integer, got 2.0"),
        ((0.5, 0.9, True), r"horizon must be an integer, got True"),
        ((0.5, 0.9, "3"), r"horizon must be an integer, got '3'"),
        (("0.5", 0.9, 3), r"model_gamma must be a real number, got '0.5'"),
    ],
)
def test_bad_arguments_raise(fn, args, match):
    with pytest.raises(ValueError, match=match):
        fn(*args)


@pytest.mark.parametrize(
    "args,match",
    [
        ((0, 3, 0.5), r"n \(number of γ-model steps\) must be >= 1, got 0"),
        ((1, -1, 0.5), r"t \(elapsed time\) must be >= 0, got -1"),
        ((1.5, 3, 0.5), r"n must be an integer or integer tensor, got 1.5"),
        ((1, 3, 1.0), r"model_gamma .* must lie in \[0, 1\), got 1.0"),
    ],
)
def test_negative_binomial_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        negative_binomial_pmf(*args)
