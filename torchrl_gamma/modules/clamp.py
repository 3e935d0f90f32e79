"""`ClampedGammaModel`: keep a γ-model's samples inside the observation space (box, angles)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["ClampedGammaModel"]


class ClampedGammaModel(GammaModelModule):
    """Wraps a γ-model and clamps its samples to ``[low, high]`` (e.g. an env's bounds).

    A learned γ-model puts some mass outside the states the system can reach (an angular
    velocity beyond its limit, cos² + sin² ≠ 1 …); rewards and critics evaluated there add
    noise, not information, to γ-MVE targets. Clamping to the observation space's box is a
    projection that never moves a reachable state. Infinite bounds are no-ops. It implements
    only ``sample`` (the extension point), so it has no density; train the inner model, use
    the wrapper for value expansion.

    Args:
        gamma_model: the inner γ-model (not registered as a submodule: its parameters stay
            with whoever trains it).
        low, high: ``[obs_dim]`` bounds.
        angle_pairs: ``(i_cos, i_sin)`` index pairs of observation entries that encode an
            angle; each pair is projected onto the unit circle (before clamping), so that
            e.g. Pendulum's ``[cos θ, sin θ]`` stays a valid angle.
        constant_dims: observation entries the dynamics never change within an episode (e.g.
            Reacher's target position): a sample's are copied from the state it is
            conditioned on, so a composed rollout keeps its start's.
        derived: ``x [..., obs_dim] -> x`` recomputing the entries that are functions of the
            others (e.g. Reacher's fingertip from its joint angles), applied last; it must
            leave every reachable state unchanged.

    Example:
        >>> from torchrl_gamma import GaussianGammaModel
        >>> inner = GaussianGammaModel(2, 1, hidden_sizes=(8,))
        >>> model = ClampedGammaModel(inner, low=torch.tensor([-1.0, -1.0]), high=torch.ones(2))
        >>> bool(model.sample(torch.zeros(100, 2) + 5, torch.zeros(100, 1)).abs().max() <= 1)
        True
    """

    def __init__(
        self, gamma_model: GammaModelModule, low, high, angle_pairs=(), constant_dims=(),
        derived: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:  # fmt: skip
        if not isinstance(gamma_model, GammaModelModule):
            raise ValueError(
                f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
            )
        super().__init__(
            gamma_model.observation_dim,
            gamma_model.action_dim,
            in_keys=gamma_model.in_keys,
            out_keys=gamma_model.out_keys,
            validate_args=False,
        )
        low = torch.as_tensor(low, dtype=torch.get_default_dtype()).reshape(-1)
        high = torch.as_tensor(high, dtype=torch.get_default_dtype()).reshape(-1)
        if low.shape != (self.observation_dim,) or high.shape != low.shape:
            raise ValueError(
                f"low and high must have shape [{self.observation_dim}], got "
                f"{list(low.shape)} and {list(high.shape)}"
            )
        if not bool((low <= high).all()):
            raise ValueError(
                f"need low <= high everywhere, got low={low.tolist()}, high={high.tolist()}"
            )
        pairs = [tuple(int(i) for i in p) for p in angle_pairs]
        for p in pairs:
            if len(p) != 2 or not all(0 <= i < self.observation_dim for i in p):
                raise ValueError(
                    f"angle_pairs entries must be (i_cos, i_sin) indices below "
                    f"{self.observation_dim}, got {p}"
                )
        self.angle_pairs = pairs
        constant = [int(i) for i in constant_dims]
        if not all(0 <= i < self.observation_dim for i in constant):
            raise ValueError(
                f"constant_dims must be indices below {self.observation_dim}, got {constant}"
            )
        if derived is not None and not callable(derived):
            raise ValueError(f"derived must be a function of the states, got {derived!r}")
        self.constant_dims, self.derived = constant, derived
        self.__dict__["inner"] = gamma_model
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    def sample(self, observation, action, num_samples=None):
        x = self.inner.sample(observation, action, num_samples=num_samples)
        return self.project(x, observation)

    def project(self, x: torch.Tensor, observation: torch.Tensor | None = None) -> torch.Tensor:
        """States ``[..., obs_dim]`` projected as :meth:`sample` projects the inner model's:
        each angle pair onto the unit circle, then into ``[low, high]``, then the constant
        entries copied from ``observation`` (the conditioning states, broadcast against
        ``x``'s leading dims; needed when ``constant_dims`` is set), then ``derived`` (e.g. to
        score one set of samples with and without the projection)."""
        if self.angle_pairs:
            x = x.clone()
            for i, j in self.angle_pairs:
                norm = torch.sqrt(x[..., i] ** 2 + x[..., j] ** 2).clamp_min(1e-6)
                x[..., i], x[..., j] = x[..., i] / norm, x[..., j] / norm
        x = torch.maximum(torch.minimum(x, self.high.to(x)), self.low.to(x))
        if self.constant_dims:
            if observation is None:
                raise ValueError(
                    f"constant_dims {self.constant_dims} are copied from the conditioning "
                    "states: pass them as project(x, observation)"
                )
            dims = self.constant_dims  # x is the clamp's own new tensor: written in place
            x[..., dims] = observation[..., dims].to(x).expand(*x.shape[:-1], len(dims))
        return x if self.derived is None else self.derived(x)
