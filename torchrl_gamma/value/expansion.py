"""The γ-MVE expansion behind `GammaMVEEstimator`: one rollout, its candidates, a combiner."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import gamma_mve_value
from torchrl_gamma.functional.horizon_weights import (
    SAMPLED_WEIGHTINGS,
    check_horizon_weighting,
    horizons_read,
    resolve_combiner,
)
from torchrl_gamma.modules.rollout import gamma_rollout

__all__ = ["GammaMVEExpansion", "GammaExpansionMixin"]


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


class GammaExpansionMixin:
    """The expansion half of :class:`~torchrl_gamma.value.GammaMVEEstimator`.

    It reads, from the class it is mixed into: ``gamma_model``, ``actor_network``,
    ``value_network``, ``reward_network``, ``gamma`` (γ̃), ``model_gamma``, ``horizon``,
    ``num_samples``, ``horizon_weighting``, ``reward_convention``, ``entropy_coef`` and
    ``tensor_keys`` (``observation``, ``action``, ``sample_log_prob``, ``value_ensemble``).
    """

    @staticmethod
    def _check_samples(weighting, num_samples: int) -> None:
        if isinstance(weighting, str) and weighting in SAMPLED_WEIGHTINGS and num_samples < 2:
            raise ValueError(
                f"horizon_weighting={weighting!r} estimates variances from the M rollouts, so "
                f"it needs num_samples >= 2, got {num_samples}"
            )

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
        combiner = resolve_combiner(weighting, h)  # fixed weights re-checked: H may have changed
        self._check_samples(weighting, m)
        horizons = range(h + 1) if all_horizons else horizons_read(weighting, h)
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

    def expanded_value(
        self, observation: torch.Tensor, target_params: TensorDictBase | None = None
    ) -> torch.Tensor:
        """V̂(s) for ``observation [*B, D]`` -> ``[*B]``: ``expand(...).value``."""
        return self.expand(observation, target_params=target_params).value

    def horizon_candidates(
        self, observation: torch.Tensor, target_params: TensorDictBase | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        r"""``(candidates [H + 1, *B], variances [H + 1, *B], V̂ [*B])`` of ``observation``:
        :meth:`expand` with ``all_horizons=True``, as a tuple."""
        out = self.expand(observation, target_params=target_params, all_horizons=True)
        return out.candidates, out.variances, out.value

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
        exploration; :math:`\hat V_h^{(m)}` is the γ-MVE value of rollout m's first h steps
        with the bootstrap V at its step h (:math:`\hat V_0^{(m)} = V(s', a'_m)`). The bootstrap
        is evaluated at the steps ``first``..H only. The variances are over the M rollouts ×
        the K members of ``value_ensemble`` when the value network writes it, else over the M
        rollouts (0 for M = 1). The recipe's ``compile=true`` compiles this method.

        Returns:
            ``(samples [H + 1 - first, M, *B], variances [H + 1 - first, *B])``.
        """
        batch = observation.shape[:-1]
        coef = self._entropy_coef()
        with set_exploration_type(ExplorationType.RANDOM):
            start, rollout = self._sample_rollout(observation, horizon, num_samples)
            if rollout is None:  # H = 0: V̂_0 alone
                rewards, steps = observation.new_zeros(num_samples, *batch, 0), start.unsqueeze(-1)
            else:
                rewards = self._call(self.reward_network, rollout.copy())  # [M, *B, H]
                steps = rollout[..., max(first - 1, 0) :].select(*start.keys(True, True))
                if first == 0:  # V at s' (with a') too
                    steps = torch.cat([start.unsqueeze(-1), steps], -1)
            # V at the steps first..H (with their actions): [M, *B, H + 1 - first]
            value, members = self._values(steps.copy(), target_params)
            first_reward = None
            if self.reward_convention == "departure":
                first_reward = self._call(self.reward_network, start.copy())  # [M, *B]
        bonus = None if rollout is None else self._bonus(rollout, coef)
        first_bonus = self._bonus(start, coef)
        if bonus is not None:
            bonus = bonus.reshape(rewards.shape)
            first_bonus = first_bonus.reshape(num_samples, *batch)
        # row 0: the value network's own value; rows 1..K: its ensemble members
        values = value.unsqueeze(0) if members is None else torch.cat([value[None], members])
        k = values.shape[0]
        per_sample = torch.stack(
            [
                gamma_mve_value(
                    rewards[..., :h].expand(k, *rewards.shape[:-1], h),
                    values[..., i],
                    model_gamma=self.model_gamma,
                    gamma=float(self.gamma),
                    convention=self.reward_convention,
                    first_reward=first_reward,
                    step_bonus=None if bonus is None else bonus[..., :h],
                    first_bonus=first_bonus,
                )  # [K', M, *B]
                for i, h in enumerate(range(first, horizon + 1))
            ]
        )  # [H + 1 - first, K', M, *B]
        samples = per_sample[:, 0]
        spread = samples if members is None else per_sample[:, 1:].flatten(1, 2)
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
