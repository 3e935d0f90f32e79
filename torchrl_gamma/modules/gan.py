"""`GANGammaModel`: a conditional-GAN γ-model, generator g(z, s, a) and discriminator D(x, s, a)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP

from torchrl_gamma._checks import check_positive_int
from torchrl_gamma.modules.parameterization import NormalizedGammaModel

__all__ = ["GANGammaModel"]


class GANGammaModel(NormalizedGammaModel):
    r"""Adversarial γ-model (Janner et al. 2020, Algorithm 1).

    .. math::

        s_e = \mathrm{decode}\big(g_\theta(z, \tilde s, a)\big), \quad z \sim \mathcal N(0, I_k);
        \qquad D_\phi(x, s, a) \in \mathbb R \text{ (a logit)}

    Both networks are MLPs with 2 hidden layers of 256 and leaky-ReLU activations (paper
    defaults), conditioned on the normalised observation and the action (see
    :class:`StateParameterization`; ``delta=True`` generates ``s_e - s``). Samples are
    reparameterised. There is no density: ``log_prob`` raises ``NotImplementedError``.
    The discriminator is a submodule (``self.discriminator``) so that it travels with the model;
    give it its own optimiser (``model.discriminator.parameters()``) and the generator
    ``model.generator_parameters()``.

    Args:
        observation_dim: observation size D.
        action_dim: action size.
        noise_dim: size k of the generator's noise.
        hidden_sizes: hidden layers of the generator and of the discriminator.
        delta: generate ``s_e - s`` instead of ``s_e``.
        in_keys, out_keys, validate_args: see :class:`GammaModelModule`.

    Example:
        >>> model = GANGammaModel(3, 1, hidden_sizes=(32, 32))
        >>> obs, act = torch.randn(8, 3), torch.randn(8, 1)
        >>> s_e = model.sample(obs, act, num_samples=4)
        >>> s_e.shape, model.discriminate(s_e, obs, act).shape
        (torch.Size([4, 8, 3]), torch.Size([4, 8]))
    """

    compile_methods = ("_sample", "discriminate")

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        noise_dim: int = 16,
        hidden_sizes: Sequence[int] = (256, 256),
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
        self.noise_dim = check_positive_int(noise_dim, "noise_dim")
        hidden = [check_positive_int(h, "hidden_sizes entry") for h in hidden_sizes]
        context_dim = observation_dim + action_dim
        self.generator = MLP(
            in_features=self.noise_dim + context_dim,
            out_features=observation_dim,
            num_cells=hidden,
            activation_class=nn.LeakyReLU,
        )
        self.discriminator = MLP(
            in_features=observation_dim + context_dim,
            out_features=1,
            num_cells=hidden,
            activation_class=nn.LeakyReLU,
        )

    def generator_parameters(self):
        """Parameters of the generator only (not the discriminator)."""
        return self.generator.parameters()

    def _sample(self, observation, action, num_samples):
        context = self.param.context(observation, action).expand(num_samples, -1, -1)
        z = torch.randn(
            *context.shape[:-1], self.noise_dim, device=context.device, dtype=context.dtype
        )
        u = self.generator(torch.cat([z, context], dim=-1))
        return self.param.decode(u, observation)

    def discriminate(
        self, future_observation: torch.Tensor, observation: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Discriminator logits D(x, s, a): ``[*B]`` or ``[S, *B]`` like ``log_prob``.

        Inputs are normalised like the generator's outputs, so D sees ``u``, not raw states.
        """
        _, obs, act = self._broadcast_condition(future_observation, observation, action)
        u = self.param.encode(future_observation, obs)
        x = torch.cat([u, self.param.context(obs, act)], dim=-1)
        return self.discriminator(x).squeeze(-1)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", noise_dim={self.noise_dim}"
