"""Fixed affine normalisation and the absolute/delta parameterisation shared by generators."""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["NormalizedGammaModel", "StateParameterization"]


class StateParameterization(nn.Module):
    r"""Maps between observations and the normalised space a generator works in.

    The generator models ``u = (y - target_loc) / target_scale`` where ``y = s_e`` (absolute)
    or ``y = s_e - s`` (``delta=True``, as the released γ-model code does), conditioned on
    ``((s - obs_loc) / obs_scale, a)``. The statistics are fixed buffers (saved in the
    ``state_dict``, never trained); ``log_abs_det`` is the log-Jacobian of ``u -> s_e``,
    ``Σ_i log target_scale_i``, so that ``log μ(s_e) = log p(u) - log_abs_det``.

    Args:
        observation_dim: size of observations.
        delta: model the offset ``s_e - s`` instead of ``s_e``.

    Example:
        >>> p = StateParameterization(2, delta=True)
        >>> obs = torch.randn(100, 2) * 5 + 3
        >>> p.fit(obs)
        >>> s, s_e = obs[:4], obs[4:8]
        >>> torch.allclose(p.decode(p.encode(s_e, s), s), s_e, atol=1e-5)
        True
    """

    def __init__(self, observation_dim: int, *, delta: bool = False) -> None:
        super().__init__()
        self.delta = bool(delta)
        self.register_buffer("obs_loc", torch.zeros(observation_dim))
        self.register_buffer("obs_scale", torch.ones(observation_dim))
        self.register_buffer("target_loc", torch.zeros(observation_dim))
        self.register_buffer("target_scale", torch.ones(observation_dim))
        # bumped by every set(): a host-side way to tell that the statistics changed
        self.statistics_version = 0

    @torch.no_grad()
    def set(
        self,
        obs_loc=None,
        obs_scale=None,
        target_loc=None,
        target_scale=None,
    ) -> None:
        """Set any of the four statistics (tensors or sequences of size ``observation_dim``)."""
        for name, value in (
            ("obs_loc", obs_loc),
            ("obs_scale", obs_scale),
            ("target_loc", target_loc),
            ("target_scale", target_scale),
        ):
            if value is None:
                continue
            buf = getattr(self, name)
            value = torch.as_tensor(value, dtype=buf.dtype, device=buf.device)
            if value.shape != buf.shape:
                raise ValueError(
                    f"{name} must have shape {list(buf.shape)}, got {list(value.shape)}"
                )
            if not bool(torch.isfinite(value).all()):
                raise ValueError(f"{name} must be finite, got {value.tolist()}")
            if name.endswith("scale") and not bool((value > 0).all()):
                raise ValueError(f"{name} must be > 0 everywhere, got {value.tolist()}")
            buf.copy_(value)
            self.statistics_version += 1

    @torch.no_grad()
    def fit(self, observation: torch.Tensor, min_scale: float = 1e-3) -> None:
        """Set the statistics from a batch of observations ``[N, D]`` (N >= 2).

        ``obs_loc/obs_scale`` are the mean and standard deviation. Absolute targets use the
        same; delta targets use loc 0 and scale ``sqrt(2) * std``, the spread of the difference
        of two independent states — the long-horizon limit of ``s_e - s``.
        """
        flat = observation.reshape(-1, observation.shape[-1])
        if flat.shape[0] < 2:
            raise ValueError(f"fit needs at least 2 observations, got {flat.shape[0]}")
        loc = flat.mean(0)
        scale = flat.std(0).clamp_min(min_scale)
        self.set(obs_loc=loc, obs_scale=scale)
        if self.delta:
            self.set(target_loc=torch.zeros_like(loc), target_scale=math.sqrt(2.0) * scale)
        else:
            self.set(target_loc=loc, target_scale=scale)

    def context(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Conditioning vector ``[(s - obs_loc) / obs_scale, a]``."""
        return torch.cat([(observation - self.obs_loc) / self.obs_scale, action], dim=-1)

    def encode(self, future_observation: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """``s_e -> u``."""
        y = future_observation - observation if self.delta else future_observation
        return (y - self.target_loc) / self.target_scale

    def decode(self, u: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """``u -> s_e`` (``u`` may carry extra leading sample dims)."""
        y = u * self.target_scale + self.target_loc
        return y + observation if self.delta else y

    def log_abs_det(self) -> torch.Tensor:
        """``log |d s_e / d u| = Σ log target_scale`` (0-dim)."""
        return self.target_scale.log().sum()

    def extra_repr(self) -> str:
        return f"delta={self.delta}"


class NormalizedGammaModel(GammaModelModule):
    """A :class:`GammaModelModule` that generates in a normalised space (``self.param``).

    Base of the flow and GAN γ-models: holds a :class:`StateParameterization` and exposes
    ``delta``, ``set_normalization`` and ``fit_normalization``. Keyword arguments other than
    ``delta`` go to :class:`GammaModelModule`.
    """

    def __init__(self, observation_dim: int, action_dim: int, *, delta: bool = False, **kwargs):
        super().__init__(observation_dim, action_dim, **kwargs)
        self.param = StateParameterization(observation_dim, delta=delta)

    @property
    def delta(self) -> bool:
        """Whether the model generates ``s_e - s`` rather than ``s_e``."""
        return self.param.delta

    def set_normalization(self, obs_loc=None, obs_scale=None, target_loc=None, target_scale=None):
        """Set the fixed normalisation statistics; see :meth:`StateParameterization.set`."""
        self.param.set(obs_loc, obs_scale, target_loc, target_scale)

    def fit_normalization(self, observation: torch.Tensor) -> None:
        """Set the normalisation from data; see :meth:`StateParameterization.fit`."""
        self.param.fit(observation)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", delta={self.delta}"
