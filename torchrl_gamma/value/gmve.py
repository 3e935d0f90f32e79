"""`GammaMVEEstimator`: γ-model value expansion as a TorchRL value estimator."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.value import TD0Estimator

from torchrl_gamma._checks import check_discounts, check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import CONVENTIONS, gamma_mve_value
from torchrl_gamma.functional.horizon_weights import (
    SAMPLED_WEIGHTINGS,
    check_horizon_weighting,
    combine_horizons,
    inverse_variance_weights,
    shrinkage_weight,
)
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.modules.rollout import gamma_rollout
from torchrl_gamma.value.sac import SACPolicy, SACSoftValue, sac_alpha

__all__ = ["GammaMVEEstimator"]


def _keys_of(module, attr: str, name: str) -> list:
    keys = getattr(module, attr, None)
    if keys is None:
        raise ValueError(
            f"{name} must be a TensorDict module with `{attr}` (e.g. a TensorDictModule), got "
            f"{type(module).__name__}"
        )
    return list(keys)


class GammaMVEEstimator(TD0Estimator):
    r"""γ-MVE value targets (Janner et al. 2020, Theorem 2), drop-in for TorchRL losses.

    For a transition batch it returns the TD target with the next state's value replaced by
    the γ-model value expansion:

    .. math::

        y_t = r_t + \tilde\gamma\,(1 - \text{terminated}_t)\,\hat V(s_{t+1}),

    where :math:`\hat V` comes from M rollouts of H γ-model steps started at
    ``(s_{t+1}, a'), a' ~ π(s_{t+1})`` and :func:`~torchrl_gamma.functional.gamma_mve_value`
    (departure: :math:`\hat V = r_π(s') + \frac{\tilde\gamma}{1-\tilde\gamma}\sum_n α_n E_{μ_n}[r_π]
    + w_H E_{μ_H}[V - r_π]`; arrival: the appendix's formula). ``r_π = r - α_ent log π``
    carries the entropy bonus when ``entropy_coef`` is non-zero (SAC).

    * ``horizon=0``: exactly TorchRL's TD(0) target (``V̂ = V``; the next value is read from
      ``("next", value)`` when present — SACLoss puts its own there — else computed by
      ``value_network``).
    * ``model_gamma=0`` with a single-step model: the H-step MVE target (Remark 2).

    It subclasses TorchRL's ``TD0Estimator`` (hence ``ValueEstimatorBase``): keys via
    ``self.tensor_keys`` / ``set_keys`` (``observation`` and ``action`` added to the usual
    ``reward``, ``done``, ``terminated``, ``value``, ``sample_log_prob``), ``steps_to_next_obs``
    honoured, no gradients unless ``differentiable=True``, sampling under RANDOM exploration.
    The γ-model, actor, value and reward networks are held by reference, never registered as
    submodules, so their parameters cannot leak into the optimiser of a loss it is attached to.

    Args:
        gamma_model: any :class:`GammaModelModule`; only ``sample`` is used.
        actor_network: TorchRL actor reading ``observation``, writing ``action`` (and
            ``sample_log_prob`` when ``entropy_coef`` is non-zero).
        value_network: reads ``observation``, writes its first out key (the bootstrap V).
        reward_network: reads ``observation`` (and ``action``), writes its first out key.
        gamma: value discount γ̃.
        model_gamma: the γ-model's discount γ <= γ̃.
        horizon: γ-model steps H >= 0.
        num_samples: rollouts per next state M >= 1 (each with its own a' ~ π(s')).
        reward_convention: ``"departure"`` (TorchRL/Gymnasium data) or ``"arrival"``.
        entropy_coef: α of the entropy bonus ``-α log π``: a float or a zero-argument callable
            returning the current value (SAC's α changes during training).
        td0_weight: w ∈ [0, 1], a convex mixture of the two targets,
            ``y = w y_TD(0) + (1 - w) y_γ-MVE`` (settable at any time: ramp it down for a
            smooth switch-on, as the recipe's ``gmve.switch_on_updates`` does). ``0`` (the
            default) computes exactly the γ-MVE target (no TD(0) work), ``1`` exactly TD(0).
        horizon_weighting: how the next value is formed from the rollout:

            * ``"none"`` (default): the H-step γ-MVE value :math:`\hat V_H` above (today's
              estimator, computed exactly as before);
            * ``"mean"``: the mean of the candidates :math:`\hat V_0, …, \hat V_H`, where
              :math:`\hat V_h` stops the expansion after h steps (:math:`\hat V_0 = V(s')`,
              the TD(0) candidate) — MVE's average over horizons (Feinberg et al. 2018);
            * ``"inverse_variance"``: :math:`\sum_h w_h \hat V_h`, per transition, with
              :math:`w_h \propto 1/\sigma_h^2` (STEVE, Buckman et al. 2018) and
              :math:`\sigma_h^2` the variance of :math:`\hat V_h` over the M rollouts and,
              when the value network writes ``value_ensemble`` ``[*B, K]`` (SAC's target
              critics through :meth:`from_sac_loss`), the K ensemble members. A candidate of
              zero variance takes all the weight. Needs ``num_samples >= 2``;
            * ``"shrinkage"``: :math:`\hat V_0 + \beta (\hat V_H - \hat V_0)`, per
              transition, the expansion's correction to TD(0) kept in proportion to how far
              it stands out of its own Monte-Carlo noise:
              :math:`\beta = \max(0, 1 - (s_d^2/M) / \bar d^{\,2})` over the M paired
              rollout differences :math:`d_m = \hat V_H^{(m)} - \hat V_0^{(m)}`
              (:func:`~torchrl_gamma.functional.shrinkage_weight`). A correction that is all
              noise gives TD(0) (averaged over the M next actions); one without noise gives
              :math:`\hat V_H`. Needs ``num_samples >= 2``;
            * fixed weights ``(w_0, …, w_H)`` (non-negative, summing to 1):
              :math:`\sum_h w_h \hat V_h` — e.g. ``(1, 0)``: TD(0) with V(s') averaged over
              the M rollouts' next actions (the control for what the γ-model adds);
              ``(0.5, 0.5)`` at H = 1 equals ``"mean"``.

            In both, each candidate's value is the mean over the M rollouts of the value
            network's own output (SAC: the min over critics); the mean weights of the last
            call are in :attr:`last_horizon_weights`.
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
        ...     gamma=0.99, model_gamma=0.8, horizon=3, num_samples=4)
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 1),
        ...     "next": {"observation": torch.randn(5, 3), "reward": torch.randn(5, 1),
        ...              "done": torch.zeros(5, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(5, 1, dtype=torch.bool)}}, [5])
        >>> est.value_estimate(td).shape
        torch.Size([5, 1])
    """

    @dataclass
    class _AcceptedKeys(TD0Estimator._AcceptedKeys):
        """Keys of TorchRL's value estimators plus the observation and action.

        Attributes:
            observation: state the γ-model, actor and value read. Defaults to ``"observation"``.
            action: action the actor writes. Defaults to ``"action"``.
            value_ensemble: optional ``[*B, K]`` per-member values the value network may
                write; read by ``horizon_weighting="inverse_variance"`` only. Defaults to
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
        num_samples: int = 1,
        reward_convention: str = "departure",
        entropy_coef: float | Callable[[], torch.Tensor] = 0.0,
        td0_weight: float = 0.0,
        horizon_weighting: str | Sequence[float] = "none",
        differentiable: bool = False,
        device: torch.device | None = None,
    ) -> None:
        model_gamma, gamma = self._check_gammas(model_gamma, gamma)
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
        self.horizon_weighting = check_horizon_weighting(horizon_weighting, self.horizon)
        self._check_samples_for_weighting()
        self.last_horizon_weights: torch.Tensor | None = None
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
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
            raise ValueError(f"td0_weight must be a number in [0, 1], got {value!r}")
        self.__dict__["_td0_weight"] = float(value)

    def _check_samples_for_weighting(self) -> None:
        if self.horizon_weighting in SAMPLED_WEIGHTINGS and self.num_samples < 2:
            raise ValueError(
                f"horizon_weighting={self.horizon_weighting!r} estimates variances from the M "
                f"rollouts, so it needs num_samples >= 2, got {self.num_samples}"
            )

    @staticmethod
    def _check_gammas(model_gamma, gamma):
        try:
            return check_discounts(model_gamma, gamma)
        except ValueError as err:  # rename for this API: γ̃ is TorchRL's `gamma` here
            raise ValueError(str(err).replace("value_gamma", "gamma")) from None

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
        horizon: int,
        num_samples: int = 1,
        reward_convention: str = "departure",
        gamma: float | None = None,
        horizon_weighting: str | Sequence[float] = "none",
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
    # plumbing would fragment that graph, and its horizon switch (TD(0) warm-up -> γ-MVE)
    # would recompile it. Not recursive: the γ-model's own compiled kernels still run compiled.
    @torch.compiler.disable(recursive=False)
    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """``r_t + γ̃ (1 - terminated_t) V̂(s_{t+1})``, shape ``[*B, 1]``.

        With ``horizon=0`` (or ``td0_weight=1``) this is TorchRL's TD(0) estimate exactly
        (``next_value``, then ``("next", value)`` in ``tensordict``, then ``value_network``).
        With ``horizon>0`` the next value is the γ-MVE expansion; ``next_value`` enters only
        the TD(0) part of a ``td0_weight`` mixture.
        """
        if self._value_reads_own_params:
            target_params = None  # e.g. SACSoftValue: it reads the loss's target params itself
        w = self.td0_weight

        def td0():
            value = next_value
            if value is None:
                value = tensordict.get(("next", self.tensor_keys.value), None)
            return super(GammaMVEEstimator, self).value_estimate(
                tensordict, target_params=target_params, next_value=value, **kwargs
            )

        if self.horizon == 0 or w == 1:
            return td0()
        next_obs = tensordict.get(("next", self.tensor_keys.observation))
        with torch.set_grad_enabled(self.differentiable):
            expanded = self.expanded_value(next_obs, target_params=target_params)
        target = super().value_estimate(tensordict, next_value=expanded.unsqueeze(-1), **kwargs)
        return target if w == 0 else w * td0() + (1 - w) * target

    def _entropy_coef(self):
        return self.entropy_coef() if callable(self.entropy_coef) else self.entropy_coef

    def _bonus(self, td: TensorDictBase, coef) -> torch.Tensor | None:
        if isinstance(coef, float | int) and coef == 0:
            return None
        log_prob = td.get(self.tensor_keys.sample_log_prob, None)
        if log_prob is None:
            raise ValueError(
                f"entropy_coef is non-zero but the actor did not write "
                f"{self.tensor_keys.sample_log_prob!r} (log π(a|s)); make it return its log-prob "
                "or set_keys(sample_log_prob=...)"
            )
        return -coef * log_prob

    def _call(self, net, td: TensorDictBase) -> torch.Tensor:
        return self._first_out(net, net(td), td)

    @staticmethod
    def _first_out(net, out: TensorDictBase, td: TensorDictBase) -> torch.Tensor:
        """``net``'s first output in ``out``, ``[*T]`` (a trailing singleton dim dropped)."""
        value = out.get(net.out_keys[0])
        return value.squeeze(-1) if value.shape[-1:] == (1,) and value.ndim > td.ndim else value

    def _sample_rollout(self, observation: torch.Tensor):
        """M rollouts of H steps from ``observation [*B, D]``: the start td ``[M, *B]`` (a' ~ π)
        and the rollout ``[M, *B, H]`` (under RANDOM exploration, as every call here)."""
        keys = self.tensor_keys
        start = observation.expand(self.num_samples, *observation.shape)  # one a' per rollout
        td0 = self.actor_network(TensorDict({keys.observation: start}, batch_size=start.shape[:-1]))
        rollout = gamma_rollout(
            self.gamma_model,
            self.actor_network,
            start,
            td0.get(keys.action),
            self.horizon,
            num_samples=1,
            observation_key=keys.observation,
            action_key=keys.action,
            exploration_type=None,
        )[0]  # [M, *B, H]
        return td0, rollout

    def _values(self, td: TensorDictBase, target_params, ensemble: bool = False):
        """The value network on ``td``: ``[*T]``, and with ``ensemble`` its members
        ``[K, *T]`` (``None`` when it writes no ``value_ensemble``)."""
        with (
            target_params.to_module(self.value_network, preserve_module_state=False)
            if target_params is not None
            else nullcontext()
        ):
            out = self.value_network(td)
        value = self._first_out(self.value_network, out, td)
        if not ensemble:
            return value
        members = out.get(self.tensor_keys.value_ensemble, None)
        return value, None if members is None else members.movedim(-1, 0)

    def expanded_value(
        self, observation: torch.Tensor, target_params: TensorDictBase | None = None
    ) -> torch.Tensor:
        r"""V̂(s) for ``observation [*B, D]`` -> ``[*B]`` (Theorem 2, see the class docstring).

        ``target_params``, if given, are loaded into ``value_network`` for the bootstrap V.
        """
        if self.horizon_weighting != "none":
            return self.horizon_candidates(observation, target_params)[2]
        batch = observation.shape[:-1]
        m = self.num_samples
        coef = self._entropy_coef()
        with set_exploration_type(ExplorationType.RANDOM):
            td0, rollout = self._sample_rollout(observation)
            rewards = self._call(self.reward_network, rollout.copy())  # [M, *B, H]
            last = rollout[..., -1].copy()  # s_H with a_H: a value module may reuse the action
            v_last = self._values(last, target_params)  # [M, *B]
            first_reward = None
            if self.reward_convention == "departure":
                first_reward = self._call(self.reward_network, td0.copy()).mean(0)
        bonus = self._bonus(rollout, coef)
        first_bonus = self._bonus(td0, coef)
        if bonus is not None:
            bonus = bonus.reshape(rewards.shape).mean(0)
            first_bonus = first_bonus.reshape(m, *batch).mean(0)
        return gamma_mve_value(
            rewards.mean(0),
            v_last.mean(0),
            model_gamma=self.model_gamma,
            value_gamma=float(self.gamma),
            convention=self.reward_convention,
            first_reward=first_reward,
            step_bonus=bonus,
            first_bonus=first_bonus,
        )

    def horizon_candidates(
        self, observation: torch.Tensor, target_params: TensorDictBase | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        r"""The candidates :math:`\hat V_0, …, \hat V_H` of ``observation [*B, D]``, their
        variances and their combination by ``horizon_weighting``.

        :math:`\hat V_h` is the γ-MVE value of the first h rollout steps with the bootstrap
        :math:`V(s_h)` (:math:`\hat V_0 = V(s', a')`), averaged over the M rollouts; its
        variance is taken over the M rollouts × K value-ensemble members (K = 1 without
        ``value_ensemble``), unbiased, as STEVE does.

        Returns:
            ``(candidates [H + 1, *B], variances [H + 1, *B], combined [*B])``; with
            ``horizon_weighting="none"`` the combination is :math:`\hat V_H`.
        """
        self._check_samples_for_weighting()
        batch = observation.shape[:-1]
        m, horizon = self.num_samples, self.horizon
        coef = self._entropy_coef()
        with set_exploration_type(ExplorationType.RANDOM):
            td0, rollout = self._sample_rollout(observation)
            rewards = self._call(self.reward_network, rollout.copy())  # [M, *B, H]
            # V at s' (with a') and at every rollout step s_n (with a_n): [M, *B, H + 1]
            steps = torch.cat([td0.unsqueeze(-1), rollout.select(*td0.keys(True, True))], -1)
            value, members = self._values(steps.copy(), target_params, ensemble=True)
            first_reward = None
            if self.reward_convention == "departure":
                first_reward = self._call(self.reward_network, td0.copy())  # [M, *B]
        bonus = self._bonus(rollout, coef)
        first_bonus = self._bonus(td0, coef)
        if bonus is not None:
            bonus = bonus.reshape(rewards.shape)
            first_bonus = first_bonus.reshape(m, *batch)
        # row 0: the value network's own value; rows 1..K: its ensemble members
        values = value.unsqueeze(0) if members is None else torch.cat([value[None], members])
        k = values.shape[0]
        cands = []
        for h in range(horizon + 1):
            cands.append(
                gamma_mve_value(
                    rewards[..., :h].expand(k, *rewards.shape[:-1], h),
                    values[..., h],
                    model_gamma=self.model_gamma,
                    value_gamma=float(self.gamma),
                    convention=self.reward_convention,
                    first_reward=first_reward,
                    step_bonus=None if bonus is None else bonus[..., :h],
                    first_bonus=first_bonus,
                )
            )  # [K', M, *B]
        per_sample = torch.stack(cands)  # [H + 1, K', M, *B]
        candidates = per_sample[:, 0].mean(1)
        spread = per_sample[:, 0] if members is None else per_sample[:, 1:].flatten(1, 2)
        variances = spread.var(1) if spread.shape[1] > 1 else torch.zeros_like(candidates)
        if self.horizon_weighting == "inverse_variance":  # the weights once, per transition
            per_transition = inverse_variance_weights(variances, 0)
            combined = (per_transition * candidates).sum(0)  # = combine_horizons(...)
            weights = per_transition.flatten(1).mean(1)
        elif self.horizon_weighting == "shrinkage":  # V̂_0 + β (V̂_H - V̂_0), per transition
            beta = shrinkage_weight(per_sample[-1, 0] - per_sample[0, 0], dim=0)  # [*B]
            combined = (1 - beta) * candidates[0] + beta * candidates[-1]  # β ∈ {0, 1}: exact
            weights = torch.zeros(horizon + 1, dtype=candidates.dtype, device=candidates.device)
            weights[0], weights[-1] = 1 - beta.mean(), beta.mean()
        elif self.horizon_weighting == "mean":
            combined = candidates.mean(0)
            weights = torch.full((horizon + 1,), 1 / (horizon + 1), dtype=candidates.dtype)
        elif isinstance(self.horizon_weighting, tuple):  # re-checked: horizon may have changed
            combined = combine_horizons(candidates, self.horizon_weighting)
            weights = candidates.new_tensor(self.horizon_weighting)
        else:
            combined = candidates[-1]
            weights = torch.zeros(horizon + 1, dtype=candidates.dtype, device=candidates.device)
            weights[-1] = 1
        self.last_horizon_weights = weights.detach()
        return candidates, variances, combined
