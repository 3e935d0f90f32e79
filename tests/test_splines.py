"""`functional.rational_quadratic_spline`: nflows' spline exactly, without host syncs."""

import pytest
import torch
from nflows.transforms.splines import rational_quadratic_spline as nflows_spline

from torchrl_gamma.functional.splines import rational_quadratic_spline


def _params(n=300, bins=8, scale=3.0):
    return (
        torch.randn(n, bins) * scale,
        torch.randn(n, bins) * scale,
        torch.randn(n, bins + 1) * scale,
    )


@pytest.mark.parametrize("inverse", [False, True])
def test_equals_nflows_bit_for_bit(inverse):
    w, h, d = _params()
    x = torch.rand(300) * 20 - 10
    x[:3] = torch.tensor([-10.0, 10.0, 0.0])  # both edges and the middle
    kw = dict(inverse=inverse, left=-10.0, right=10.0, bottom=-10.0, top=10.0)
    ours = rational_quadratic_spline(x, w.clone(), h.clone(), d.clone(), **kw)
    ref = nflows_spline(x, w.clone(), h.clone(), d.clone(), **kw)
    for a, b in zip(ours, ref, strict=True):
        assert torch.equal(a, b)


def test_inverse_undoes_forward_and_negates_logdet():
    w, h, d = _params(scale=1.0)
    x = torch.rand(300)
    y, logdet = rational_quadratic_spline(x, w, h, d)
    x_back, inv_logdet = rational_quadratic_spline(y, w, h, d, inverse=True)
    torch.testing.assert_close(x_back, x, atol=1e-5, rtol=0)
    torch.testing.assert_close(inv_logdet, -logdet, atol=1e-4, rtol=0)


def test_logdet_is_the_log_slope():
    w, h, d = _params(n=50, scale=1.0)
    x = (torch.rand(50) * 0.9 + 0.05).double()
    w, h, d = w.double(), h.double(), d.double()
    eps = 1e-6
    hi, _ = rational_quadratic_spline(x + eps, w, h, d)
    lo, _ = rational_quadratic_spline(x - eps, w, h, d)
    _, logdet = rational_quadratic_spline(x, w, h, d)
    torch.testing.assert_close(logdet, ((hi - lo) / (2 * eps)).log(), atol=1e-5, rtol=0)


def test_traces_into_one_graph():
    """No data-dependent branch or assert: dynamo captures it whole (what nflows' cannot)."""
    w, h, d = _params(n=16)
    x = torch.rand(16)
    compiled = torch.compile(rational_quadratic_spline, backend="eager", fullgraph=True)
    for a, b in zip(compiled(x, w, h, d), rational_quadratic_spline(x, w, h, d), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(Exception):  # noqa: B017 - the reference does break the graph
        torch.compile(nflows_spline, backend="eager", fullgraph=True)(x, w, h, d)


def test_too_many_bins_for_the_minimum_width_raises():
    w, h, d = _params(n=4, bins=8)
    with pytest.raises(ValueError, match="min_bin_width"):
        rational_quadratic_spline(torch.rand(4), w, h, d, min_bin_width=0.2)
