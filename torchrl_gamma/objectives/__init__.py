"""TorchRL losses for γ-models."""

from torchrl_gamma.objectives.gamma_loss import GammaModelLoss
from torchrl_gamma.objectives.schedule import DiscountSchedule

__all__ = ["DiscountSchedule", "GammaModelLoss"]
