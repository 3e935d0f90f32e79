"""`GammaMVEEstimator`: γ-model value expansion as a TorchRL value estimator."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives.value import TD0Estimator

from torchrl_gamma._checks import check_discounts, check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import CONVENTIONS
from torchrl_gamma.functional.horizon_weights import check_horizon_weighting, resolve_combiner
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.value.expansion import GammaExpansionMixin, GammaMVEExpansion
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue, sac_alpha

__all__ = ["GammaMVEEstimator", "GammaMVEExpansion", "GammaMVETarget"]


def _keys_of(module, attr: str, name: str) -> list:
    keys = getattr(module, attr, None)
    if keys is None:
        raise ValueError(
            f"{name} must be a TensorDict module with `{attr}` (e.g. a TensorDictModule), got "
            f"{type(module).__name__}"
        )
    return list(keys)


def _check_td0_weight(value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise ValueError(f"td0_weight must be a number in [0, 1], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class GammaMVETarget:
    """A TD target and what it was made of.

    Attributes:
        value_target: ``[*B, 1]`` ``y = w y_TD(0) + (1 - w) (r + γ̃ (1 - terminated) V̂(s'))``.
        td0_weight: the w it used.
        expansion: the expansion of ``s'``; ``None`` when no expansion ran (``w = 1`` or
            ``H = 0``: the target is TD(0) itself).
    """

    value_target: torch.Tensor
    td0_weight: float
    expansion: GammaMVEExpansion | None


class GammaMVEEstimator(GammaExpansionMixin, TD0Estimator):
    r"""γ-MVE value targets (Janner et al. 2020, Theorem 2), drop-in for TorchRL losses.

    .. math::

        y_t = r_t + \tilde\gamma\,(1 - \text{terminated}_t)\,\hat V(s_{t+1}), \qquad
        \hat V = \sum_{h=0}^{H} w_h \hat V_h,

        \hat V_h = r_π(s') + \frac{\tilde\gamma}{1-\tilde\gamma}\sum_{n=1}^{h} α_n
        E_{μ_n}[r_π] + w_h^{\text{tail}} E_{μ_h}[V - r_π] \quad (\hat V_0 = V(s', a')),

    from M rollouts of H γ-model steps started at ``(s', a'_m)``, ``a'_m ~ π(s')``, with
    ``r_π = r - α_ent log π`` (SAC's entropy bonus when ``entropy_coef`` is non-zero), α_n and
    :math:`w_h^{\text{tail}}` the rollout and terminal weights (Theorem 1, Lemma 1). A
    *combiner* (``horizon_weighting``) gives the weights :math:`w_h`. ``horizon=0`` or
    ``td0_weight=1`` is exactly TorchRL's TD(0) target. The guide's "Gamma-MVE targets in
    SACLoss" section has the combiners, the reward conventions, diagnostics and keys.

    Shapes: a transition batch ``[*B]`` with ``observation [*B, D]``, ``("next", ...)``
    entries and ``reward``/``done``/``terminated`` ``[*B, 1]``; :meth:`value_estimate` returns
    ``[*B, 1]``.

    Args:
        gamma_model: any :class:`GammaModelModule` (only ``sample`` is used), held by
            reference (its parameters never join the loss's).
        actor_network: reads ``observation``, writes ``action`` (and ``sample_log_prob``
            when ``entropy_coef`` is non-zero).
        value_network: reads ``observation`` (and ``action``), writes the bootstrap V (and
            optionally ``value_ensemble`` ``[*B, K]`` for the variances).
        reward_network: reads ``observation`` (and ``action``), writes r.
        gamma: the value discount γ̃.
        model_gamma: the γ-model's discount γ <= γ̃.
        horizon: γ-model steps H >= 0.
        num_samples: rollouts M per next state.
        reward_convention: ``"departure"`` (TorchRL/Gymnasium data) or ``"arrival"``.
        entropy_coef: α_ent, a float or a zero-argument callable (SAC's current α).
        td0_weight: w in ``y = w y_TD(0) + (1 - w) y_γ-MVE`` (1: TD(0), 0: γ-MVE).
        horizon_weighting: ``"inverse_variance"`` (STEVE's weights), ``"last"`` (the paper's
            V̂_H), ``"mean"``, ``"shrinkage"``, fixed weights ``(w_0, …, w_H)`` or a combiner
            (:mod:`torchrl_gamma.functional.horizon_weights`).
        differentiable: keep gradients through the estimate.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import FlowGammaModel
        >>> lin = lambda i, o, ik, ok: TensorDictModule(torch.nn.Linear(i, o), ik, ok)
        >>> est = GammaMVEEstimator(
        ...     gamma_model=FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,)),
        ...     actor_network=lin(3, 1, ["observation"], ["action"]),
        ...     value_network=lin(3, 1, ["observation"], ["state_value"]),
        ...     reward_network=TensorDictModule(lambda o, a: -o.pow(2).sum(-1, keepdim=True),
        ...                                     ["observation", "action"], ["reward"]),
        ...     gamma=0.99, model_gamma=0.8, horizon=3)
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 1),
        ...     "next": {"observation": torch.randn(5, 3), "reward": torch.randn(5, 1),
        ...              "done": torch.zeros(5, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(5, 1, dtype=torch.bool)}}, [5])
        >>> est.value_estimate(td).shape
        torch.Size([5, 1])
        >>> out = est.target(td, horizon_weighting="mean")  # explicit, est itself unchanged
        >>> out.value_target.shape, out.expansion.weights[:, 0]
        (torch.Size([5, 1]), tensor([0.2500, 0.2500, 0.2500, 0.2500]))
    """

    @dataclass
    class _AcceptedKeys(TD0Estimator._AcceptedKeys):
        """Keys of TorchRL's value estimators plus the observation and action.

        Attributes:
            observation: state the γ-model, actor and value read. Defaults to ``"observation"``.
            action: action the actor writes. Defaults to ``"action"``.
            value_ensemble: optional ``[*B, K]`` per-member values the value network may
                write; read for the candidates' variances (STEVE's weights). Defaults to
                ``"state_value_ensemble"``.
        """

        # TorchRL's set_keys looks names up in this class's own __dict__, so the inherited
        # fields are re-declared (same defaults) for it to accept them.
        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = "state_value"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        steps_to_next_obs: NestedKey = "steps_to_next_obs"
        sample_log_prob: NestedKey | None = None
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        value_ensemble: NestedKey = "state_value_ensemble"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        *,
        gamma_model: GammaModelModule,
        actor_network: TensorDictModuleBase,
        value_network: TensorDictModuleBase | None,
        reward_network: TensorDictModuleBase,
        gamma: float = 0.99,
        model_gamma: float,
        horizon: int = 1,
        num_samples: int = 4,
        reward_convention: str = "departure",
        entropy_coef: float | Callable[[], torch.Tensor] = 0.0,
        td0_weight: float = 0.0,
        horizon_weighting: str | Sequence[float] | Callable = "inverse_variance",
        differentiable: bool = False,
        device: torch.device | None = None,
    ) -> None:
        model_gamma, gamma = check_discounts(model_gamma, gamma)
        if not isinstance(gamma_model, GammaModelModule):
            raise ValueError(
                f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
            )
        if reward_convention not in CONVENTIONS:
            raise ValueError(
                f"reward_convention must be one of {CONVENTIONS}, got {reward_convention!r}"
            )
        super().__init__(
            gamma=gamma, value_network=value_network, differentiable=differentiable, device=device
        )
        self.model_gamma = model_gamma
        self.horizon = check_nonneg_int(horizon, "horizon")
        self.num_samples = check_positive_int(num_samples, "num_samples")
        self.reward_convention = reward_convention
        self.entropy_coef = entropy_coef
        self.td0_weight = td0_weight
        self.horizon_weighting = horizon_weighting
        # fixed weights: H + 1 of them; any combiner: the rollouts M it declares it needs
        resolve_combiner(self.horizon_weighting, self.horizon, self.num_samples)
        self.__dict__["_dists"] = {}  # the actor's reused distributions (no host sync)
        # γ̃ as given (the buffer holds it rounded to its dtype), until the buffer changes
        self.__dict__["_gamma_seen"] = (self.gamma, self.gamma._version, gamma)
        self.__dict__["_records"] = None
        self.__dict__["gamma_model"] = gamma_model
        self.__dict__["actor_network"] = actor_network
        self.__dict__["reward_network"] = reward_network
        self._value_reads_own_params = False
        self._check_networks()

    @property
    def td0_weight(self) -> float:
        """Weight w of the TD(0) target in ``w y_TD(0) + (1 - w) y_γ-MVE`` (see Args)."""
        return self._td0_weight

    @td0_weight.setter
    def td0_weight(self, value: float) -> None:
        self.__dict__["_td0_weight"] = _check_td0_weight(value)

    @property
    def reads_next_value(self) -> bool:
        """Whether :meth:`value_estimate` reads the TD(0) bootstrap ``("next", value)`` (or
        ``next_value``) with the current settings: only for a TD(0) part, ``td0_weight > 0``
        or ``horizon = 0``. :class:`~torchrl_gamma.objectives.LazyTD0SACLoss` skips computing
        it otherwise.

        Example:
            >>> # est.td0_weight = 1.0  ->  est.reads_next_value is True (the warm-up)
            >>> # est.td0_weight = 0.0  ->  est.reads_next_value is False (pure γ-MVE, H >= 1)
        """
        return self.horizon == 0 or self.td0_weight > 0

    @property
    def horizon_weighting(self):
        """The combiner's name (an alias given as the name it stands for), the fixed weights
        as a tuple, or the callable (see Args); checked against the horizon when used."""
        return self._horizon_weighting

    @horizon_weighting.setter
    def horizon_weighting(self, value) -> None:
        self.__dict__["_horizon_weighting"] = check_horizon_weighting(value)

    def _check_networks(self) -> None:
        obs, act = self.tensor_keys.observation, self.tensor_keys.action
        checks = [
            ("actor_network", self.actor_network, {obs}),
            ("reward_network", self.reward_network, {obs, act}),
        ]
        if self.value_network is not None:
            checks.append(("value_network", self.value_network, {obs}))
        for name, net, allowed in checks:
            in_keys = _keys_of(net, "in_keys", name)
            _keys_of(net, "out_keys", name)
            extra = [k for k in in_keys if k not in allowed]
            if extra:
                raise ValueError(
                    f"{name} reads {extra}, but the estimator only provides "
                    f"{sorted(map(str, allowed))} to it; build it on those keys or call "
                    "set_keys(observation=..., action=...)"
                )
        if self.horizon > 0 and self.value_network is None:
            raise ValueError("horizon > 0 needs a value_network for the bootstrap V(s_H)")
        if self.value_network is not None and not list(self.value_network.out_keys):
            raise ValueError("value_network has no out_keys")

    def set_keys(self, **kwargs) -> None:
        super().set_keys(**kwargs)
        if "gamma_model" in self.__dict__ and ({"observation", "action"} & kwargs.keys()):
            self._check_networks()

    # ------------------------------------------------------------------ SAC
    @classmethod
    def from_sac_loss(
        cls,
        loss,
        *,
        gamma_model: GammaModelModule,
        reward_network: TensorDictModuleBase,
        model_gamma: float,
        horizon: int = 1,
        num_samples: int = 4,
        reward_convention: str = "departure",
        gamma: float | None = None,
        horizon_weighting: str | Sequence[float] | Callable = "inverse_variance",
    ) -> GammaMVEEstimator:
        """Build the estimator from a TorchRL ``SACLoss`` (version 1 or 2).

        The bootstrap value is SAC's own (:class:`~torchrl_gamma.value.sac.SACSoftValue`: target
        critics and current α for v2, the target value network for v1), the policy is the
        loss's actor, and r_π carries the entropy bonus ``-α log π`` with SAC's current α.
        Then ``loss.make_value_estimator(est)`` makes ``loss(td)`` train the critics on γ-MVE
        targets; ``gamma`` defaults to the discount of the loss's current value estimator
        (e.g. set by ``loss.make_value_estimator(ValueEstimators.TD0, gamma=...)``), else 0.99.

        Example:
            >>> # est = GammaMVEEstimator.from_sac_loss(loss, gamma_model=model,
            >>> #     reward_network=reward, model_gamma=0.8, horizon=1)
            >>> # loss.make_value_estimator(est)
        """
        if gamma is None:  # the loss's current estimator's discount, else TorchRL's default
            current = getattr(loss, "_value_estimator", None)
            gamma = float(current.gamma) if hasattr(current, "gamma") else 0.99
        keys = loss.tensor_keys
        obs_keys = list(loss.actor_network.in_keys)
        if len(obs_keys) != 1:
            raise ValueError(
                f"from_sac_loss needs an actor reading a single observation key, got {obs_keys}"
            )
        log_prob_key = "action_log_prob"
        est = cls(
            gamma_model=gamma_model,
            actor_network=SACPolicy(loss, log_prob_key=log_prob_key),
            value_network=SACSoftValue(loss, log_prob_key=log_prob_key),
            reward_network=reward_network,
            gamma=gamma,
            model_gamma=model_gamma,
            horizon=horizon,
            num_samples=num_samples,
            reward_convention=reward_convention,
            entropy_coef=lambda: sac_alpha(loss),
            horizon_weighting=horizon_weighting,
        )
        est._value_reads_own_params = True
        est.set_keys(
            observation=obs_keys[0],
            action=keys.action,
            value=keys.value,
            reward=keys.reward,
            done=keys.done,
            terminated=keys.terminated,
            sample_log_prob=log_prob_key,
        )
        return est

    # ------------------------------------------------------------- estimates
    # Opaque to an enclosing torch.compile (e.g. a compiled SACLoss.forward): its TensorDict
    # plumbing would fragment that graph, and its TD(0) weight (1 in the warm-up, then ramped
    # down) would recompile it. Not recursive: the γ-model's own compiled kernels still run
    # compiled.
    @torch.compiler.disable(recursive=False)
    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """``r_t + γ̃ (1 - terminated_t) V̂(s_{t+1})``, shape ``[*B, 1]``: the ``value_target``
        of :meth:`target` with the estimator's own settings (what a TorchRL loss calls)."""
        result = self.target(
            tensordict, target_params=target_params, next_value=next_value, **kwargs
        )
        if self._records is not None:
            self._records.append(result)
        return result.value_target

    @contextmanager
    def recording(self) -> Iterator[list[GammaMVETarget]]:
        """Collect the :class:`GammaMVETarget` of every :meth:`value_estimate` call made in the
        block, in order: how the caller of a loss (which calls ``value_estimate`` itself) sees
        the candidates and weights of the targets it trained on. Nothing is kept afterwards.

        Example:
            >>> # with est.recording() as targets:
            >>> #     out = loss(batch)
            >>> # weights = targets[-1].expansion.weights  # None expansion: a TD(0) target
        """
        previous, records = self._records, []
        self.__dict__["_records"] = records
        try:
            yield records
        finally:
            self.__dict__["_records"] = previous

    def target(
        self,
        tensordict: TensorDictBase,
        *,
        horizon: int | None = None,
        num_samples: int | None = None,
        td0_weight: float | None = None,
        horizon_weighting=None,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> GammaMVETarget:
        """The TD target of a transition batch and the expansion it used; pure: the settings
        given here (each defaulting to the estimator's own) apply to this call only.

        With ``horizon=0`` or ``td0_weight=1`` this is TorchRL's TD(0) estimate exactly
        (``next_value``, then ``("next", value)`` in ``tensordict``, then ``value_network``)
        and ``expansion`` is ``None``. Otherwise the next value is the γ-MVE expansion
        (:meth:`expand`); ``next_value`` enters only the TD(0) part of a ``td0_weight`` mixture.
        """
        if self._value_reads_own_params:
            target_params = None  # e.g. SACSoftValue: it reads the loss's target params itself
        h = self.horizon if horizon is None else check_nonneg_int(horizon, "horizon")
        w = self.td0_weight if td0_weight is None else _check_td0_weight(td0_weight)

        def td0():
            value = next_value
            if value is None:
                value = tensordict.get(("next", self.tensor_keys.value), None)
            return super(GammaMVEEstimator, self).value_estimate(
                tensordict, target_params=target_params, next_value=value, **kwargs
            )

        if h == 0 or w == 1:
            return GammaMVETarget(td0(), w, None)
        next_key = ("next", self.tensor_keys.observation)
        next_obs = tensordict.get(next_key, None)
        if next_obs is None:
            raise KeyError(
                f"GammaMVEEstimator expands the next state {next_key!r}, which the input does "
                f"not have (its keys: {sorted(map(str, tensordict.keys(True, True)))}); add it "
                "or set_keys(observation=...) to the key it has under 'next'"
            )
        with torch.set_grad_enabled(self.differentiable):
            expansion = self.expand(
                next_obs,
                horizon=h,
                num_samples=num_samples,
                horizon_weighting=horizon_weighting,
                target_params=target_params,
            )
        y = super().value_estimate(tensordict, next_value=expansion.value.unsqueeze(-1), **kwargs)
        return GammaMVETarget(y if w == 0 else w * td0() + (1 - w) * y, w, expansion)
