"""Sample distances against closed forms for Gaussians."""

import math

import pytest
import torch

from torchrl_gamma.functional import earth_movers_distance, energy_distance, sliced_wasserstein


def _abs_gauss_mean(mu, var):
    """E|Z| for Z ~ N(mu, var)."""
    s = math.sqrt(var)
    return s * math.sqrt(2 / math.pi) * math.exp(-(mu**2) / (2 * var)) + mu * math.erf(
        mu / (s * math.sqrt(2))
    )


@pytest.mark.parametrize("mu,s1,s2", [(0.0, 1.0, 1.0), (1.0, 1.0, 1.0), (0.5, 1.0, 2.0)])
def test_energy_distance_1d_gaussians(mu, s1, s2):
    """Closed form: 2E|X-Y| - E|X-X'| - E|Y-Y'| with Gaussian differences.

    n = 4000 per side: the estimator's standard deviation is ~0.01 here, so 0.05 is 5 sd.
    """
    g = torch.Generator().manual_seed(0)
    x = torch.randn(4000, 1, generator=g, dtype=torch.float64) * s1
    y = torch.randn(4000, 1, generator=g, dtype=torch.float64) * s2 + mu
    exact = (
        2 * _abs_gauss_mean(mu, s1**2 + s2**2)
        - _abs_gauss_mean(0, 2 * s1**2)
        - _abs_gauss_mean(0, 2 * s2**2)
    )
    assert float(energy_distance(x, y)) == pytest.approx(exact, abs=0.05)


@pytest.mark.parametrize(
    "dim,shift,s1,s2", [(1, 1.0, 1.0, 2.0), (3, 2.0, 1.0, 1.0), (5, 1.0, 0.5, 1.5)]
)
def test_sliced_wasserstein_isotropic_gaussians(dim, shift, s1, s2):
    """SW2² = |Δμ|²/D + (σ1 - σ2)² for isotropic Gaussians (each projection is 1-D Gaussian).

    n = 5000 and 256 directions: quantile matching and direction sampling together were at
    most 0.038 from the exact value over these three cases and generator seeds 0-3 (0.045 with
    20,000 samples and 512 directions, at 30x the time); tolerance 0.05.
    """
    g = torch.Generator().manual_seed(1)
    mu = torch.zeros(dim, dtype=torch.float64)
    mu[0] = shift
    x = torch.randn(5000, dim, generator=g, dtype=torch.float64) * s1
    y = torch.randn(5000, dim, generator=g, dtype=torch.float64) * s2 + mu
    exact = math.sqrt(shift**2 / dim + (s1 - s2) ** 2)
    got = float(sliced_wasserstein(x, y, 256, generator=g))
    assert got == pytest.approx(exact, abs=0.05)


def test_distance_errors():
    with pytest.raises(ValueError, match=r"same D, got \[4, 2\] and \[4, 3\]"):
        energy_distance(torch.zeros(4, 2), torch.zeros(4, 3))
    with pytest.raises(ValueError, match="at least 2 samples"):
        energy_distance(torch.zeros(1, 2), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="equal sample counts"):
        sliced_wasserstein(torch.zeros(5, 2), torch.zeros(4, 2))


def test_earth_movers_distance_exact_identities():
    """Exact for empirical measures: a rigid shift by m costs |m|; in 1-D the optimal plan
    matches order statistics; W1 >= |mean(x) - mean(y)| (Kantorovich-Rubinstein, f linear)."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(400, 3, generator=g, dtype=torch.float64)
    m = torch.tensor([1.0, -2.0, 2.0], dtype=torch.float64)
    assert float(earth_movers_distance(x, x + m)) == pytest.approx(3.0, abs=1e-9)
    a = torch.randn(300, 1, generator=g, dtype=torch.float64)
    b = torch.rand(300, 1, generator=g, dtype=torch.float64) * 3
    sorted_gap = float((a.sort(0).values - b.sort(0).values).abs().mean())
    assert float(earth_movers_distance(a, b)) == pytest.approx(sorted_gap, abs=1e-9)
    y = torch.randn(400, 3, generator=g, dtype=torch.float64) * 2 + 0.5
    assert float(earth_movers_distance(x, y)) >= float((x.mean(0) - y.mean(0)).norm()) - 1e-12
    assert float(earth_movers_distance(x, x[torch.randperm(400, generator=g)])) == 0.0
    with pytest.raises(ValueError, match="equal sample counts"):
        earth_movers_distance(torch.zeros(5, 2), torch.zeros(4, 2))
