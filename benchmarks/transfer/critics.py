r"""Per-reward critics for the reward transfer benchmark: fitted Q-evaluation of a fixed policy.

Each critic learns Q^π_k of one reward column by TD with a target network on the policy's
replay buffer (the data its γ-model was trained on), with a fresh a' ~ π(s') per update:

.. math:: \mathcal L_k = \mathbb E_{(s,a,r,s')}\Big[\big(Q_k(s, a) - r_k(s, a)
          - \gamma (1 - d)\, \bar Q_k(s', a')\big)^2\Big],\qquad a' \sim \pi(s'),

where Q̄_k is a Polyak average of Q_k (rate τ) and d the transition's ``terminated`` flag.
:class:`GroupedMLP` holds K such critics as one module (K independent MLPs evaluated in one
batched matmul, trained on the same minibatches); with Adam, whose update is per parameter,
that is exactly K separate critics with K separate optimisers. :func:`fit_q` trains them and
scores them at a list of update counts (one run passes through every smaller budget, since
nothing in it depends on the total).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence

import torch
from torch import nn

from benchmarks.prediction.truth import sample_actions

__all__ = ["GroupedMLP", "fit_q", "seconds_per_update"]


class GroupedMLP(nn.Module):
    """K independent ReLU MLPs ``in_features -> hidden -> 1`` evaluated together.

    ``forward(x)`` maps ``[B, in_features]`` to ``[B, K]``: column k is MLP k's output. Each
    layer is initialised like :class:`torch.nn.Linear` (U(−1/√fan_in, 1/√fan_in)).

    Example:
        >>> _ = torch.manual_seed(0)
        >>> critics = GroupedMLP(3, in_features=4, hidden_sizes=(8, 8))
        >>> x = torch.randn(5, 4)
        >>> critics(x).shape
        torch.Size([5, 3])
        >>> w, b = critics.weights, critics.biases  # MLP 1 by hand:
        >>> h = torch.relu(x @ w[0][1] + b[0][1]); h = torch.relu(h @ w[1][1] + b[1][1])
        >>> torch.allclose(critics(x)[:, 1], (h @ w[2][1] + b[2][1])[:, 0], atol=1e-6)
        True
    """

    def __init__(
        self, num_critics: int, in_features: int, hidden_sizes: Sequence[int] = (256, 256)
    ):
        super().__init__()
        if not (isinstance(num_critics, int) and num_critics >= 1):
            raise ValueError(f"num_critics must be an integer >= 1, got {num_critics!r}")
        sizes = [in_features, *hidden_sizes, 1]
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(torch.empty(num_critics, fan_in, fan_out)))
            self.biases.append(nn.Parameter(torch.empty(num_critics, 1, fan_out)))
            nn.init.uniform_(self.weights[-1], -bound, bound)
            nn.init.uniform_(self.biases[-1], -bound, bound)
        self.num_critics = num_critics

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.expand(self.num_critics, *x.shape)  # [K, B, in]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.relu(h)
        return h.squeeze(-1).transpose(0, 1)  # [B, K]


def fit_q(
    critic: nn.Module,
    actor,
    data,
    rewards: torch.Tensor,
    gamma: float,
    *,
    milestones: Sequence[int],
    evaluate: Callable[[nn.Module], object] | None = None,
    batch_size: int = 256,
    lr: float = 3e-4,
    tau: float = 0.005,
    seed: int = 0,
) -> tuple[dict, dict]:
    """Fitted Q-evaluation of ``actor`` for the reward columns ``rewards`` ``[N, K]`` of the
    transitions ``data`` (``observation``, ``action``, ``("next", "observation")``,
    ``("next", "terminated")``), up to the largest of ``milestones`` updates.

    ``critic`` maps ``[B, obs_dim + act_dim]`` to ``[B, K]`` (a :class:`GroupedMLP` of K
    critics, or one network with K heads). At each milestone ``evaluate(critic)`` is called
    (under ``no_grad``, outside the timed training).

    Returns ``({milestone: evaluate's result}, {milestone: training seconds up to it})``.
    """
    milestones = sorted({int(m) for m in milestones})
    if not milestones or milestones[0] < 0:
        raise ValueError(f"milestones must be update counts >= 0, got {milestones!r}")
    obs, act = data["observation"], data["action"]
    next_obs = data["next", "observation"]
    live = 1.0 - data["next", "terminated"].reshape(-1, 1).float()
    if rewards.shape[0] != obs.shape[0] or rewards.ndim != 2:
        raise ValueError(
            f"rewards must be [N transitions, K] with N = {obs.shape[0]}, got {list(rewards.shape)}"
        )
    target = _frozen_copy(critic)
    optim = torch.optim.Adam(critic.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    results, elapsed, seconds, done = {}, {}, 0.0, 0
    for milestone in milestones:
        t0 = time.perf_counter()
        for _ in range(milestone - done):
            idx = torch.randint(len(obs), (batch_size,), generator=g)
            with torch.no_grad():
                a_next = sample_actions(actor, next_obs[idx])
                q_next = target(torch.cat([next_obs[idx], a_next], -1))
                y = rewards[idx] + gamma * live[idx] * q_next
            q = critic(torch.cat([obs[idx], act[idx]], -1))
            loss = (q - y).pow(2).mean(0).sum()  # each critic: its own mean squared error
            optim.zero_grad(set_to_none=True)
            loss.backward()
            optim.step()
            with torch.no_grad():
                torch._foreach_lerp_(list(target.parameters()), list(critic.parameters()), tau)
        seconds += time.perf_counter() - t0
        elapsed[milestone], done = seconds, milestone
        if evaluate is not None:
            with torch.no_grad():
                results[milestone] = evaluate(critic)
    return results, elapsed


def _frozen_copy(module: nn.Module) -> nn.Module:
    clone = copy.deepcopy(module)
    for p in clone.parameters():
        p.requires_grad_(False)
    return clone


def seconds_per_update(
    make_critic: Callable[[], nn.Module], actor, data, rewards, gamma, updates: int = 200, **options
) -> float:
    """Seconds one update of ``make_critic()`` costs under :func:`fit_q` (``options``: its
    keyword arguments; ``updates`` timed after 20 untimed ones): the unit the benchmark's
    critic budgets are counted in."""
    critic = make_critic()
    fit_q(critic, actor, data, rewards, gamma, milestones=[20], **options)
    _, elapsed = fit_q(critic, actor, data, rewards, gamma, milestones=[updates], **options)
    return elapsed[updates] / updates
