"""The γ-MVE expansion: one rollout, its candidates (shared by `GammaMVEEstimator` and
`GammaModelValue`), a combiner."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import gamma_mve_value
from torchrl_gamma.functional.horizon_weights import (
    check_horizon_weighting,
    horizons_read,
    resolve_combiner,
)
from torchrl_gamma.modules.actor_dist import reused_distribution
from torchrl_gamma.modules.rollout import gamma_rollout

__all__ = ["GammaExpansionMixin", "GammaMVEExpansion", "expansion_candidates"]


@dataclass(frozen=True)
class GammaMVEExpansion:
    """One γ-MVE expansion of a batch of states: its value and how it was formed.

    Attributes:
        value: ``[*B]`` V̂(s), the candidates combined by the horizon weighting.
        weights: ``[H + 1, *B]`` the weight on each candidate V̂_0..V̂_H (detached; 0 on a
            candidate the weighting does not read).
        horizons: the candidates computed, ``range(H + 1)``, or ``range(H, H + 1)`` for the
            plain ``"last"`` weighting, which reads V̂_H only.
        candidates: ``[len(horizons), *B]`` V̂_h, the mean over the M rollouts.
        variances: ``[len(horizons), *B]`` their variances over the M rollouts × K
            value-ensemble members (K = 1 without ``value_ensemble``), unbiased, as STEVE.
    """

    value: torch.Tensor
    weights: torch.Tensor
    horizons: range
    candidates: torch.Tensor
    variances: torch.Tensor


def expansion_candidates(
    start: TensorDictBase,
    rollout: TensorDictBase | None,
    *,
    reward,
    value,
    model_gamma: float,
    gamma: float,
    convention: str,
    first: int,
    bonus=None,
) -> torch.Tensor:
    r"""The γ-MVE values of every rollout's first h steps, h = ``first``..H (Theorem 2).

    For rollout m and horizon h, :func:`~torchrl_gamma.functional.gamma_mve_value` of the
    rewards at its steps 1..h with the bootstrap V at its step h (h = 0: V at the start):

    .. math:: \hat V_h^{(m)} = c_0 + \frac{\tilde\gamma}{1-\tilde\gamma}\sum_{n=1}^h \alpha_n
              c(s^n) + w_h \big(V(s^h) - c(s^h)\big) \quad\text{(departure)}

    Args:
        start: ``[M, *B]`` (or ``[*B]``, broadcast) the start s^0 with its action a^0.
        rollout: ``[M, *B, H]`` the steps s^1..s^H with a^n (``None`` for H = 0).
        reward: ``td [*T] -> [*T, *C]``: the reward of each state and action, C its columns
            (``()`` for one reward, ``(K,)`` for K).
        value: ``td [*T] -> (V [*T, *C], members [K', *T, *C] or None)``, the bootstrap, or
            ``None``: no bootstrap, the weight w_h beyond step h carried by step h itself
            (V = r / (1 - γ̃) there: the law of
            :func:`~torchrl_gamma.functional.composition_weights`; exact at γ̃ = γ, where
            w_h = 0). ``None`` needs h >= 1 and no bonus.
        model_gamma, gamma: γ and γ̃.
        convention: ``"departure"`` or ``"arrival"``.
        first: the first horizon computed (``H`` for the last candidate alone).
        bonus: ``td [*T] -> [*T]`` a per-state bonus added to the rewards (SAC's entropy
            bonus ``-α log π``), or ``None``.

    Returns:
        ``[H + 1 - first, 1 + K', M, *B, *C]``: row 0 of the second dim is V's own value,
        rows 1.. its members'.

    Example:
        >>> zeros = lambda *shape: torch.zeros(*shape, 1)
        >>> start = TensorDict(observation=zeros(3, 2), action=zeros(3, 2), batch_size=[3, 2])
        >>> rollout = TensorDict(observation=zeros(3, 2, 1), action=zeros(3, 2, 1),
        ...                      batch_size=[3, 2, 1])  # M = 3, B = 2, H = 1
        >>> out = expansion_candidates(
        ...     start, rollout, reward=lambda td: torch.ones(td.batch_size),  # r = 1 everywhere
        ...     value=lambda td: (torch.full(td.batch_size, 10.0), None),  # V = 1 / (1 - 0.9)
        ...     model_gamma=0.5, gamma=0.9, convention="departure", first=0)
        >>> out.shape, out[:, 0, 0, 0]  # V̂_0 and V̂_1 = 1 + 9 (0.2 · 1) + 0.8 (10 - 1) = 10
        (torch.Size([2, 1, 3, 2]), tensor([10., 10.]))
    """
    horizon = 0 if rollout is None else rollout.batch_size[-1]
    # the M and B dims: the step dim of the outputs comes after them
    lead = start.batch_dims if rollout is None else rollout.batch_dims - 1
    if rollout is None:  # H = 0: V̂_0 alone
        rewards, steps = None, start.unsqueeze(-1)
    else:
        rewards = reward(rollout.copy())  # [M, *B, H, *C]
        steps = rollout[..., max(first - 1, 0) :].select(*start.keys(True, True))
        if first == 0:  # V at s' (with a') too
            steps = torch.cat([start.unsqueeze(-1), steps], -1)
    if value is None:
        if first < 1 or bonus is not None:
            raise ValueError("without a value network every candidate needs h >= 1 and no bonus")
        values = None
    else:  # V at the steps first..H (with their actions): [1 + K', M, *B, *C, H + 1 - first]
        v, members = value(steps.copy())
        v = v.unsqueeze(0) if members is None else torch.cat([v[None], members])
        values = v.movedim(lead + 1, -1)
    first_reward = reward(start.copy()) if convention == "departure" else None
    step_bonus = first_bonus = None
    if bonus is not None:
        first_bonus = bonus(start)
        if rollout is not None:
            step_bonus = bonus(rollout)
            if step_bonus is not None:
                step_bonus = step_bonus.reshape(rollout.batch_size)
                first_bonus = first_bonus.reshape(start.batch_size)
    if rewards is None:  # H = 0 (a value is then needed): no step rewards
        rewards = values.new_zeros(*values.shape[1:-1], 0)
    else:
        rewards = rewards.movedim(lead, -1)  # [M, *B, *C, H]
    columns = rewards.ndim - lead - 1
    if step_bonus is not None and columns:  # a per-state bonus, broadcast over the columns
        step_bonus = step_bonus.reshape(*step_bonus.shape[:-1], *[1] * columns, horizon)
    k = 1 if values is None else values.shape[0]
    return torch.stack(
        [
            gamma_mve_value(
                rewards[..., :h].expand(k, *rewards.shape[:-1], h),
                # no bootstrap: step h's own reward carries the weight beyond it
                rewards[..., h - 1].expand(k, *rewards.shape[:-1]) / (1 - gamma)
                if values is None
                else values[..., i],
                model_gamma=model_gamma,
                gamma=gamma,
                convention=convention,
                first_reward=first_reward,
                step_bonus=None if step_bonus is None else step_bonus[..., :h],
                first_bonus=first_bonus,
            )  # [1 + K', M, *B, *C]
            for i, h in enumerate(range(first, horizon + 1))
        ]
    )


class GammaExpansionMixin:
    """The expansion half of :class:`~torchrl_gamma.value.GammaMVEEstimator`.

    It reads, from the class it is mixed into: ``gamma_model``, ``actor_network``,
    ``value_network``, ``reward_network``, ``model_gamma``, ``horizon``, ``num_samples``,
    ``horizon_weighting``, ``reward_convention``, ``entropy_coef``, ``tensor_keys``
    (``observation``, ``action``, ``sample_log_prob``, ``value_ensemble``), ``gamma`` (γ̃, a
    buffer) and ``_dists`` (a dict for the actor's reused distributions).
    """

    @property
    def _gamma(self) -> float:
        """γ̃ as a Python float, read from the ``gamma`` buffer once per change of it (its
        identity and version are host-side), not on every update."""
        buffer = self.gamma
        if not isinstance(buffer, torch.Tensor):
            return float(buffer)
        seen = self.__dict__.get("_gamma_seen")  # (the buffer, its version, its value)
        if seen is None or seen[0] is not buffer or seen[1] != buffer._version:
            value = float(buffer)
            if abs(value - self.model_gamma) < 1e-6:  # γ̃ = γ, up to the buffer's rounding
                value = max(value, self.model_gamma)
            seen = (buffer, buffer._version, value)
            self.__dict__["_gamma_seen"] = seen
        return seen[2]

    def expand(
        self,
        observation: torch.Tensor,
        *,
        horizon: int | None = None,
        num_samples: int | None = None,
        horizon_weighting=None,
        target_params: TensorDictBase | None = None,
        all_horizons: bool = False,
    ) -> GammaMVEExpansion:
        r"""V̂(s) of ``observation [*B, D]`` and its candidates (Theorem 2, see the class
        docstring): :meth:`candidate_samples`, then the combiner of ``horizon_weighting``.

        The settings given here (each defaulting to the estimator's own) apply to this call
        only. Only the candidates the combiner reads are computed (``"last"``: V̂_H alone);
        ``all_horizons=True`` computes V̂_0..V̂_H whatever it reads. ``target_params``, if
        given, are loaded into ``value_network`` for the bootstrap V.
        """
        h = self.horizon if horizon is None else check_nonneg_int(horizon, "horizon")
        m = (
            self.num_samples
            if num_samples is None
            else check_positive_int(num_samples, "num_samples")
        )
        weighting = self.horizon_weighting
        if horizon_weighting is not None:
            weighting = check_horizon_weighting(horizon_weighting)
        # fixed weights re-checked against H, any combiner against M: both may have changed
        combiner = resolve_combiner(weighting, h, m)
        horizons = range(h + 1) if all_horizons else horizons_read(combiner, h)
        samples, variances = self.candidate_samples(
            observation, h, m, first=horizons.start, target_params=target_params
        )
        value, weights = combiner(samples, variances)
        batch = observation.shape[:-1]
        if value.shape != batch or weights.shape != variances.shape:
            raise ValueError(
                f"a horizon combiner must return (value {tuple(batch)}, weights "
                f"{tuple(variances.shape)}), got ({tuple(value.shape)}, {tuple(weights.shape)})"
            )
        full = weights.detach()
        if horizons.start > 0:  # the weight of a candidate not read is 0
            full = torch.cat([full.new_zeros(horizons.start, *batch), full])
        return GammaMVEExpansion(value, full, horizons, samples.mean(1), variances)

    def candidate_samples(
        self,
        observation: torch.Tensor,
        horizon: int,
        num_samples: int,
        first: int = 0,
        target_params: TensorDictBase | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        r"""The one rollout: per-rollout candidates :math:`\hat V_h^{(m)}`, h = ``first``..H,
        of ``observation [*B, D]``, and their variances.

        M = ``num_samples`` rollouts of H steps, each from its own a' ~ π(s'), under RANDOM
        exploration (:func:`expansion_candidates`). The variances are over the M rollouts ×
        the K members of ``value_ensemble`` when the value network writes it, else over the M
        rollouts (0 for M = 1). The recipe's ``compile=true`` compiles this method.

        Returns:
            ``(samples [H + 1 - first, M, *B], variances [H + 1 - first, *B])``.
        """
        coef = self._entropy_coef()
        with (
            set_exploration_type(ExplorationType.RANDOM),
            reused_distribution(self.actor_network, self._dists),
        ):
            start, rollout = self._sample_rollout(observation, horizon, num_samples)
            per_sample = expansion_candidates(
                start,
                rollout,
                reward=lambda td: self._call(self.reward_network, td),
                value=lambda td: self._values(td, target_params),
                model_gamma=self.model_gamma,
                gamma=self._gamma,
                convention=self.reward_convention,
                first=first,
                bonus=lambda td: self._bonus(td, coef),
            )  # [H + 1 - first, 1 + K', M, *B]
        samples = per_sample[:, 0]
        members = per_sample.shape[1] > 1
        spread = per_sample[:, 1:].flatten(1, 2) if members else samples
        variances = spread.var(1) if spread.shape[1] > 1 else torch.zeros_like(samples[:, 0])
        return samples, variances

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

    def _sample_rollout(self, observation: torch.Tensor, horizon: int, num_samples: int):
        """M rollouts of H steps from ``observation [*B, D]``: the start td ``[M, *B]`` (a' ~ π)
        and the rollout ``[M, *B, H]`` (``None`` for H = 0), under the caller's exploration."""
        keys = self.tensor_keys
        start = observation.expand(num_samples, *observation.shape)  # one a' per rollout
        td0 = self.actor_network(TensorDict({keys.observation: start}, batch_size=start.shape[:-1]))
        if horizon == 0:
            return td0, None
        rollout = gamma_rollout(
            self.gamma_model,
            self.actor_network,
            start,
            td0.get(keys.action),
            horizon,
            num_samples=1,
            observation_key=keys.observation,
            action_key=keys.action,
            exploration_type=None,
        )[0]  # [M, *B, H]
        return td0, rollout

    def _values(self, td: TensorDictBase, target_params):
        """The value network on ``td``: ``[*T]``, and its members ``[K, *T]`` (``None`` when it
        writes no ``value_ensemble``)."""
        with (
            target_params.to_module(self.value_network, preserve_module_state=False)
            if target_params is not None
            else nullcontext()
        ):
            out = self.value_network(td)
        value = self._first_out(self.value_network, out, td)
        members = out.get(self.tensor_keys.value_ensemble, None)
        return value, None if members is None else members.movedim(-1, 0)
