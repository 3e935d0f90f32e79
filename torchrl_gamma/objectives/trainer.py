"""`GammaModelTrainer`: one γ-model update — loss, optimiser(s), target update, schedule."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_gamma.objectives.gamma_loss import GAN_OBJECTIVES, GammaModelLoss
from torchrl_gamma.objectives.schedule import DiscountSchedule
from torchrl_gamma.objectives.updates import ForeachSoftUpdate, make_adam

__all__ = ["GammaModelTrainer"]


class GammaModelTrainer:
    r"""Performs generative-TD updates of a :class:`GammaModelLoss`'s γ-model.

    Each :meth:`step` runs, in this order: the discount schedule (if any) sets γ; the loss is
    evaluated; Adam steps the γ-model (for GAN objectives: the generator on
    ``loss_gamma_model`` and the discriminator on ``loss_discriminator``, each with its own
    optimiser — the loss keeps their gradients apart); TorchRL's ``SoftUpdate`` (as
    :class:`~torchrl_gamma.objectives.updates.ForeachSoftUpdate`, one multi-tensor kernel)
    moves the target copy by τ. Adam is the fused kernel (:func:`make_adam`). Paper settings
    (Tables 1–2): lr 1e-4, τ 5e-3.

    Args:
        loss: the :class:`GammaModelLoss`.
        lr: learning rate of the γ-model (generator).
        discriminator_lr: learning rate of the discriminator (GAN; default ``lr``).
        betas: Adam betas (GANs usually want ``(0.5, 0.9)``).
        tau: Polyak rate of the target network.
        schedule: an optional :class:`DiscountSchedule` driving ``loss.model_gamma``.
        grad_clip: optional max gradient norm.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_gamma import FlowGammaModel, GammaModelLoss
        >>> model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,))
        >>> actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
        >>> trainer = GammaModelTrainer(GammaModelLoss(model, actor_network=actor, model_gamma=0.5))
        >>> td = TensorDict({"observation": torch.randn(8, 3), "action": torch.randn(8, 1),
        ...                  ("next", "observation"): torch.randn(8, 3),
        ...                  ("next", "terminated"): torch.zeros(8, 1, dtype=torch.bool)}, [8])
        >>> out = trainer.step(td)
        >>> out["loss_gamma_model"].requires_grad, trainer.num_updates
        (False, 1)
    """

    def __init__(
        self,
        loss: GammaModelLoss,
        *,
        lr: float = 1e-3,
        discriminator_lr: float | None = None,
        betas: tuple[float, float] = (0.9, 0.999),
        tau: float = 5e-3,
        schedule: DiscountSchedule | None = None,
        grad_clip: float | None = None,
    ) -> None:
        if not isinstance(loss, GammaModelLoss):
            raise ValueError(f"loss must be a GammaModelLoss, got {type(loss).__name__}")
        if not 0 < tau <= 1:
            raise ValueError(f"tau must be in (0, 1], got {tau!r}")
        self.loss = loss
        self.gan = loss.objective in GAN_OBJECTIVES
        model = loss.gamma_model
        if self.gan:
            generator = list(model.generator_parameters())
            self.optimizer = make_adam(generator, lr=lr, betas=betas)
            self.discriminator_optimizer = make_adam(
                model.discriminator.parameters(),
                lr=lr if discriminator_lr is None else discriminator_lr,
                betas=betas,
            )
        else:
            self.optimizer = make_adam(loss.parameters(), lr=lr, betas=betas)
            self.discriminator_optimizer = None
        self.target_updater = ForeachSoftUpdate(loss, tau=tau)
        self.schedule = schedule
        self.grad_clip = grad_clip
        self.num_updates = 0

    def _optimizers(self):
        return [o for o in (self.optimizer, self.discriminator_optimizer) if o is not None]

    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One update on a transition batch; returns the loss outputs, detached."""
        if self.schedule is not None:
            self.schedule.step()
        out = self.loss(tensordict)
        total = out["loss_gamma_model"]
        if self.gan:
            total = total + out["loss_discriminator"]
        for opt in self._optimizers():
            opt.zero_grad(set_to_none=True)
        total.backward()
        if self.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.grad_clip)
        for opt in self._optimizers():
            opt.step()
        self.target_updater.step()
        self.num_updates += 1
        return out.detach()

    def state_dict(self) -> dict:
        """Optimiser(s), schedule and update count (the loss's own state_dict holds the model,
        its target copy and γ)."""
        return {
            "optimizer": self.optimizer.state_dict(),
            "discriminator_optimizer": (
                None
                if self.discriminator_optimizer is None
                else self.discriminator_optimizer.state_dict()
            ),
            "schedule": None if self.schedule is None else self.schedule.state_dict(),
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        if self.discriminator_optimizer is not None:
            self.discriminator_optimizer.load_state_dict(state["discriminator_optimizer"])
        if self.schedule is not None and state.get("schedule") is not None:
            self.schedule.load_state_dict(state["schedule"])
        self.num_updates = int(state["num_updates"])
