"""`GammaModelLoss`: generative temporal-difference training of γ-models (TorchRL LossModule)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch.nn import functional as F
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule

from torchrl_gamma._checks import check_model_gamma, check_positive_int
from torchrl_gamma.functional.flow_matching import linear_path
from torchrl_gamma.functional.targets import (
    bootstrap_weight,
    bootstrapped_log_prob,
    gaussian_log_prob,
    sample_bootstrapped,
)
from torchrl_gamma.modules.actor_dist import reused_distribution
from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["OBJECTIVES", "GammaModelLoss"]

DENSITY_OBJECTIVES = ("density", "mle")
GAN_OBJECTIVES = ("gan", "lsgan")
FLOW_MATCHING_OBJECTIVES = ("td_cfm", "td_cfm_c", "td2_cfm")
OBJECTIVES = DENSITY_OBJECTIVES + GAN_OBJECTIVES + FLOW_MATCHING_OBJECTIVES


class GammaModelLoss(LossModule):
    r"""Generative TD loss for γ-models (Janner et al. 2020, Algorithms 1 and 2).

    Fits μ_θ(·|s, a) to the bootstrapped target, with μ_θ̄ a Polyak-averaged copy:

    .. math::

        \mu_{\text{target}}(x \mid s, a) = (1-w)\, \mathcal N(x; s', \sigma^2 I)
        + w\, \mu_{\bar\theta}(x \mid s', a'), \qquad w = \gamma\,(1 - \text{terminated}),
        \quad a' \sim \pi(\cdot \mid s').

    Objectives: ``"mle"`` (maximise log μ_θ(x|s,a), x ~ μ_target), ``"density"`` (regress log
    μ_θ onto log μ_target at samples of a mixture whose weight uses ``sample_gamma``), ``"gan"``
    / ``"lsgan"`` (a conditional discriminator, :class:`~torchrl_gamma.GANGammaModel`),
    ``"td_cfm"``, ``"td_cfm_c"``, ``"td2_cfm"`` (temporal-difference flow matching,
    :class:`~torchrl_gamma.FlowMatchingGammaModel`). The guide's "Training a gamma-model" section
    has each objective's formula, the outputs and the keys.

    Terminated transitions are absorbing (w = 0); truncated ones bootstrap. a' is drawn from
    ``actor_network`` (RANDOM exploration, no gradient), which is held by reference:
    ``loss.parameters()`` are the γ-model's only. Move the target with TorchRL's
    ``SoftUpdate(loss, tau=5e-3)``. ``model_gamma`` is a buffer: assign a float
    (``loss.model_gamma = 0.9``, or :class:`~torchrl_gamma.DiscountSchedule`) to schedule it.

    Shapes: ``observation [*B, D]``, ``action [*B, A]``, ``("next", "observation") [*B, D]``,
    ``("next", "terminated") [*B, 1]``; the output TensorDict has batch size ``[]``, with
    ``loss_gamma_model`` (and ``loss_discriminator`` for a GAN) and detached diagnostics.

    Args:
        gamma_model: the γ-model to train (any :class:`GammaModelModule` the objective fits).
        actor_network: the policy whose γ-model this is: reads ``observation``, writes
            ``action``.
        model_gamma: the γ-model's discount γ in [0, 1).
        objective: one of :data:`OBJECTIVES`.
        sigma: std of the single-step Gaussian term (the paper: σ² = 1e-2).
        num_samples: target samples per (s, a); default 1, or 512 for a GAN (the paper's).
        sample_gamma: ``"density"`` only: the sampling mixture's weight, fixed (``None``:
            ``model_gamma``'s at every step).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_gamma import FlowGammaModel
        >>> model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(32,))
        >>> actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
        >>> loss = GammaModelLoss(model, actor_network=actor, model_gamma=0.5)
        >>> updater = SoftUpdate(loss, tau=5e-3)
        >>> td = TensorDict({"observation": torch.randn(16, 3), "action": torch.randn(16, 1),
        ...                  ("next", "observation"): torch.randn(16, 3),
        ...                  ("next", "terminated"): torch.zeros(16, 1, dtype=torch.bool)}, [16])
        >>> out = loss(td)
        >>> out["loss_gamma_model"].backward()
        >>> updater.step()
        >>> sorted(out.keys())
        ['bootstrap_fraction', 'log_prob_target_samples', 'loss_gamma_model', 'model_gamma']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys; see the class docstring.

        Attributes:
            observation: current observation s. Defaults to ``"observation"``.
            action: action a. Defaults to ``"action"``.
            next_observation: next observation s'. Defaults to ``("next", "observation")``.
            terminated: termination flag of the transition. Defaults to
                ``("next", "terminated")``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")
        terminated: NestedKey = ("next", "terminated")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    _schedulable_buffers = frozenset({"model_gamma"})

    gamma_model: GammaModelModule
    gamma_model_params: TensorDictParams
    target_gamma_model_params: TensorDictParams

    def __init__(
        self,
        gamma_model: GammaModelModule,
        *,
        actor_network: TensorDictModuleBase,
        model_gamma: float,
        objective: str = "mle",
        sigma: float = 0.1,
        num_samples: int | None = None,
        sample_gamma: float | None = None,
    ) -> None:
        if not isinstance(gamma_model, GammaModelModule):
            raise ValueError(
                f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
            )
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        if objective in DENSITY_OBJECTIVES and not gamma_model.has_log_prob:
            raise ValueError(
                f"objective {objective!r} needs a γ-model with a density, but "
                f"{type(gamma_model).__name__} has no log_prob; use objective='gan' or "
                "'lsgan' with a GANGammaModel, or a FlowGammaModel"
            )
        if objective in GAN_OBJECTIVES and not (
            callable(getattr(gamma_model, "discriminate", None))
            and isinstance(getattr(gamma_model, "discriminator", None), torch.nn.Module)
        ):
            raise ValueError(
                f"objective {objective!r} needs a γ-model with a discriminator (a "
                "`discriminator` module and a `discriminate(x, observation, action)` method, "
                f"e.g. GANGammaModel); got {type(gamma_model).__name__}"
            )
        if objective in FLOW_MATCHING_OBJECTIVES and not (
            callable(getattr(gamma_model, "vector_field", None))
            and callable(getattr(gamma_model, "flow", None))
        ):
            raise ValueError(
                f"objective {objective!r} needs a flow-matching γ-model (`vector_field(u, t, "
                "observation, action)` and `flow(u0, observation, action, t_end)`, e.g. "
                f"FlowMatchingGammaModel); got {type(gamma_model).__name__}"
            )
        if not callable(actor_network):
            raise ValueError(f"actor_network must be a TorchRL actor, got {actor_network!r}")
        if not (isinstance(sigma, int | float) and sigma > 0):
            raise ValueError(f"sigma (single-step Gaussian std) must be > 0, got {sigma!r}")
        super().__init__()
        self.objective = objective
        self.sigma = float(sigma)
        default_samples = 512 if objective in GAN_OBJECTIVES else 1
        self.num_samples = check_positive_int(
            default_samples if num_samples is None else num_samples, "num_samples"
        )
        model_gamma = check_model_gamma(model_gamma)
        if sample_gamma is not None and objective != "density":
            raise ValueError(
                f"sample_gamma sets the density objective's sampling mixture; objective "
                f"{objective!r} draws from the target mixture itself: leave sample_gamma=None"
            )
        # None: the sampling mixture's weight is model_gamma's (whatever a schedule sets)
        self.sample_gamma = (
            None if sample_gamma is None else check_model_gamma(sample_gamma, "sample_gamma")
        )
        self.register_buffer("model_gamma", torch.tensor(model_gamma))
        self.convert_to_functional(gamma_model, "gamma_model", create_target_params=True)
        self._shared_statistics = None
        if objective == "td2_cfm":
            self._check_shared_normalization()
        # Not a submodule: its parameters must not appear in this loss's parameters().
        self.__dict__["actor_network"] = actor_network
        self.__dict__["_dists"] = {}  # the actor's reused distributions (no host sync)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @torch.no_grad()
    def fit_normalization(self, observation: torch.Tensor) -> None:
        """Fit the γ-model's normalisation to ``observation`` ``[N, D]``, in the model and in
        its target copy alike.

        Fitting the model alone (``loss.gamma_model.fit_normalization``) after the loss is
        built leaves the target on the old statistics: its samples would then be decoded with
        other statistics than the model's (``td2_cfm`` refuses to train on that). This sets
        both, in place (``SoftUpdate`` holds the target's tensors).

        Example:
            >>> from tensordict.nn import TensorDictModule
            >>> from torchrl_gamma import FlowGammaModel
            >>> actor = TensorDictModule(torch.nn.Linear(2, 1), ["observation"], ["action"])
            >>> loss = GammaModelLoss(FlowGammaModel(2, 1, num_layers=1, hidden_sizes=(8,)),
            ...                       actor_network=actor, model_gamma=0.5)
            >>> loss.fit_normalization(torch.randn(100, 2) * 3 + 1)
            >>> target = loss.target_gamma_model_params["param"]
            >>> bool((target["obs_loc"] == loss.gamma_model.param.obs_loc).all())
            True
        """
        self.gamma_model.fit_normalization(observation)
        online = self.gamma_model_params.get("param")
        self.target_gamma_model_params.get("param").data.update_(online.data)
        self._shared_statistics = self.gamma_model.param.statistics_version

    # ----------------------------------------------------------------- sampling
    @torch.no_grad()
    def next_action(self, next_observation: torch.Tensor) -> torch.Tensor:
        """a' ~ π(s'), sampled (RANDOM exploration) and without gradients."""
        td = TensorDict(
            {self.tensor_keys.observation: next_observation},
            batch_size=next_observation.shape[:-1],
            device=next_observation.device,
        )
        with (
            set_exploration_type(ExplorationType.RANDOM),
            reused_distribution(self.actor_network, self._dists),
        ):
            td = self.actor_network(td)
        return td.get(self.tensor_keys.action)

    @torch.no_grad()
    def target_samples(
        self,
        next_observation: torch.Tensor,
        next_action: torch.Tensor,
        weight: torch.Tensor,
        num_samples: int,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw ``[num_samples, N, D]`` from the mixture with bootstrap weight ``weight [N]``.

        Returns the samples and a bool mask of those drawn from the target γ-model.
        """
        single = next_observation + self.sigma * torch.randn(
            num_samples,
            *next_observation.shape,
            device=next_observation.device,
            dtype=next_observation.dtype,
        )
        with self._target_params():
            boot = self.gamma_model.sample(next_observation, next_action, num_samples=num_samples)
        return sample_bootstrapped(single, boot, weight)

    @torch.no_grad()
    def target_log_prob(
        self,
        x: torch.Tensor,
        next_observation: torch.Tensor,
        next_action: torch.Tensor,
        weight: torch.Tensor,
    ) -> torch.Tensor:
        """log μ_target(x) for ``x [S, N, D]`` (density models only)."""
        single = gaussian_log_prob(x, next_observation, self.sigma)
        with self._target_params():
            boot = self.gamma_model.log_prob(x, next_observation, next_action)
        return bootstrapped_log_prob(single, boot, weight)

    def _target_params(self):
        # ``.data``: swapping the TensorDictParams themselves in would turn the target
        # buffers into gradient-requiring Parameters once the context exits.
        return self.target_gamma_model_params.data.to_module(self.gamma_model)

    def _read(self, tensordict: TensorDictBase):
        keys = self.tensor_keys
        td = tensordict.reshape(-1)
        values = []
        for name in ("observation", "action", "next_observation", "terminated"):
            key = getattr(keys, name)
            value = td.get(key, None)
            if value is None:
                raise KeyError(
                    f"GammaModelLoss could not find the {name} key {key!r} in the input "
                    f"TensorDict (keys: {sorted(map(str, tensordict.keys(True, True)))}); set it "
                    f"with loss.set_keys({name}=...)"
                )
            values.append(value)
        obs, act, next_obs, terminated = values
        return obs, act, next_obs, terminated.reshape(td.shape[0])

    # ------------------------------------------------------------------ forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, act, next_obs, terminated = self._read(tensordict)
        next_act = self.next_action(next_obs)
        weight = bootstrap_weight(self.model_gamma, terminated)
        if self.objective == "density":
            return self._density_loss(obs, act, next_obs, next_act, weight, terminated)
        if self.objective in FLOW_MATCHING_OBJECTIVES:
            return self._flow_matching_loss(obs, act, next_obs, next_act, weight)
        x_pos, from_boot = self.target_samples(next_obs, next_act, weight, self.num_samples)
        out = {
            "model_gamma": self.model_gamma.detach().clone(),
            "bootstrap_fraction": from_boot.float().mean(),
        }
        if self.objective == "mle":
            log_prob = self.gamma_model.log_prob(x_pos, obs, act)
            out["loss_gamma_model"] = -log_prob.mean()
            out["log_prob_target_samples"] = log_prob.detach().mean()
        else:
            out.update(self._gan_losses(x_pos, obs, act))
        return TensorDict(out, batch_size=[])

    def _density_loss(self, obs, act, next_obs, next_act, weight, terminated):
        sample_gamma = self.model_gamma if self.sample_gamma is None else self.sample_gamma
        sample_weight = bootstrap_weight(sample_gamma, terminated)
        x, from_boot = self.target_samples(next_obs, next_act, sample_weight, self.num_samples)
        target = self.target_log_prob(x, next_obs, next_act, weight)
        log_prob = self.gamma_model.log_prob(x, obs, act)
        error = log_prob - target
        return TensorDict(
            {
                "loss_gamma_model": error.pow(2).mean(),
                "model_gamma": self.model_gamma.detach().clone(),
                "bootstrap_fraction": from_boot.float().mean(),
                "log_prob_target_samples": log_prob.detach().mean(),
                "log_prob_error": error.detach().abs().mean(),
            },
            batch_size=[],
        )

    @torch.no_grad()
    def flow_matching_pairs(self, obs, act, next_obs, next_act, t=None):
        """Regression points and targets of the flow-matching objectives (no gradient).

        Shapes: ``obs [N, D]`` etc.; ``t`` optional ``[*, 1]`` broadcastable to
        ``[num_samples, N, 1]`` (default ``U[0, 1]``). Returns a dict with ``t``,
        ``single = (u_t, target velocity)`` and ``bootstrap = (u_t, target velocity)``, each
        ``[num_samples, N, D]`` in the model's normalised space (see the class docstring).
        """
        model, param = self.gamma_model, self.gamma_model.param
        shape = (self.num_samples, *obs.shape)
        like = dict(device=obs.device, dtype=obs.dtype)
        t = torch.rand(*shape[:-1], 1, **like) if t is None else t.to(**like).expand(*shape[:-1], 1)
        u0 = torch.randn(shape, **like)
        x1 = next_obs + self.sigma * torch.randn(shape, **like)  # the single-step kernel
        single = linear_path(u0, param.encode(x1, obs), t)
        noise = torch.randn(shape, **like)
        if self.objective == "td2_cfm":
            if self.gamma_model.param.statistics_version != self._shared_statistics:
                self._check_shared_normalization()  # the statistics were set: compare once
            with self._target_params():
                u_bar = model.flow(noise, next_obs, next_act, t_end=t)
                v_bar = model.vector_field(u_bar, t, next_obs, next_act)
            c = param.encode(param.decode(torch.zeros_like(next_obs), next_obs), obs)
            bootstrap = (u_bar + t * c, v_bar + c)
        else:
            with self._target_params():
                x_bar = param.decode(model.flow(noise, next_obs, next_act), next_obs)
            start = noise if self.objective == "td_cfm_c" else torch.randn(shape, **like)
            bootstrap = linear_path(start, param.encode(x_bar, obs), t)
        return {"t": t, "single": single, "bootstrap": bootstrap}

    def _check_shared_normalization(self):
        """Compare the model's and the target's normalisation (host reads): at construction
        and when the statistics were set since, not on every update."""
        online = self.gamma_model_params.get("param")
        target = self.target_gamma_model_params.get("param")
        if not all(torch.equal(online[k], target[k]) for k in online.keys()):
            raise RuntimeError(
                "td2_cfm needs the γ-model and its target to share the normalisation, but they "
                "differ (fit_normalization after building the loss?); call "
                "loss.fit_normalization(observations), which sets both"
            )
        self._shared_statistics = self.gamma_model.param.statistics_version

    def _flow_matching_loss(self, obs, act, next_obs, next_act, weight):
        pairs = self.flow_matching_pairs(obs, act, next_obs, next_act)
        t, model = pairs["t"], self.gamma_model
        errors = []
        for u, v in (pairs["single"], pairs["bootstrap"]):
            errors.append((model.vector_field(u, t, obs, act) - v).pow(2).sum(-1))  # [S, N]
        single, boot = errors
        return TensorDict(
            {
                "loss_gamma_model": ((1 - weight) * single + weight * boot).mean(),
                "model_gamma": self.model_gamma.detach().clone(),
                "bootstrap_fraction": weight.mean(),
                "loss_single_step": single.detach().mean(),
                "loss_bootstrap": boot.detach().mean(),
            },
            batch_size=[],
        )

    def _gan_losses(self, x_pos, obs, act):
        model = self.gamma_model
        x_neg = model.sample(obs, act, num_samples=self.num_samples)  # reparameterised
        # Generator loss: the discriminator's parameters are used detached, so that this loss's
        # gradient reaches the generator only.
        frozen = TensorDict.from_module(model.discriminator).detach()
        with frozen.to_module(model.discriminator):
            d_neg_for_g = model.discriminate(x_neg, obs, act)
        d_pos = model.discriminate(x_pos, obs, act)
        d_neg = model.discriminate(x_neg.detach(), obs, act)
        if self.objective == "gan":
            loss_g = F.softplus(-d_neg_for_g).mean()  # non-saturating: -log D(x⁻)
            loss_d = F.softplus(-d_pos).mean() + F.softplus(d_neg).mean()
            real, fake = torch.sigmoid(d_pos), torch.sigmoid(d_neg)
        else:
            loss_g = 0.5 * (d_neg_for_g - 1).pow(2).mean()
            loss_d = 0.5 * (d_pos - 1).pow(2).mean() + 0.5 * d_neg.pow(2).mean()
            real, fake = d_pos, d_neg
        return {
            "loss_gamma_model": loss_g,
            "loss_discriminator": loss_d,
            "discriminator_real": real.detach().mean(),
            "discriminator_fake": fake.detach().mean(),
        }
