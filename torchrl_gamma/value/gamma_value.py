"""`GammaModelValue`: a policy's action values for many rewards from one set of γ-model samples."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_gamma._checks import check_discounts, check_nonneg_int, check_positive_int
from torchrl_gamma.functional.gmve import CONVENTIONS, gamma_mve_value
from torchrl_gamma.functional.rollout_weights import terminal_weight
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.modules.rollout import gamma_rollout

__all__ = ["GammaModelValue"]


def _check_module(module, name: str) -> None:
    if not isinstance(module, TensorDictModuleBase):
        raise ValueError(
            f"{name} must be a TensorDict module, got {type(module).__name__}; wrap a function "
            "in tensordict.nn.TensorDictModule(fn, in_keys=[...], out_keys=[...])"
        )


class GammaModelValue(TensorDictModuleBase):
    r"""Action values Q^π(s, a) of K rewards at once, as reward averages over γ-model samples.

    With s_0 = s, a_0 = a, a_t ~ π(s_t), a γ-model μ(·|s, a; γ) is the law of s_Δ,
    Δ ~ Geom(1-γ) on {1, 2, …}, so for any f,
    :math:`\sum_{t\ge1}\gamma^t E[f(s_t)] = \frac{\gamma}{1-\gamma} E_{s_e\sim\mu}[f(s_e)]`.
    With r_π(s) = E_{a~π(s)} r(s, a) this gives, for each reward column:

    *departure* (rewards r(s, a) paid for the state left; Gymnasium/TorchRL data):

    .. math:: Q(s, a) = r(s, a) + \sum_{t\ge1}\gamma^t E[r_\pi(s_t)]
              = r(s, a) + \frac{\gamma}{1-\gamma}\, E_{s_e\sim\mu(\cdot|s,a)}[r_\pi(s_e)]

    (the same as r(s, a) + γ E_{s'}[V(s')] with V(s') = r_π(s') + γ/(1-γ) E_{μ(·|s')}[r_π]:
    the γ-model started at (s, a) already contains the first transition; r_π(s_e) is read
    as r(s_e, a_e), a_e ~ π(s_e));

    *arrival* (rewards r_e(s') for the state arrived at; the appendix's convention):

    .. math:: Q(s, a) = \sum_{t\ge0}\gamma^t E[r_e(s_{t+1})]
              = \frac{1}{1-\gamma}\, E_{s_e\sim\mu(\cdot|s,a)}[r_e(s_e)].

    *Longer horizon* γ̃ > γ (``gamma``): M rollouts s^n ~ μ(·|s^{n-1}, a^{n-1}),
    a^n ~ π(s^n) of H steps from s^0 = s, a^0 = a, whose laws μ_n mix into
    μ(·|s, a; γ̃) = Σ_n α_n μ_n (Theorem 1); the weight beyond step H is
    Σ_{n>H} α_n μ_n = w_H E_{s^H}[μ(·|s^H, a^H; γ̃)] (α_{H+n} = w_H α_n), which a state value
    V at γ̃ under the same convention (``value_network``) summarises:

    .. math::

        \text{departure:}\quad Q(s, a) = r(s, a) + \frac{\tilde\gamma}{1-\tilde\gamma}
            \sum_{n=1}^H \alpha_n E_{\mu_n}[r_\pi] + w_H\, E_{\mu_H}[V - r_\pi]

        \text{arrival:}\quad Q(s, a) = \frac{1}{1-\tilde\gamma}\sum_{n=1}^H \alpha_n
            E_{\mu_n}[r_e] + w_H\, E_{\mu_H}[V]

    These are :func:`~torchrl_gamma.functional.gamma_mve_value` with the rollout started at
    the given (s, a) (:class:`~torchrl_gamma.GammaMVEEstimator` starts it at (s', a' ~ π(s'))
    for V̂(s')), broadcast over the K columns. γ̃ = γ is the case α_1 = 1, w_H = 0: the two
    formulas above, from one γ-model step whatever the horizon, without a value network.

    *One sampling pass for K rewards*: the γ-model is sampled once (H steps of M rollouts),
    the actor once per step, and the reward network once on all the samples (and, in the
    departure convention, once on the B start pairs for r(s, a)); its K columns are K
    rewards, so 16 rewards cost about what one does. Each Q is a Monte-Carlo mean over M
    rollouts: its standard deviation is that of one rollout's term divided by √M (at γ̃ = γ:
    sd(r_π(s_e)) γ/(1-γ) / √M in the departure convention, sd(r_e(s_e)) / (1-γ) / √M in the
    arrival one).

    The γ-model, actor, reward and value networks are held by reference, not registered as
    submodules: this module has no parameters of its own, so it adds none to an optimiser or
    a loss it sits beside (move the networks to a device themselves). Sampling is under
    RANDOM exploration (a_e ~ π); gradients flow where the networks allow (wrap the call in
    ``torch.no_grad()`` for evaluation).

    See Janner et al. 2020, Theorem 1/2.

    Args:
        gamma_model: any :class:`~torchrl_gamma.GammaModelModule` μ(·|s, a; γ) of π; only
            ``sample`` is used.
        actor_network: TorchRL actor π reading ``observation`` ``[*, obs_dim]``, writing
            ``action`` ``[*, act_dim]`` (sampled under RANDOM exploration).
        reward_network: reads ``observation`` (and ``action``), writes ``reward`` ``[*, K]``:
            K reward columns (``[*, 1]`` for one reward). Departure: r(s, a); arrival: r_e(s).
        model_gamma: the γ-model's discount γ ∈ [0, 1).
        gamma: the value's discount γ̃ ∈ [γ, 1); ``None`` (default) means γ.
        horizon: γ-model rollout steps H >= 0; must be >= 1 when γ̃ > γ (re-weighting needs a
            rollout), ignored when γ̃ = γ (one step carries all the weight).
        value_network: a state value V at γ̃, under ``reward_convention``, reading
            ``observation`` (and the rollout's ``action`` a^H, if it wants), writing
            ``state_value`` ``[*, K]``: one column per reward (``[*, 1]`` only for K = 1,
            since one tail value for K different rewards is wrong). Needed when γ̃ > γ; not
            called when γ̃ = γ.
        num_samples: rollouts M >= 1 per (s, a); the default 64 makes the standard deviation
            of Q an eighth of one rollout's.
        reward_convention: ``"departure"`` (default) or ``"arrival"``.

    Reads ``observation`` ``[*B, obs_dim]`` and ``action`` ``[*B, act_dim]`` (any number of
    batch dims); writes ``state_action_value`` ``[*B, K]`` (keys: :meth:`set_keys`).

    Returns:
        ``forward`` returns the input TensorDict with ``state_action_value`` set;
        :meth:`action_value` returns the ``[*B, K]`` tensor itself.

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
                "(and a value_network for the tail), or gamma=None for γ̃ = γ"
            )
        if gt > g and value_network is None:
            w_h = float(terminal_weight(g, gt, horizon))
            raise ValueError(
                f"gamma={gamma!r} > model_gamma={model_gamma!r} with "
                f"horizon={horizon} leaves the weight w_H = {w_h:.3g} on the tail: pass "
                "value_network, a state value at gamma writing one column per reward"
            )
        if value_network is not None:
            _check_module(value_network, "value_network")
        if reward_convention not in CONVENTIONS:
            raise ValueError(
                f"reward_convention must be one of {CONVENTIONS}, got {reward_convention!r}"
            )
        self.model_gamma, self.gamma, self.horizon = g, gt, horizon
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
        value = self.action_value(tensordict.get(keys.observation), tensordict.get(keys.action))
        tensordict.set(keys.state_action_value, value)
        return tensordict

    def action_value(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q(s, a) ``[*B, K]`` of ``observation [*B, obs_dim]`` and ``action [*B, act_dim]``."""
        keys = self.tensor_keys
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
        rewards = self._columns(self.reward_network, rollout, keys.reward, "reward_network")
        k = rewards.shape[-1]
        first_reward = None
        if self.reward_convention == "departure":  # r(s, a) of the given action
            batch = observation.shape[:-1]
            start = TensorDict(
                {keys.observation: observation, keys.action: action},
                batch_size=batch,
                device=observation.device,
            )
            first_reward = self._columns(
                self.reward_network, start, keys.reward, "reward_network", k
            )
        if reweight:
            tail = self._columns(
                self.value_network, rollout[..., -1], keys.value, "value_network", k
            )
            tail = tail.mean(0)  # E_{μ_H}[V]: [*B, K]
        else:  # w_H = 0
            tail = rewards.new_zeros(rewards.shape[1:-2] + (k,))
        return gamma_mve_value(
            rewards.mean(0).movedim(-1, -2),  # E_{μ_n}[r]: [*B, K, H]
            tail,
            model_gamma=self.model_gamma,
            gamma=self.gamma,
            convention=self.reward_convention,
            first_reward=first_reward,
        )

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
            raise ValueError(
                f"{name} must write {key!r} of shape [*B, K] = {expected} (one column per reward"
                f"{'' if k is None else ', as many as the reward network wrote'}), got "
                f"{list(value.shape)}; a single reward or value is [*B, 1]"
            )
        return value

    def extra_repr(self) -> str:
        return (
            f"model_gamma={self.model_gamma}, gamma={self.gamma}, "
            f"horizon={self.horizon}, num_samples={self.num_samples}, "
            f"reward_convention={self.reward_convention!r}"
        )
