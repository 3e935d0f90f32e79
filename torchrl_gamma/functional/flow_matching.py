r"""Conditional flow matching: the linear probability path, ODE integration, a closed form.

The (rectified / optimal-transport) conditional path from noise ``u0 ~ N(0, I)`` to an
endpoint ``u1`` and its velocity:

.. math:: u_t = (1 - t)\, u_0 + t\, u_1, \qquad \frac{d u_t}{dt} = u_1 - u_0 .

A field ``v(u, t)`` regressed onto ``u1 - u0`` at ``u_t`` converges to the *marginal* field
``E[u1 - u0 | u_t = u]``, whose ODE carries N(0, I) to the law of ``u1`` (Lipman et al. 2023).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from torchrl_gamma._checks import check_positive_int

__all__ = ["INTEGRATORS", "gaussian_marginal_velocity", "integrate", "linear_path"]

INTEGRATORS = ("euler", "midpoint")


def linear_path(u0: torch.Tensor, u1: torch.Tensor, t: torch.Tensor):
    r"""Point and velocity of the linear conditional path at time ``t``.

    Args:
        u0, u1: ``[*B, D]`` path start (noise) and end.
        t: ``[*B, 1]`` times in [0, 1].

    Returns:
        ``(u_t, u1 - u0)``, both ``[*B, D]``.

    Example:
        >>> linear_path(torch.zeros(1, 2), torch.ones(1, 2), torch.tensor([[0.25]]))
        (tensor([[0.2500, 0.2500]]), tensor([[1., 1.]]))
    """
    return (1 - t) * u0 + t * u1, u1 - u0


def integrate(
    field: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    u0: torch.Tensor,
    t_end: torch.Tensor | float = 1.0,
    num_steps: int = 10,
    method: str = "midpoint",
) -> torch.Tensor:
    r"""Solve ``du/dt = field(u, t)`` from ``t = 0`` to ``t_end`` with fixed steps.

    ``t_end`` may differ per row (``[*B, 1]``): each row takes ``num_steps`` steps of size
    ``h = t_end / num_steps`` (TD²-CFM integrates each sample to its own time).

    .. math:: \text{euler: } u \leftarrow u + h\, v(u, t) \qquad
              \text{midpoint: } u \leftarrow u + h\, v\big(u + \tfrac h2 v(u, t),\, t + \tfrac h2\big)

    Cost: ``num_steps`` (Euler) or ``2 num_steps`` (midpoint) field evaluations; the error is
    O(h) resp. O(h²).

    Args:
        field: ``(u [*B, D], t [*B, 1]) -> [*B, D]``.
        u0: ``[*B, D]`` initial points.
        t_end: end time(s), float or ``[*B, 1]``.
        num_steps: steps per row.
        method: ``"euler"`` or ``"midpoint"``.

    Example:
        >>> u = integrate(lambda u, t: -u, torch.ones(1, 1), 1.0, num_steps=100)
        >>> round(float(u), 4)  # exp(-1) = 0.3679 (midpoint error ~ 1e-6)
        0.3679
    """
    num_steps = check_positive_int(num_steps, "num_steps")
    if method not in INTEGRATORS:
        raise ValueError(f"method must be one of {INTEGRATORS}, got {method!r}")
    if isinstance(t_end, torch.Tensor):
        t_end = t_end.to(dtype=u0.dtype, device=u0.device).expand(*u0.shape[:-1], 1)
    else:  # filled on the device: no host-to-device copy
        t_end = torch.full((*u0.shape[:-1], 1), float(t_end), dtype=u0.dtype, device=u0.device)
    h = t_end / num_steps
    u, t = u0, torch.zeros_like(t_end)
    for _ in range(num_steps):
        v = field(u, t)
        if method == "midpoint":
            v = field(u + 0.5 * h * v, t + 0.5 * h)
        u, t = u + h * v, t + h
    return u


def gaussian_marginal_velocity(
    u: torch.Tensor, t: torch.Tensor, mean: torch.Tensor, std: torch.Tensor
) -> torch.Tensor:
    r"""The optimal (marginal) field of the linear path from N(0, I) to N(m, diag(s²)).

    With ``u0 ~ N(0, I)`` and ``u1 ~ N(m, s²)`` independent, ``u_t`` is Gaussian with mean
    ``t m`` and variance ``(1-t)² + t² s²`` per dimension, and

    .. math:: v^*(u, t) = E[u_1 - u_0 \mid u_t = u]
              = m + \frac{t s^2 - (1 - t)}{(1-t)^2 + t^2 s^2}\, (u - t m).

    Its ODE maps N(0, I) exactly onto N(m, s²) — the closed form the flow-matching tests check
    regression targets and integrators against.

    Example:
        >>> m, s = torch.tensor([2.0]), torch.tensor([0.5])
        >>> u1 = integrate(lambda u, t: gaussian_marginal_velocity(u, t, m, s),
        ...                torch.tensor([[0.0], [1.0]]), num_steps=200)
        >>> [round(float(x), 3) for x in u1]  # the quantile map: m + s u0
        [2.0, 2.5]
    """
    var = (1 - t) ** 2 + t**2 * std**2
    return mean + (t * std**2 - (1 - t)) / var * (u - t * mean)
