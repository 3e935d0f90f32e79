"""Batched torch re-implementations of the classic-control simulators (Pendulum, MountainCar,
continuous Acrobot): exact steps for an oracle γ-model, many states at once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["DYNAMICS", "BatchedDynamics"]


@dataclass(frozen=True)
class BatchedDynamics:
    """One simulator as pure batched tensor functions (float64 states, any batch dims).

    * ``state_from_observation(obs [*B, D]) -> state [*B, S]``
    * ``observation(state) -> obs [*B, D]``
    * ``step(state, action [*B, A]) -> (next_state, terminated [*B] bool)``: Gymnasium's step
      for the same state and action (tested equal to it), actions clipped as Gymnasium clips.
    """

    name: str
    observation_dim: int
    action_dim: int
    state_from_observation: object
    observation: object
    step: object


# ------------------------------------------------------------------------------ Pendulum-v1
def _pendulum_state(obs):
    return torch.stack([torch.atan2(obs[..., 1], obs[..., 0]), obs[..., 2]], -1)


def _pendulum_obs(state):
    th, thdot = state[..., 0], state[..., 1]
    return torch.stack([th.cos(), th.sin(), thdot], -1)


def _pendulum_step(state, action):
    g, m, length, dt, max_speed, max_torque = 10.0, 1.0, 1.0, 0.05, 8.0, 2.0
    th, thdot = state[..., 0], state[..., 1]
    u = action[..., 0].clamp(-max_torque, max_torque)
    newthdot = thdot + (3 * g / (2 * length) * th.sin() + 3.0 / (m * length**2) * u) * dt
    newthdot = newthdot.clamp(-max_speed, max_speed)
    newth = th + newthdot * dt
    return torch.stack([newth, newthdot], -1), torch.zeros_like(th, dtype=torch.bool)


# ------------------------------------------------------------------ MountainCarContinuous-v0
def _mountaincar_step(state, action):
    power, max_speed, min_pos, max_pos = 0.0015, 0.07, -1.2, 0.6
    goal_position, goal_velocity = 0.45, 0.0
    position, velocity = state[..., 0], state[..., 1]
    force = action[..., 0].clamp(-1.0, 1.0)
    velocity = velocity + force * power - 0.0025 * torch.cos(3 * position)
    velocity = velocity.clamp(-max_speed, max_speed)
    position = (position + velocity).clamp(min_pos, max_pos)
    velocity = torch.where((position == min_pos) & (velocity < 0), 0.0, velocity)
    terminated = (position >= goal_position) & (velocity >= goal_velocity)
    return torch.stack([position, velocity], -1), terminated


# ------------------------------------------------------------ continuous Acrobot (ours)
_ACRO_DT, _ACRO_MAX_VEL_1, _ACRO_MAX_VEL_2 = 0.2, 4 * math.pi, 9 * math.pi


def _acrobot_state(obs):
    return torch.stack(
        [
            torch.atan2(obs[..., 1], obs[..., 0]),
            torch.atan2(obs[..., 3], obs[..., 2]),
            obs[..., 4],
            obs[..., 5],
        ],
        -1,
    )


def _acrobot_obs(state):
    t1, t2 = state[..., 0], state[..., 1]
    return torch.stack([t1.cos(), t1.sin(), t2.cos(), t2.sin(), state[..., 2], state[..., 3]], -1)


def _acrobot_dsdt(s, a):
    # Gymnasium's AcrobotEnv._dsdt, "book" dynamics, unit masses/lengths/inertia
    m1 = m2 = l1 = 1.0
    lc1 = lc2 = 0.5
    i1 = i2 = 1.0
    g = 9.8
    theta1, theta2, dtheta1, dtheta2 = s.unbind(-1)
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * theta2.cos()) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * theta2.cos()) + i2
    phi2 = m2 * lc2 * g * torch.cos(theta1 + theta2 - math.pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * theta2.sin()
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * g * torch.cos(theta1 - math.pi / 2)
        + phi2
    )
    ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * theta2.sin() - phi2) / (
        m2 * lc2**2 + i2 - d2**2 / d1
    )
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return torch.stack([dtheta1, dtheta2, ddtheta1, ddtheta2], -1)


def _wrap(x, low, high):
    # Gymnasium's wrap (repeated ±(high - low) until inside), for any number of turns
    diff = high - low
    x = torch.where(x > high, x - diff * torch.ceil((x - high) / diff), x)
    return torch.where(x < low, x + diff * torch.ceil((low - x) / diff), x)


def _acrobot_step(state, action):
    a = action[..., 0].clamp(-1.0, 1.0)
    dt, dt2 = _ACRO_DT, _ACRO_DT / 2.0
    k1 = _acrobot_dsdt(state, a)
    k2 = _acrobot_dsdt(state + dt2 * k1, a)
    k3 = _acrobot_dsdt(state + dt2 * k2, a)
    k4 = _acrobot_dsdt(state + dt * k3, a)
    ns = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    ns = torch.stack(
        [
            _wrap(ns[..., 0], -math.pi, math.pi),
            _wrap(ns[..., 1], -math.pi, math.pi),
            ns[..., 2].clamp(-_ACRO_MAX_VEL_1, _ACRO_MAX_VEL_1),
            ns[..., 3].clamp(-_ACRO_MAX_VEL_2, _ACRO_MAX_VEL_2),
        ],
        -1,
    )
    return ns, torch.zeros_like(a, dtype=torch.bool)


DYNAMICS: dict[str, BatchedDynamics] = {
    d.name: d
    for d in [
        BatchedDynamics("pendulum", 3, 1, _pendulum_state, _pendulum_obs, _pendulum_step),
        BatchedDynamics(
            "mountaincar", 2, 1, lambda o: o.clone(), lambda s: s.clone(), _mountaincar_step
        ),
        BatchedDynamics("acrobot", 6, 1, _acrobot_state, _acrobot_obs, _acrobot_step),
    ]
}
