"""`GammaModelValue`: a policy's action values for many rewards from one set of γ-model samples."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_gamma._checks import check_discounts, check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import CONVENTIONS
from torchrl_gamma.functional.rollout_weights import terminal_weight
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.modules.rollout import gamma_rollout
from torchrl_gamma.value.expansion import expansion_candidates

__all__ = ["GammaModelValue"]


def _check_module(module, name: str) -> None:
    if not isinstance(module, TensorDictModuleBase):
        raise ValueError(
            f"{name} must be a TensorDict module, got {type(module).__name__}; wrap a function "
            "in tensordict.nn.TensorDictModule(fn, in_keys=[...], out_keys=[...])"
        )


class GammaModelValue(TensorDictModuleBase):
    r"""Action values Q^π(s, a) of K rewards at once, as reward averages over γ-model samples.

    With r_π(s) = E_{a~π(s)} r(s, a), α_n and w_H the rollout and terminal weights (Theorem 1,
    Lemma 1) and μ_n the law of the n-th step of a rollout from (s, a):

    .. math::

        \text{departure:}\quad Q(s, a) = r(s, a) + \frac{\tilde\gamma}{1-\tilde\gamma}
            \sum_{n=1}^H \alpha_n E_{\mu_n}[r_\pi] + w_H\, E_{\mu_H}[V - r_\pi]

        \text{arrival:}\quad Q(s, a) = \frac{1}{1-\tilde\gamma}\sum_{n=1}^H \alpha_n
            E_{\mu_n}[r_e] + w_H\, E_{\mu_H}[V]

    At γ̃ = γ (``gamma=None``) one γ-model step carries all the weight (α_1 = 1, w_H = 0):
    :math:`Q = r(s, a) + \frac{\gamma}{1-\gamma} E_{s_e\sim\mu}[r_\pi(s_e)]` (departure), no
    value network. The γ-model is sampled once (M rollouts of H steps) and the reward network
    once on all the samples: its K columns are K rewards for about the cost of one. Each Q is a
    mean over M rollouts (its standard deviation falls as 1/√M). The networks are held by
    reference (no parameters of its own). The guide's "The value of any reward" section has
    the derivation and the variance.

    Shapes: reads ``observation [*B, obs_dim]`` and ``action [*B, act_dim]``, writes
    ``state_action_value [*B, K]`` (keys: :meth:`set_keys`).

    Args:
        gamma_model: any :class:`~torchrl_gamma.GammaModelModule` μ(·|s, a; γ) of π.
        actor_network: π, reading ``observation``, writing ``action``.
        reward_network: reads ``observation`` (and ``action``), writes ``reward [*, K]``:
            departure r(s, a), arrival r_e(s).
        model_gamma: the γ-model's discount γ ∈ [0, 1).
        gamma: the value discount γ̃ ∈ [γ, 1); ``None`` (default) means γ.
        horizon: rollout steps H, >= 1 when γ̃ > γ (ignored at γ̃ = γ).
        value_network: V at γ̃ under ``reward_convention``, writing ``state_value [*, K]``,
            for the weight w_H beyond step H when γ̃ > γ. Without one (``None``), that weight
            is carried by the rollout's last step
            (:func:`~torchrl_gamma.functional.composition_weights`): a value from the γ-model
            alone, off by at most
            :math:`\frac{\tilde\gamma}{1-\tilde\gamma} w_H (r_{\max} - r_{\min})` (departure;
            :math:`\frac{1}{1-\tilde\gamma}` for arrival), ``tail_weight`` = w_H.
        num_samples: rollouts M per (s, a).
        reward_convention: ``"departure"`` (default) or ``"arrival"``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_gamma.validation import FiniteMDP
        >>> _ = torch.manual_seed(0)
        >>> mdp = FiniteMDP.random(4, 2, seed=0)
        >>> q = GammaModelValue(mdp.gamma_model(0.5), mdp.actor(), mdp.reward_module(),
        ...                     model_gamma=0.5, num_samples=4000)
        >>> s, a = torch.arange(4).repeat_interleave(2), torch.arange(2).repeat(4)
        >>> td = TensorDict(observation=mdp.one_hot(s),
        ...                 action=torch.nn.functional.one_hot(a, 2).float(), batch_size=[8])
        >>> out = q(td)["state_action_value"]  # [8, K = 1]
        >>> exact = (mdp.R + 0.5 * mdp.P @ mdp.values(0.5)).flatten()  # r + γ P V^π
        >>> out.shape, bool((out[:, 0] - exact).abs().max() < 0.1)  # std ≈ sd(r)/√4000 ≈ 0.016
        (torch.Size([8, 1]), True)
    """

    @dataclass(frozen=True)
    class _AcceptedKeys:
        """The TensorDict keys this module and its networks read and write.

        Attributes:
            observation: s, read from the input; the γ-model samples s^n are written under it
                for the actor, reward and value networks. Defaults to ``"observation"``.
            action: a, read from the input; the actor writes a^n under it. Defaults to
                ``"action"``.
            reward: where the reward network writes its K columns. Defaults to ``"reward"``.
            value: where the value network writes V. Defaults to ``"state_value"``.
            state_action_value: where Q ``[*B, K]`` is written. Defaults to
                ``"state_action_value"``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        value: NestedKey = "state_value"
        state_action_value: NestedKey = "state_action_value"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        gamma_model: GammaModelModule,
        actor_network: TensorDictModuleBase,
        reward_network: TensorDictModuleBase,
        *,
        model_gamma: float,
        gamma: float | None = None,
        horizon: int = 0,
        value_network: TensorDictModuleBase | None = None,
        num_samples: int = 64,
        reward_convention: str = "departure",
    ) -> None:
        super().__init__()
        if not isinstance(gamma_model, GammaModelModule):
            raise ValueError(
                f"gamma_model must be a GammaModelModule, got {type(gamma_model).__name__}"
            )
        _check_module(actor_network, "actor_network")
        _check_module(reward_network, "reward_network")
        g, gt = check_discounts(model_gamma, model_gamma if gamma is None else gamma)
        horizon = check_nonneg_int(horizon, "horizon")
        if gt > g and horizon == 0:
            raise ValueError(
                f"gamma={gamma!r} > model_gamma={model_gamma!r} re-weights a "
                "γ-model rollout (Theorem 1), which horizon=0 does not draw: pass horizon >= 1 "
                "(horizon_for_tail(model_gamma, gamma, 0.01) gives one whose tail weight is at "
                "most 1 %), or gamma=None for γ̃ = γ"
            )
        if value_network is not None:
            _check_module(value_network, "value_network")
        if reward_convention not in CONVENTIONS:
            raise ValueError(
                f"reward_convention must be one of {CONVENTIONS}, got {reward_convention!r}"
            )
        self.model_gamma, self.gamma, self.horizon = g, gt, horizon
        # γ̃ > γ without a value network: the rollout's last step carries the tail weight
        self.composed = gt > g and value_network is None
        self.tail_weight = float(terminal_weight(g, gt, horizon)) if gt > g else 0.0
        self.num_samples = check_positive_int(num_samples, "num_samples")
        self.reward_convention = reward_convention
        self.__dict__["gamma_model"] = gamma_model
        self.__dict__["actor_network"] = actor_network
        self.__dict__["reward_network"] = reward_network
        self.__dict__["value_network"] = value_network
        self.set_keys()

    def set_keys(self, **keys: NestedKey) -> GammaModelValue:
        """Rename the keys of :attr:`_AcceptedKeys` (e.g. ``set_keys(reward="rewards")``).

        Returns ``self``; ``in_keys`` and ``out_keys`` follow.
        """
        names = [field.name for field in dataclasses.fields(self._AcceptedKeys)]
        unknown = sorted(set(keys) - set(names))
        if unknown:
            raise ValueError(f"unknown key names {unknown}; accepted: {names}")
        current = getattr(self, "tensor_keys", self.default_keys())
        self.tensor_keys = dataclasses.replace(current, **keys)
        self.in_keys = [self.tensor_keys.observation, self.tensor_keys.action]
        self.out_keys = [self.tensor_keys.state_action_value]
        return self

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        missing = [k for k in self.in_keys if tensordict.get(k, None) is None]
        if missing:
            raise KeyError(
                f"GammaModelValue reads {self.in_keys}, but the input has no {missing} (its keys:"
                f" {sorted(map(str, tensordict.keys(True, True)))}); add them or "
                "set_keys(observation=..., action=...) to the keys it has"
            )
        value = self.action_value(tensordict.get(keys.observation), tensordict.get(keys.action))
        tensordict.set(keys.state_action_value, value)
        return tensordict

    def action_value(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q(s, a) ``[*B, K]`` of ``observation [*B, obs_dim]`` and ``action [*B, act_dim]``."""
        keys = self.tensor_keys
        for name, x in (("observation", observation), ("action", action)):
            if not isinstance(x, torch.Tensor) or x.ndim == 0:
                raise ValueError(
                    f"{name} must be a tensor [*B, {name}_dim], got "
                    f"{type(x).__name__ if not isinstance(x, torch.Tensor) else 'a scalar'}"
                )
        if observation.shape[:-1] != action.shape[:-1]:
            raise ValueError(
                f"observation {list(observation.shape)} and action {list(action.shape)} must "
                "share their batch dims [*B]"
            )
        reweight = self.gamma > self.model_gamma
        rollout = gamma_rollout(
            self.gamma_model,
            self.actor_network,
            observation,
            action,
            self.horizon if reweight else 1,
            num_samples=self.num_samples,
            observation_key=keys.observation,
            action_key=keys.action,
        )  # [M, *B, H]
        start = TensorDict(
            {keys.observation: observation, keys.action: action},
            batch_size=observation.shape[:-1],
            device=observation.device,
        )  # [*B]: broadcast against the M rollouts
        columns = {}

        def reward(td):
            out = self._columns(
                self.reward_network, td, keys.reward, "reward_network", columns.get("k")
            )
            columns.setdefault("k", out.shape[-1])
            return out

        def value(td):
            out = self._columns(self.value_network, td, keys.value, "value_network", columns["k"])
            return out, None

        per_sample = expansion_candidates(
            start,
            rollout,
            reward=reward,
            value=value if reweight and not self.composed else None,  # None: tail on step H
            model_gamma=self.model_gamma,
            gamma=self.gamma,
            convention=self.reward_convention,
            first=rollout.batch_size[-1],
        )  # [1, 1, M, *B, K]
        return per_sample[0, 0].mean(0)

    @staticmethod
    def _columns(module, td: TensorDictBase, key, name: str, k: int | None = None):
        """``module(td)[key]``, checked to be ``[*td.batch_size, K]`` (K = ``k`` if given)."""
        out = module(td)
        if key not in out.keys(include_nested=True):
            raise ValueError(
                f"{name} did not write {key!r}; it wrote {sorted(map(str, out.keys(True, True)))}."
                f" Make it write {key!r} or set_keys(...) to the key it writes"
            )
        value = out.get(key)
        batch = list(td.batch_size)
        expected = f"[{', '.join(map(str, batch + [k if k is not None else 'K']))}]"
        if (
            value.ndim != len(batch) + 1
            or list(value.shape[:-1]) != batch
            or (k is not None and value.shape[-1] != k)
        ):
            also = "" if k is None else ", as many as the reward network wrote"
            raise ValueError(
                f"{name} must write {key!r} of shape [*T, K] = {expected} on a batch T = {batch}"
                f" (one column per reward{also}), got {list(value.shape)}; a single reward or "
                "value is [*T, 1]"
            )
        return value

    def extra_repr(self) -> str:
        return (
            f"model_gamma={self.model_gamma}, gamma={self.gamma}, "
            f"horizon={self.horizon}, num_samples={self.num_samples}, "
            f"reward_convention={self.reward_convention!r}"
        )
