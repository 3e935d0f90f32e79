"""Argument checks shared by the package: each raises ``ValueError`` naming the value and the rule."""

from __future__ import annotations

import math
import numbers

import torch

__all__ = [
    "check_discounts",
    "check_gamma",
    "check_model_gamma",
    "check_nonneg_int",
    "check_positive_int",
]


def _as_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real | torch.Tensor):
        raise ValueError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    if isinstance(value, torch.Tensor):
        if value.numel() != 1:
            raise ValueError(f"{name} must be a scalar, got a tensor of shape {tuple(value.shape)}")
        value = value.item()
    return float(value)


def check_model_gamma(model_gamma, name: str = "model_gamma") -> float:
    """Return ``model_gamma`` as a float after checking ``0 <= model_gamma < 1``."""
    g = _as_float(name, model_gamma)
    if not 0.0 <= g < 1.0:
        raise ValueError(f"{name} (the γ-model discount γ) must lie in [0, 1), got {model_gamma!r}")
    return g


def check_gamma(gamma, name: str = "gamma") -> float:
    """Return the value discount ``gamma`` (γ̃) as a float after checking ``0 <= gamma < 1``."""
    g = _as_float(name, gamma)
    if not 0.0 <= g < 1.0:
        raise ValueError(f"{name} (the value discount γ̃) must lie in [0, 1), got {gamma!r}")
    return g


def check_discounts(model_gamma, gamma) -> tuple[float, float]:
    """Check ``0 <= model_gamma <= gamma < 1`` and return both as floats.

    ``model_gamma`` is the γ-model's discount γ, ``gamma`` the value discount γ̃ (TorchRL's
    meaning of ``gamma``)."""
    g = check_model_gamma(model_gamma)
    gt = _as_float("gamma", gamma)
    if not gt < 1.0:
        raise ValueError(
            f"gamma (the value discount γ̃) must be < 1, got {gamma!r}: "
            "an undiscounted value has no γ-model re-weighting"
        )
    if not gt >= g:
        raise ValueError(
            f"gamma (the value discount γ̃={gamma!r}) must be >= model_gamma (the γ-model's "
            f"discount γ={model_gamma!r}): "
            "a γ-model rollout can only be re-weighted to a longer horizon (Theorem 1)"
        )
    return g, gt


def check_nonneg_int(value, name: str) -> int:
    """Return ``value`` as an ``int`` after checking it is an integer ``>= 0`` (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value):
            raise ValueError(f"{name} must be an integer, got {value!r}; pass int({name})")
        raise ValueError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return int(value)


def check_positive_int(value, name: str) -> int:
    """Return ``value`` as an ``int`` after checking it is an integer ``>= 1``."""
    v = check_nonneg_int(value, name)
    if v < 1:
        raise ValueError(f"{name} must be >= 1, got {value}")
    return v
