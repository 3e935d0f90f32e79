"""γ-model value expansion (Janner et al. 2020, Theorem 2), under both reward conventions."""

from __future__ import annotations

import functools

import torch

from torchrl_gamma.functional.rollout_weights import rollout_weights, terminal_weight

__all__ = ["CONVENTIONS", "gamma_mve_value"]

CONVENTIONS = ("departure", "arrival")


@functools.lru_cache(maxsize=256)
def _device_weights(model_gamma: float, gamma: float, horizon: int, dtype, device):
    """α_1..α_H and w_H on ``device``, computed once per setting (not copied each call)."""
    alpha = rollout_weights(model_gamma, gamma, horizon, dtype=dtype).to(device)
    return alpha, terminal_weight(model_gamma, gamma, horizon, dtype=dtype).to(device)


def gamma_mve_value(
    step_rewards: torch.Tensor,
    terminal_value: torch.Tensor,
    *,
    model_gamma: float,
    gamma: float,
    convention: str = "departure",
    first_reward: torch.Tensor | None = None,
    step_bonus: torch.Tensor | None = None,
    first_bonus: torch.Tensor | None = None,
) -> torch.Tensor:
    r"""γ-MVE state value V̂(s) from the H steps of a γ-model rollout started at s.

    With α_n, w_H the rollout weights (:func:`rollout_weights`, :func:`terminal_weight`), E_n
    expectations under the rollout's n-th step law μ_n, V the bootstrap value and h a per-state
    bonus (SAC: the entropy bonus ``-α log π(a|s)``; 0 otherwise):

    *departure* (rewards r(s, a) paid for the state left; Gymnasium/TorchRL data), with
    ``c = r + h`` (for SAC, r_π):

    .. math:: \hat V(s) = c_0 + \frac{\tilde\gamma}{1-\tilde\gamma}\sum_{n=1}^H \alpha_n E_n[c]
              + w_H\, E_H[V - c]

    *arrival* (rewards r(s_e) for the state arrived at; the appendix's formula), with
    ``c = r + γ̃ h``:

    .. math:: \hat V(s) = h_0 + \frac{1}{1-\tilde\gamma}\sum_{n=1}^H \alpha_n E_n[c]
              + w_H\, E_H[V - h]

    With h = 0 the arrival line is exactly Theorem 2. Both follow from Theorem 1 and
    α_{H+n} = w_H α_n (spec §3). H = 0 returns ``terminal_value`` itself (V̂ = V, exactly).

    See Janner et al. 2020, Theorem 2.

    Args:
        step_rewards: ``[*B, H]`` E_n[r] (sample means over the rollout at step n = 1..H).
        terminal_value: ``[*B]`` E_H[V(s^H)] (for H = 0: V(s)).
        model_gamma: γ of the γ-model.
        gamma: γ̃ of the value, >= γ.
        convention: ``"departure"`` or ``"arrival"``.
        first_reward: ``[*B]`` r(s, a^0) with a^0 ~ π(s) (departure, H >= 1).
        step_bonus: ``[*B, H]`` E_n[h]; ``None`` for 0.
        first_bonus: ``[*B]`` h(s); ``None`` for 0.

    Returns:
        ``[*B]`` V̂(s).

    Example:
        >>> r = torch.tensor([[1.0, 1.0]])  # reward 1 everywhere: V = 1 / (1 - 0.9) = 10
        >>> gamma_mve_value(r, torch.tensor([10.0]), model_gamma=0.5, gamma=0.9,
        ...                 first_reward=torch.tensor([1.0]))
        tensor([10.])
        >>> gamma_mve_value(r, torch.tensor([10.0]), model_gamma=0.5, gamma=0.9,
        ...                 convention="arrival")  # arrival: V(s) sums r(s_1), r(s_2), ...
        tensor([10.])
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"reward convention must be one of {CONVENTIONS}, got {convention!r}")
    horizon = step_rewards.shape[-1]
    if horizon == 0:
        return terminal_value
    dtype, device = step_rewards.dtype, step_rewards.device
    gt = float(gamma)
    alpha, w_h = _device_weights(float(model_gamma), gt, horizon, dtype, device)
    zero = torch.zeros((), dtype=dtype, device=device)
    step_bonus = zero if step_bonus is None else step_bonus
    first_bonus = zero if first_bonus is None else first_bonus
    if convention == "departure":
        if first_reward is None:
            raise ValueError("the departure convention needs first_reward = r(s, a^0), a^0 ~ π(s)")
        c = step_rewards + step_bonus
        c_last = c[..., -1]
        base, scale, offset_last = first_reward + first_bonus, gt / (1 - gt), c_last
    else:
        c = step_rewards + gt * step_bonus
        h_last = step_bonus[..., -1] if step_bonus.ndim else step_bonus
        base, scale, offset_last = first_bonus, 1 / (1 - gt), h_last
    return base + scale * (c * alpha).sum(-1) + w_h * (terminal_value - offset_last)
