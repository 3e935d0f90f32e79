"""`SimulatorGammaModel`: exact samples of μ(·|s, a; γ) by simulation under a live actor."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gamma._checks import check_model_gamma, check_positive_int
from torchrl_gamma.modules.base import GammaModelModule
from torchrl_gamma.validation.dynamics import DYNAMICS

__all__ = ["SimulatorGammaModel"]


class SimulatorGammaModel(GammaModelModule):
    r"""An oracle γ-model: samples of μ(·|s, a; γ) by simulating the environment.

    .. math:: s_e = s_\Delta,\qquad \Delta \sim \mathrm{Geom}(1-\gamma) \text{ on } \{1, 2,
              \dots\},\qquad s_0 = s,\; a_0 = a,\; a_t \sim \pi(\cdot \mid s_t)

    The observation is mapped to the simulator state, the batched torch dynamics of
    :mod:`torchrl_gamma.validation.dynamics` (equal to Gymnasium's step, tested) take the
    action, then the *live* ``actor`` (held by reference: it follows training) picks the
    actions, sampled (RANDOM exploration, no gradients), until each sample's own delay Δ is
    reached. A terminated state is absorbing, as in :class:`~torchrl_gamma.GammaModelLoss`.
    Every sample's delay is drawn independently; all live samples step together (one actor
    call per step over the rows whose delay is not reached yet).

    Use it where a learned γ-model would go — :class:`~torchrl_gamma.GammaMVEEstimator`,
    ``gamma_rollout`` — to tell the γ-model's error apart from the way value expansion uses
    its samples (the recipe's ``gamma_model=simulator``). It has no density and nothing to
    train.

    Args:
        env: ``"pendulum"``, ``"mountaincar"`` or ``"acrobot"`` (the continuous Acrobot).
        actor: a TorchRL actor reading ``observation_key`` and writing ``action_key``.
        model_gamma: the γ-model's discount γ ∈ [0, 1) (γ = 0: one exact simulator step).
        max_delay: cap on Δ (default: the smallest cap with P(Δ > cap) = γ^cap ≤ 1e-9).
        observation_key, action_key: keys the actor reads and writes.

    Example:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
        >>> oracle = SimulatorGammaModel("pendulum", actor, model_gamma=0.9)
        >>> obs = torch.tensor([[1.0, 0.0, 0.0]])          # upright (θ = 0), at rest
        >>> oracle.sample(obs, torch.zeros(1, 1), num_samples=16).shape
        torch.Size([16, 1, 3])
    """

    def __init__(
        self,
        env: str,
        actor: TensorDictModuleBase,
        model_gamma: float,
        *,
        max_delay: int | None = None,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
    ) -> None:
        if env not in DYNAMICS:
            raise ValueError(
                f"no batched simulator for env {env!r}: SimulatorGammaModel needs a mapping from "
                f"observations to simulator states and a torch step, available for "
                f"{sorted(DYNAMICS)}"
            )
        if not callable(actor):
            raise ValueError(f"actor must be a TorchRL actor module, got {actor!r}")
        dyn = DYNAMICS[env]
        super().__init__(dyn.observation_dim, dyn.action_dim, validate_args=False)
        self.env = env
        self.dynamics = dyn
        self.model_gamma = check_model_gamma(model_gamma)
        if max_delay is None:
            max_delay = (
                1
                if self.model_gamma == 0
                else math.ceil(math.log(1e-9) / math.log(self.model_gamma))
            )
        self.max_delay = check_positive_int(max_delay, "max_delay")
        self.observation_key, self.action_key = observation_key, action_key
        self.__dict__["actor"] = actor  # by reference: not a submodule, no parameters here

    def delays(self, n: int, device=None) -> torch.Tensor:
        """``[n]`` int64 delays Δ ~ Geom(1-γ) on {1, 2, ...}, capped at ``max_delay``."""
        if self.model_gamma == 0:
            return torch.ones(n, dtype=torch.int64, device=device)
        u = torch.rand(n, dtype=torch.float64, device=device).clamp_min(1e-300)
        delay = torch.floor(torch.log(u) / math.log(self.model_gamma)).long() + 1  # inverse CDF
        return delay.clamp(1, self.max_delay)

    def _policy(self, observation: torch.Tensor) -> torch.Tensor:
        td = TensorDict(
            {self.observation_key: observation},
            batch_size=observation.shape[:-1],
            device=observation.device,
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = self.actor(td)
        return td.get(self.action_key)

    def _sample(self, observation, action, num_samples):
        dyn, n = self.dynamics, observation.shape[0]
        state = dyn.state_from_observation(observation.double()).repeat(num_samples, 1)
        delay = self.delays(state.shape[0], device=state.device)
        state, terminated = dyn.step(state, action.double().repeat(num_samples, 1))
        alive = (delay > 1) & ~terminated
        t = 1
        while bool(alive.any()):
            idx = alive.nonzero().squeeze(-1)
            live = state[idx]
            act = self._policy(dyn.observation(live).to(observation.dtype))
            state[idx], terminated = dyn.step(live, act.double())
            t += 1
            alive[idx[(delay[idx] <= t) | terminated]] = False
        return dyn.observation(state).to(observation.dtype).reshape(num_samples, n, -1)

    def extra_repr(self) -> str:
        return f"env={self.env!r}, model_gamma={self.model_gamma}, max_delay={self.max_delay}"
