"""n-step SAC targets (``optim.nstep``) through TorchRL's ``MultiStepTransform``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import MultiStepTransform
from torchrl.objectives import SACLoss

__all__ = [
    "NSTEP_TERMINATED",
    "NStepTransform",
    "ONE_STEP_NEXT_OBSERVATION",
    "ONE_STEP_REWARD",
    "make_replay_buffer",
    "use_nstep_targets",
    "use_one_step_pairs",
]

# ("next", NSTEP_TERMINATED): whether the window of a stored transition ends in a terminal state
NSTEP_TERMINATED = "nstep_terminated"
# the transition's own one-step successor s_{t+1}, kept at the root (MultiStepTransform moves
# every ("next", ...) entry but the reward and done flags to the window's end)
ONE_STEP_NEXT_OBSERVATION = "one_step_next_observation"
# the transition's own reward r_t: MultiStepTransform keeps it there
ONE_STEP_REWARD = ("next", "original_reward")


class NStepTransform(MultiStepTransform):
    r"""TorchRL's ``MultiStepTransform`` that also says whether each window ends in a
    terminal state.

    On :meth:`~torchrl.data.ReplayBuffer.extend` every transition t becomes its n-step window:
    ``("next", "reward")`` = Σ_{k<m} γ̃^k r_{t+k}, ``("next", "observation")`` = s_{t+m} and
    ``steps_to_next_obs`` = m, where m ≤ n stops at the first done (terminated or truncated)
    transition; TorchRL's TD estimators then bootstrap with γ̃^m. ``MultiStepTransform`` leaves
    ``("next", "terminated")`` as transition t's own flag, so a window reaching a terminal
    state later would still bootstrap on it; this transform carries the flag of the window's
    last transition as ``("next", NSTEP_TERMINATED)``, which :func:`use_nstep_targets` makes
    the loss read. The target is therefore

    .. math:: y_t = \sum_{k<m} \tilde\gamma^k r_{t+k} + \tilde\gamma^m (1 - d_{t+m-1}) V(s_{t+m})

    The one-step pair stays beside the window: ``ONE_STEP_NEXT_OBSERVATION`` holds s_{t+1},
    ``ONE_STEP_REWARD`` r_t and ``("next", "terminated")`` t's own flag, which is what a
    γ-model and a reward model train on (:func:`use_one_step_pairs`).

    The transform holds the last n transitions of the stream between two ``extend`` calls
    (their windows are not complete yet); they are not part of a checkpoint, so a resumed run
    loses at most n - 1 transitions at the resume point.

    Args:
        n_steps: n >= 2.
        gamma: γ̃, the value discount.
    """

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(("next", NSTEP_TERMINATED), tensordict.get(("next", "terminated")).clone())
        next_obs = tensordict.get(("next", "observation"), None)
        if next_obs is not None:
            tensordict.set(ONE_STEP_NEXT_OBSERVATION, next_obs.clone())
        return super()._inv_call(tensordict)


def make_replay_buffer(
    size: int,
    batch_size: int,
    *,
    device: torch.device | str = "cpu",
    nstep: int = 1,
    gamma: float = 0.99,
) -> ReplayBuffer:
    """The recipe's replay buffer: ``size`` transitions on ``device``, sampled ``batch_size``
    at a time; with ``nstep`` > 1 it stores n-step windows (:class:`NStepTransform`)."""
    if not (isinstance(nstep, int) and nstep >= 1):
        raise ValueError(f"nstep must be an integer >= 1, got {nstep!r}")
    transform = NStepTransform(n_steps=nstep, gamma=gamma) if nstep > 1 else None
    return ReplayBuffer(
        storage=LazyTensorStorage(size, device=device), batch_size=batch_size, transform=transform
    )


def use_nstep_targets(sac_loss: SACLoss) -> None:
    """Make ``sac_loss``'s critics bootstrap through n-step windows: its value estimator reads
    whether a window ends in a terminal state from ``("next", NSTEP_TERMINATED)``."""
    sac_loss.set_keys(terminated=NSTEP_TERMINATED)


def use_one_step_pairs(gamma_loss=None, reward_loss=None) -> None:
    """Make a :class:`~torchrl_gamma.GammaModelLoss` and a reward model's loss train on the
    one-step pairs an n-step buffer keeps beside its windows (:class:`NStepTransform`): the
    γ-model on (s_t, a_t, s_{t+1}) and t's own termination, the reward model on r_t. The
    critics' targets still read the windows: with γ-MVE,
    y_t = Σ_{k<m} γ̃^k r_{t+k} + γ̃^m (1 − d) V̂_γ-MVE(s_{t+m})."""
    if gamma_loss is not None:
        gamma_loss.set_keys(next_observation=ONE_STEP_NEXT_OBSERVATION)
    if reward_loss is not None:
        reward_loss.set_keys(reward=ONE_STEP_REWARD)
