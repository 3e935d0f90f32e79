"""A linear-Gaussian system whose γ-occupancy is a known Gaussian mixture (ground truth)."""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_gamma._checks import check_model_gamma

__all__ = ["LinearGaussianSystem"]


class _LinearGaussianPolicy(nn.Module):
    def __init__(self, gain: torch.Tensor, noise_std: float) -> None:
        super().__init__()
        self.register_buffer("gain", gain)
        self.noise_std = noise_std

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        loc = observation @ self.gain.T
        return loc + self.noise_std * torch.randn_like(loc)


class LinearGaussianSystem:
    r"""Linear dynamics under a linear-Gaussian policy, with a closed-form γ-occupancy.

    .. math::

        s_{t+1} = A s_t + B a_t + \epsilon_t,\; \epsilon_t \sim \mathcal N(0, \Sigma_p), \qquad
        a_t = K s_t + \eta_t,\; \eta_t \sim \mathcal N(0, \sigma_\pi^2 I).

    Given ``(s, a)``, ``s_1 ~ N(m_1, Σ_p)`` with ``m_1 = A s + B a``; under the policy the
    closed loop is ``F = A + BK`` with step noise ``Q = σ_π² B Bᵀ + Σ_p``, so
    ``s_Δ ~ N(F^{Δ-1} m_1, C_Δ)``, ``C_1 = Σ_p``, ``C_{Δ+1} = F C_Δ Fᵀ + Q``. The γ-occupancy
    is the mixture ``Σ_Δ (1-γ) γ^{Δ-1} N(F^{Δ-1} m_1, C_Δ)``. Generative TD with a single-step
    kernel ``N(s', σ² I)`` converges to that mixture with every covariance ``+ σ² I``
    (each delay's state is smoothed once): pass ``smoothing=σ`` to get that fixed point.

    Args:
        A, B, K: ``[D, D]``, ``[D, U]``, ``[U, D]`` matrices (float64 is used internally).
        process_std: std of ε (isotropic).
        policy_std: σ_π.

    Example:
        >>> system = LinearGaussianSystem.default()
        >>> s, a = torch.zeros(4, 2), torch.zeros(4, 1)
        >>> x = system.sample_occupancy(s, a, model_gamma=0.5, num_samples=10)
        >>> x.shape, system.occupancy_log_prob(x, s, a, model_gamma=0.5).shape
        (torch.Size([10, 4, 2]), torch.Size([10, 4]))
    """

    def __init__(self, A, B, K, *, process_std: float, policy_std: float) -> None:
        self.A = torch.as_tensor(A, dtype=torch.float64)
        self.B = torch.as_tensor(B, dtype=torch.float64)
        self.K = torch.as_tensor(K, dtype=torch.float64)
        d, u = self.B.shape
        if self.A.shape != (d, d) or self.K.shape != (u, d):
            raise ValueError(
                f"expected A [D, D], B [D, U], K [U, D]; got {list(self.A.shape)}, "
                f"{list(self.B.shape)}, {list(self.K.shape)}"
            )
        self.observation_dim, self.action_dim = d, u
        self.process_std = float(process_std)
        self.policy_std = float(policy_std)
        self.F = self.A + self.B @ self.K
        if torch.linalg.eigvals(self.F).abs().max() >= 1:
            raise ValueError("the closed loop A + BK must be stable (spectral radius < 1)")
        eye = torch.eye(d, dtype=torch.float64)
        self.process_cov = self.process_std**2 * eye
        self.Q = self.policy_std**2 * self.B @ self.B.T + self.process_cov

    @classmethod
    def default(cls) -> LinearGaussianSystem:
        """A damped 2-D oscillator with a 1-D control (used by the tests)."""
        return cls(
            A=[[0.95, 0.2], [-0.2, 0.9]],
            B=[[0.0], [0.3]],
            K=[[-0.3, -0.5]],
            process_std=0.1,
            policy_std=0.3,
        )

    # ----------------------------------------------------------------- dynamics
    def step(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """s' ~ p(·|s, a)."""
        mean = observation @ self.A.T.to(observation) + action @ self.B.T.to(observation)
        return mean + self.process_std * torch.randn_like(mean)

    def policy(self, observation: torch.Tensor) -> torch.Tensor:
        """a ~ π(·|s)."""
        return self.actor().module(observation)

    def actor(self, observation_key="observation", action_key="action") -> TensorDictModule:
        """The policy as a TorchRL actor (always samples)."""
        net = _LinearGaussianPolicy(self.K.float(), self.policy_std)
        return TensorDictModule(net, in_keys=[observation_key], out_keys=[action_key])

    def transitions(self, n: int, *, state_std: float = 1.0, action_noise: float = 0.3):
        """A batch of ``n`` transitions as a TensorDict (the keys ``GammaModelLoss`` reads).

        ``s ~ N(0, state_std² I)``, ``a = π(s) + action_noise · ε`` (off-policy first actions
        widen coverage; the γ-model still follows π from s'), ``s' ~ p(·|s, a)``, never
        terminated.

        Example:
            >>> td = LinearGaussianSystem.default().transitions(4)
            >>> td["next", "observation"].shape, td["next", "terminated"].dtype
            (torch.Size([4, 2]), torch.bool)
        """
        from tensordict import TensorDict

        s = state_std * torch.randn(n, self.observation_dim)
        a = self.policy(s) + action_noise * torch.randn(n, self.action_dim)
        return TensorDict(
            {
                "observation": s,
                "action": a,
                ("next", "observation"): self.step(s.double(), a.double()).float(),
                ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
            },
            [n],
        )

    # ---------------------------------------------------------------- occupancy
    def occupancy_components(
        self, observation, action, model_gamma: float, smoothing: float = 0.0, tol: float = 1e-8
    ):
        """Mixture weights ``[K]``, means ``[K, *B, D]`` and covariances ``[K, D, D]``.

        Delays are truncated where the remaining mass ``γ^K`` drops below ``tol``; the weights
        are renormalised over the kept delays.
        """
        gamma = check_model_gamma(model_gamma)
        n = 1 if gamma == 0 else max(1, math.ceil(math.log(tol) / math.log(gamma)))
        weights = (1 - gamma) * gamma ** torch.arange(n, dtype=torch.float64)
        weights = weights / weights.sum()
        mean = observation.double() @ self.A.T + action.double() @ self.B.T
        cov = self.process_cov.clone()
        means, covs = [], []
        eye = torch.eye(self.observation_dim, dtype=torch.float64)
        for _ in range(n):
            means.append(mean)
            covs.append(cov + smoothing**2 * eye)
            mean = mean @ self.F.T
            cov = self.F @ cov @ self.F.T + self.Q
        return weights, torch.stack(means), torch.stack(covs)

    def sample_occupancy(self, observation, action, model_gamma, num_samples, smoothing=0.0):
        """Exact samples ``[S, *B, D]`` of the (smoothed) γ-occupancy."""
        weights, means, covs = self.occupancy_components(
            observation, action, model_gamma, smoothing
        )
        batch = observation.shape[:-1]
        k = torch.multinomial(weights, num_samples * max(1, batch.numel()), replacement=True)
        k = k.reshape(num_samples, *batch)
        chol = torch.linalg.cholesky(covs)  # [K, D, D]
        mean = torch.gather(
            means.expand(num_samples, *means.shape),
            1,
            k[:, None, ..., None].expand(num_samples, 1, *batch, self.observation_dim),
        ).squeeze(1)
        noise = torch.randn(num_samples, *batch, self.observation_dim, dtype=torch.float64)
        x = mean + (chol[k] @ noise[..., None]).squeeze(-1)
        return x.to(observation.dtype)

    def occupancy_log_prob(self, x, observation, action, model_gamma, smoothing=0.0):
        """log density of the (smoothed) γ-occupancy at ``x [S, *B, D]`` -> ``[S, *B]``."""
        weights, means, covs = self.occupancy_components(
            observation, action, model_gamma, smoothing
        )
        comps = torch.distributions.MultivariateNormal(
            means,
            covariance_matrix=covs.reshape(len(covs), *([1] * (means.ndim - 2)), *covs.shape[1:]),
        )
        lp = comps.log_prob(x.double()[:, None])  # [S, K, *B]
        log_w = weights.log().reshape(1, -1, *([1] * (lp.ndim - 2)))
        return torch.logsumexp(lp + log_w, dim=1).to(x.dtype)
