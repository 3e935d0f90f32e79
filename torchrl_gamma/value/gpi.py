"""`GPIPolicy`: generalised policy improvement over γ-models, a TorchRL actor for any reward."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_nonneg_int, check_positive_int
from torchrl_gamma.modules.actor_dist import reused_distribution
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.value.gamma_value import GammaModelValue

__all__ = ["GPIPolicy"]


class GPIPolicy(TensorDictModuleBase):
    r"""Act on any reward with no training: generalised policy improvement (Barreto et al.
    2017) over N policies, each with its γ-model.

    .. math::

        \pi_{\text{GPI}}(s) = \arg\max_{a \in \mathcal C(s)} \max_{i=1..N} Q_i^r(s, a),

    with :math:`Q_i^r` policy i's value of the reward r, from its γ-model
    (:class:`~torchrl_gamma.GammaModelValue`: one sampling pass per γ-model for all candidates),
    and the candidates :math:`\mathcal C(s)`: ``num_candidates`` actions sampled from each
    π_i(s) plus each π_i's mode (or those a ``candidates`` function returns). If the candidates
    contain every policy's action and the Q_i are exact, GPI's value is at least every π_i's
    (the GPI theorem); with one policy it is that policy's greedy improvement.

    Shapes: reads ``observation [*B, obs_dim]`` (any batch dims, none for a single env), writes
    ``action [*B, act_dim]``; a drop-in policy for ``env.rollout`` and TorchRL collectors.

    Args:
        policies: N pairs ``(actor, gamma_model)``: a TorchRL actor π_i (reading
            ``observation``, writing ``action``) and its γ-model μ_i(·|s, a; γ). The networks
            are held by reference.
        reward_network: the reward r, reading ``observation`` (and ``action``), writing
            ``reward [*, 1]``; any TensorDict module, so it can be set at run time
            (:attr:`reward_network`).
        model_gamma: the γ-models' discount γ.
        gamma: the value discount γ̃ (``None``: γ); γ̃ > γ composes the γ-models over
            ``horizon`` steps (:class:`~torchrl_gamma.GammaModelValue`, no value network).
        horizon: rollout steps H for γ̃ > γ.
        num_samples: γ-model rollouts M per candidate.
        num_candidates: actions C sampled from each policy (besides its mode).
        candidates: optional ``observation [*B, D] -> actions [C', *B, A]``, replacing the
            sampled candidates (e.g. every action of a small discrete space).
        reward_convention: ``"departure"`` or ``"arrival"``.
        observation_key, action_key: the keys read and written.

    Example:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import GaussianGammaModel
        >>> pairs = [(TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"]),
        ...           GaussianGammaModel(3, 1, hidden_sizes=(8,))) for _ in range(2)]
        >>> reward = TensorDictModule(lambda o: -o.pow(2).sum(-1, keepdim=True),
        ...                           ["observation"], ["reward"])
        >>> gpi = GPIPolicy(pairs, reward, model_gamma=0.9, num_samples=8)
        >>> gpi(TensorDict(observation=torch.randn(5, 3), batch_size=[5]))["action"].shape
        torch.Size([5, 1])
    """

    def __init__(
        self,
        policies: Sequence[tuple[TensorDictModuleBase, GammaModelModule]],
        reward_network: TensorDictModuleBase,
        *,
        model_gamma: float,
        gamma: float | None = None,
        horizon: int = 0,
        num_samples: int = 16,
        num_candidates: int = 4,
        candidates: Callable[[torch.Tensor], torch.Tensor] | None = None,
        reward_convention: str = "departure",
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
    ) -> None:
        super().__init__()
        policies = list(policies)
        if not policies:
            raise ValueError(
                "GPIPolicy needs at least one (actor, gamma_model) pair, got an empty sequence"
            )
        for i, pair in enumerate(policies):
            if not (isinstance(pair, tuple | list) and len(pair) == 2):
                raise ValueError(
                    f"policies[{i}] must be an (actor, gamma_model) pair, got {pair!r}"
                )
            if not isinstance(pair[1], GammaModelModule):
                raise ValueError(
                    f"policies[{i}]'s γ-model must be a GammaModelModule, got "
                    f"{type(pair[1]).__name__}"
                )
        dims = {(gm.observation_dim, gm.action_dim) for _, gm in policies}
        if len(dims) != 1:
            raise ValueError(
                f"the γ-models must share their (observation_dim, action_dim), got {sorted(dims)}"
            )
        ((self.observation_dim, self.action_dim),) = dims
        for i, (actor, _) in enumerate(policies):
            spec = getattr(actor, "spec", None)
            if spec is not None and action_key in getattr(spec, "keys", lambda: ())():
                spec = spec[action_key]  # a composite spec: the action's own
            shape = getattr(spec, "shape", None) if spec is not None else None
            if shape is not None and len(shape) and shape[-1] != self.action_dim:
                raise ValueError(
                    f"policies[{i}]'s actor acts in {list(shape)} but its γ-model takes actions "
                    f"of size {self.action_dim}"
                )
        self.num_candidates = check_nonneg_int(num_candidates, "num_candidates")
        self.observation_key, self.action_key = observation_key, action_key
        self.in_keys, self.out_keys = [observation_key], [action_key]
        self.__dict__["candidates"] = candidates
        self.__dict__["_dists"] = {}
        self.__dict__["actors"] = [actor for actor, _ in policies]
        self.__dict__["values"] = [
            GammaModelValue(
                gm,
                actor,
                reward_network,
                model_gamma=model_gamma,
                gamma=gamma,
                horizon=horizon,
                num_samples=check_positive_int(num_samples, "num_samples"),
                reward_convention=reward_convention,
            ).set_keys(observation=observation_key, action=action_key)
            for actor, gm in policies
        ]

    def __setattr__(self, name, value):
        if name == "reward_network":  # a module: nn.Module would register it, not set it
            type(self).reward_network.fset(self, value)
            return
        super().__setattr__(name, value)

    @property
    def reward_network(self) -> TensorDictModuleBase:
        """The reward GPI acts on; assign another to act on it (no retraining)."""
        return self.values[0].reward_network

    @reward_network.setter
    def reward_network(self, network: TensorDictModuleBase) -> None:
        for value in self.values:
            value.__dict__["reward_network"] = network

    def candidate_actions(self, observation: torch.Tensor) -> torch.Tensor:
        """``[C', *B, act_dim]``: ``num_candidates`` samples and the mode of each policy, or
        what ``candidates`` returns."""
        if self.candidates is not None:
            actions = self.candidates(observation)
        else:
            out = []
            for actor in self.actors:
                with reused_distribution(actor, self._dists):
                    for kind, n in (
                        (ExplorationType.RANDOM, self.num_candidates),
                        (ExplorationType.DETERMINISTIC, 1),
                    ):
                        if n == 0:
                            continue
                        obs = observation.expand(n, *observation.shape)
                        td = TensorDict({self.observation_key: obs}, batch_size=obs.shape[:-1])
                        with set_exploration_type(kind):
                            out.append(actor(td).get(self.action_key))
            actions = torch.cat(out)
        batch = observation.shape[:-1]
        if actions.ndim != len(batch) + 2 or actions.shape[1:] != (*batch, self.action_dim):
            raise ValueError(
                f"the candidate actions must be [C, *B, act_dim] = [C, {', '.join(map(str, batch))}"
                f"{', ' if batch else ''}{self.action_dim}], got {list(actions.shape)}"
            )
        return actions

    def action_values(self, observation: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``[N, C', *B]``: each policy's Q of the reward at every candidate action."""
        obs = observation.expand(actions.shape[0], *observation.shape)
        q = []
        for value in self.values:
            out = value.action_value(obs, actions)  # [C', *B, K]
            if out.shape[-1] != 1:
                raise ValueError(
                    f"GPI acts on one reward: the reward network must write "
                    f"{value.tensor_keys.reward!r} of shape [*B, 1], got {out.shape[-1]} columns"
                )
            q.append(out[..., 0])
        return torch.stack(q)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get(self.observation_key, None)
        if observation is None:
            raise KeyError(
                f"GPIPolicy reads {self.observation_key!r}, which the input does not have (its "
                f"keys: {sorted(map(str, tensordict.keys(True, True)))})"
            )
        if observation.shape[-1:] != (self.observation_dim,):
            raise ValueError(
                f"observation must be [*B, {self.observation_dim}] (the γ-models' observation "
                f"size), got {list(observation.shape)}"
            )
        actions = self.candidate_actions(observation)  # [C', *B, A]
        best = self.action_values(observation, actions).amax(0).argmax(0)  # [*B]
        index = best[None, ..., None].expand(1, *best.shape, self.action_dim)
        tensordict.set(self.action_key, actions.gather(0, index)[0])
        return tensordict
