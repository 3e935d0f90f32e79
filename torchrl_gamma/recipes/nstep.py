"""n-step SAC targets (``optim.nstep``) through TorchRL's ``MultiStepTransform``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import MultiStepTransform
from torchrl.objectives import SACLoss

__all__ = ["NSTEP_TERMINATED", "NStepTransform", "make_replay_buffer", "use_nstep_targets"]

# ("next", NSTEP_TERMINATED): whether the window of a stored transition ends in a terminal state
NSTEP_TERMINATED = "nstep_terminated"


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

    The transform holds the last n transitions of the stream between two ``extend`` calls
    (their windows are not complete yet); they are not part of a checkpoint, so a resumed run
    loses at most n - 1 transitions at the resume point.

    Args:
        n_steps: n >= 2.
        gamma: γ̃, the value discount.
    """

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(("next", NSTEP_TERMINATED), tensordict.get(("next", "terminated")).clone())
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
