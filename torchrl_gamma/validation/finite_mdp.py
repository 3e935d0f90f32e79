"""A finite MDP with its exact γ-model, exact values and TensorDict modules (ground truth)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn import functional as F

from torchrl_gamma._checks import check_gamma, check_model_gamma, check_positive_int
from torchrl_gamma.modules.base import GammaModelModule

__all__ = ["ExactGammaModel", "FiniteMDP"]


def _check_stochastic(name: str, x: torch.Tensor) -> None:
    if (x < 0).any() or not torch.allclose(x.sum(-1), torch.ones((), dtype=x.dtype), atol=1e-9):
        raise ValueError(f"{name} must be non-negative and sum to 1 over its last dim")


class ExactGammaModel(GammaModelModule):
    r"""The exact γ-model of a :class:`FiniteMDP` on one-hot states and actions.

    .. math:: \mu(\cdot \mid s, a) = (1-\gamma)\, P(\cdot \mid s, a)\,(I - \gamma P_\pi)^{-1}

    ``observation`` and samples are one-hot ``[*B, S]``; ``action`` one-hot ``[*B, A]``.
    ``log_prob`` is exact (``-inf`` off the support).
    """

    def __init__(self, mdp: FiniteMDP, model_gamma: float, **kwargs) -> None:
        super().__init__(mdp.num_states, mdp.num_actions, **kwargs)
        self.model_gamma = check_model_gamma(model_gamma)
        self.register_buffer("table", mdp.state_action_occupancy(model_gamma).float())  # [S, A, S]

    def _probs(self, observation, action):
        s, a = observation.argmax(-1), action.argmax(-1)
        return self.table[s, a]  # [N, S]

    def _sample(self, observation, action, num_samples):
        probs = self._probs(observation, action)
        idx = torch.multinomial(probs, num_samples, replacement=True).T  # [S_n, N]
        return F.one_hot(idx, self.observation_dim).to(observation.dtype)

    def _log_prob(self, future_observation, observation, action):
        probs = self._probs(observation, action)
        return (probs * future_observation).sum(-1).log()


class _TabularPolicy(nn.Module):
    def __init__(self, policy: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("policy", policy.float())

    def forward(self, observation):
        probs = self.policy[observation.argmax(-1)]
        flat = probs.reshape(-1, probs.shape[-1])
        idx = torch.multinomial(flat, 1).reshape(probs.shape[:-1])
        action = F.one_hot(idx, probs.shape[-1]).to(observation.dtype)
        return action, (probs * action).sum(-1).log()


class _Lookup(nn.Module):
    def __init__(self, table: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("table", table.float())

    def forward(self, observation, action=None):
        values = observation @ self.table  # [*B, A] or [*B]
        if action is not None:
            values = (values * action).sum(-1)
        return values.unsqueeze(-1)


class FiniteMDP:
    r"""A finite MDP under a fixed stochastic policy, with exact γ-models and values.

    With ``P_π[s, s'] = Σ_a π(a|s) P(s'|s, a)`` and ``r_π(s) = Σ_a π(a|s) r(s, a)``:

    * state γ-model ``M = (1-γ) P_π (I - γP_π)^{-1}`` (rows: start states);
    * departure values ``V^π = (I - γ̃P_π)^{-1} r_π`` for rewards ``r(s, a)``;
    * arrival values ``V^π = P_π (I - γ̃P_π)^{-1} r_e`` for rewards ``r_e(s')`` on arrival.

    Args:
        transitions: ``[S, A, S]`` P(s'|s, a).
        rewards: ``[S, A]`` departure rewards r(s, a).
        policy: ``[S, A]`` π(a|s).
        arrival_rewards: ``[S]`` rewards r_e(s) for the arrival convention.

    Example:
        >>> mdp = FiniteMDP.random(4, 2, seed=0)
        >>> M = mdp.gamma_model_matrix(0.5)
        >>> torch.allclose(M.sum(-1), torch.ones(4, dtype=torch.float64))
        True
    """

    def __init__(self, transitions, rewards, policy, arrival_rewards=None) -> None:
        self.P = torch.as_tensor(transitions, dtype=torch.float64)
        self.R = torch.as_tensor(rewards, dtype=torch.float64)
        self.pi = torch.as_tensor(policy, dtype=torch.float64)
        s, a = self.R.shape
        if self.P.shape != (s, a, s) or self.pi.shape != (s, a):
            raise ValueError(
                f"expected transitions [S, A, S], rewards [S, A], policy [S, A]; got "
                f"{list(self.P.shape)}, {list(self.R.shape)}, {list(self.pi.shape)}"
            )
        _check_stochastic("transitions", self.P)
        _check_stochastic("policy", self.pi)
        self.num_states, self.num_actions = s, a
        self.arrival_rewards = (
            self.R.mean(-1)
            if arrival_rewards is None
            else torch.as_tensor(arrival_rewards, dtype=torch.float64)
        )

    @classmethod
    def random(cls, num_states: int, num_actions: int, *, seed: int = 0) -> FiniteMDP:
        """A random dense MDP and policy (Dirichlet rows, Gaussian rewards)."""
        num_states = check_positive_int(num_states, "num_states")
        num_actions = check_positive_int(num_actions, "num_actions")
        g = torch.Generator().manual_seed(seed)

        def uniform_simplex(*shape):  # Dirichlet(1, ..., 1): normalised exponentials
            e = -torch.rand(*shape, generator=g, dtype=torch.float64).log()
            return e / e.sum(-1, keepdim=True)

        P = uniform_simplex(num_states, num_actions, num_states)
        pi = uniform_simplex(num_states, num_actions)
        R = torch.randn(num_states, num_actions, generator=g, dtype=torch.float64)
        arrival = torch.randn(num_states, generator=g, dtype=torch.float64)
        return cls(P, R, pi, arrival)

    # ------------------------------------------------------------------ exact
    @property
    def policy_transitions(self) -> torch.Tensor:
        """``P_π`` ``[S, S]``."""
        return torch.einsum("sa,sat->st", self.pi, self.P)

    @property
    def policy_rewards(self) -> torch.Tensor:
        """``r_π`` ``[S]``."""
        return (self.pi * self.R).sum(-1)

    def _resolvent(self, discount: float) -> torch.Tensor:
        eye = torch.eye(self.num_states, dtype=torch.float64)
        return torch.linalg.inv(eye - discount * self.policy_transitions)

    def gamma_model_matrix(self, model_gamma: float) -> torch.Tensor:
        """State γ-model ``M = (1-γ) P_π (I - γ P_π)^{-1}`` ``[S, S]``."""
        g = check_model_gamma(model_gamma)
        return (1 - g) * self.policy_transitions @ self._resolvent(g)

    def state_action_occupancy(self, model_gamma: float) -> torch.Tensor:
        """``μ(·|s, a) = (1-γ) P(·|s, a) (I - γ P_π)^{-1}`` ``[S, A, S]``."""
        g = check_model_gamma(model_gamma)
        return (1 - g) * self.P @ self._resolvent(g)

    def values(self, gamma: float, convention: str = "departure") -> torch.Tensor:
        """Exact ``V^π(γ̃)`` ``[S]`` at the value discount ``gamma`` under the given reward
        convention."""
        check_gamma(gamma)
        if convention == "departure":
            return self._resolvent(gamma) @ self.policy_rewards
        if convention == "arrival":
            return self.policy_transitions @ self._resolvent(gamma) @ self.arrival_rewards
        raise ValueError(f"convention must be 'departure' or 'arrival', got {convention!r}")

    def expanded_value(
        self, model_gamma, gamma, horizon, bootstrap, convention="departure"
    ) -> torch.Tensor:
        """Closed form of the γ-MVE value with an exact γ-model (spec §4.3), ``[S]``.

        departure: ``r_π + γ̃/(1-γ̃) Σ_{n≤H} α_n M^n r_π + w_H M^H (V - r_π)``;
        arrival: ``1/(1-γ̃) Σ_{n≤H} α_n M^n r_e + w_H M^H V``.
        """
        from torchrl_gamma.functional import rollout_weights, terminal_weight

        alpha = rollout_weights(model_gamma, gamma, horizon)
        w_h = terminal_weight(model_gamma, gamma, horizon)
        M = self.gamma_model_matrix(model_gamma)
        V = torch.as_tensor(bootstrap, dtype=torch.float64)
        r = self.policy_rewards if convention == "departure" else self.arrival_rewards
        acc = torch.zeros(self.num_states, dtype=torch.float64)
        Mn = torch.eye(self.num_states, dtype=torch.float64)
        for n in range(horizon):
            Mn = Mn @ M
            acc = acc + alpha[n] * (Mn @ r)
        if convention == "departure":
            return r + gamma / (1 - gamma) * acc + w_h * (Mn @ (V - r))
        return acc / (1 - gamma) + w_h * (Mn @ V)

    # -------------------------------------------------------------- modules
    def gamma_model(self, model_gamma: float) -> ExactGammaModel:
        """The exact γ-model of discount ``model_gamma`` as a :class:`GammaModelModule`
        (one-hot states and actions)."""
        return ExactGammaModel(self, model_gamma)

    def actor(
        self, observation_key="observation", action_key="action", log_prob_key="action_log_prob"
    ) -> TensorDictModule:
        """π as a TorchRL actor: one-hot action and its log-probability."""
        return TensorDictModule(
            _TabularPolicy(self.pi), in_keys=[observation_key], out_keys=[action_key, log_prob_key]
        )

    def reward_module(self, convention="departure", out_key="reward") -> TensorDictModule:
        """r(s, a) (departure) or r_e(s) (arrival) as a TensorDict module."""
        if convention == "departure":
            return TensorDictModule(_Lookup(self.R), ["observation", "action"], [out_key])
        return TensorDictModule(_Lookup(self.arrival_rewards), ["observation"], [out_key])

    def value_module(self, values, out_key="state_value") -> TensorDictModule:
        """A fixed table ``V [S]`` as a value network."""
        return TensorDictModule(
            _Lookup(torch.as_tensor(values, dtype=torch.float64)), ["observation"], [out_key]
        )

    def one_hot(self, states: torch.Tensor) -> torch.Tensor:
        return F.one_hot(states, self.num_states).float()
