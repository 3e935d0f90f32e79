"""`FlowMatchingGammaModel`: a γ-model sampled by integrating a learned conditional vector field."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from torchrl_gamma._checks import check_nonneg_int, check_positive_int
from torchrl_gamma.functional.flow_matching import INTEGRATORS, integrate
from torchrl_gamma.modules.parameterization import NormalizedGammaModel

__all__ = ["FlowMatchingGammaModel"]


NUM_FREQUENCIES = 4  # default Fourier features of the time


class FlowMatchingGammaModel(NormalizedGammaModel):
    r"""γ-model whose samples solve an ODE: a conditional vector field from Gaussian noise.

    .. math:: u_0 \sim \mathcal N(0, I), \qquad \frac{du_t}{dt} = v_\theta(u_t, t \mid \tilde s, a),
              \quad t \in [0, 1], \qquad s_e = \mathrm{decode}(u_1, s)

    in the normalised space of :class:`~torchrl_gamma.StateParameterization` (absolute or delta
    targets, like the flow and GAN γ-models). Trained by temporal-difference flow matching
    (Farebrother et al., "Temporal Difference Flows", ICML 2025): ``GammaModelLoss`` objectives
    ``"td_cfm"``, ``"td_cfm_c"`` (coupled) and ``"td2_cfm"``.

    ``num_steps`` fixed integration steps with ``method`` (``"euler"``: one field evaluation
    per step, error O(1/steps); ``"midpoint"``: two, error O(1/steps²)) trade speed for
    accuracy: sampling costs ``num_steps`` (×2 for midpoint) MLP passes, and the TD objectives
    integrate the *target* field once per update. It can be changed after training
    (``model.num_steps = 20``); ``benchmarks/speed/flow_matching.py`` measures both sides.

    No tractable density is provided (``log_prob`` raises ``NotImplementedError``); the
    instantaneous change of variables would cost a divergence per step.

    The field is an MLP on ``[u, t, sin/cos(2π k t) for k = 1..F, s̃, a]`` (SiLU; F =
    ``num_frequencies``, 4 by default, 0 for the raw time only).

    Args:
        observation_dim, action_dim: sizes of s and a.
        hidden_sizes: MLP hidden layers.
        num_steps: integration steps for sampling (and TD targets).
        method: ``"euler"`` or ``"midpoint"``.
        num_frequencies: F, Fourier features of the time ``t`` fed to the field.
        delta: model ``s_e - s`` instead of ``s_e`` (default True).
        in_keys, out_keys, validate_args: see :class:`~torchrl_gamma.GammaModelModule`.

    Example:
        >>> model = FlowMatchingGammaModel(3, 1, hidden_sizes=(16,), num_steps=4)
        >>> obs, act = torch.randn(5, 3), torch.randn(5, 1)
        >>> model.sample(obs, act, num_samples=2).shape
        torch.Size([2, 5, 3])
        >>> u, t = torch.randn(5, 3), torch.rand(5, 1)
        >>> model.vector_field(u, t, obs, act).shape
        torch.Size([5, 3])
    """

    NUM_FREQUENCIES = NUM_FREQUENCIES

    compile_methods = ("_sample", "flow", "vector_field")

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        hidden_sizes: Sequence[int] = (128, 128),
        num_steps: int = 4,
        method: str = "midpoint",
        num_frequencies: int = NUM_FREQUENCIES,
        delta: bool = True,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        validate_args: bool = False,
    ) -> None:
        super().__init__(
            observation_dim,
            action_dim,
            in_keys=in_keys,
            out_keys=out_keys,
            validate_args=validate_args,
            delta=delta,
        )
        self.num_steps = check_positive_int(num_steps, "num_steps")
        if method not in INTEGRATORS:
            raise ValueError(f"method must be one of {INTEGRATORS}, got {method!r}")
        self.method = method
        self.num_frequencies = check_nonneg_int(num_frequencies, "num_frequencies")
        time_features = 1 + 2 * self.num_frequencies
        self.net = MLP(
            in_features=2 * observation_dim + time_features + action_dim,
            out_features=observation_dim,
            num_cells=list(hidden_sizes),
            activation_class=nn.SiLU,
        )
        self.register_buffer(
            "frequencies", 2 * math.pi * torch.arange(1, self.num_frequencies + 1.0)
        )

    # ---------------------------------------------------------------- the field
    def field(self, u: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """``v_θ(u, t | context)`` with a precomputed :meth:`StateParameterization.context`;
        ``u [*B, D]``, ``t [*B, 1]``, ``context [*B, D + A]`` -> ``[*B, D]``."""
        lead = u.shape[:-1]
        t = t.expand(*lead, 1)
        wt = t * self.frequencies.to(t)
        return self.net(torch.cat([u, t, wt.sin(), wt.cos(), context.expand(*lead, -1)], -1))

    def vector_field(self, u, t, observation, action) -> torch.Tensor:
        """``v_θ(u, t | s, a)`` in the normalised space: ``u [*S, *B, D]``, ``t`` broadcastable
        to ``[*S, *B, 1]``, ``observation [*B, D]``, ``action [*B, A]``."""
        return self.field(u, t, self.param.context(observation, action))

    def flow(self, u0, observation, action, t_end=1.0) -> torch.Tensor:
        """Integrate the field from noise ``u0 [*B, D]`` to ``t_end`` (float or ``[*B, 1]``)."""
        context = self.param.context(observation, action)
        return integrate(
            lambda u, t: self.field(u, t, context), u0, t_end, self.num_steps, self.method
        )

    # ------------------------------------------------------------ GammaModelModule
    def _sample(self, observation, action, num_samples):
        u0 = torch.randn(
            num_samples, *observation.shape, device=observation.device, dtype=observation.dtype
        )
        return self.param.decode(self.flow(u0, observation, action), observation)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", num_steps={self.num_steps}, method={self.method!r}"
