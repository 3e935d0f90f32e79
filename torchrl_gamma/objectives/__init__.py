"""TorchRL losses for γ-models."""

from torchrl_gamma.objectives.gamma_loss import GammaModelLoss
from torchrl_gamma.objectives.sac_loss import LazyTD0SACLoss
from torchrl_gamma.objectives.schedule import DiscountSchedule
from torchrl_gamma.objectives.trainer import GammaModelTrainer

__all__ = ["DiscountSchedule", "GammaModelLoss", "GammaModelTrainer", "LazyTD0SACLoss"]
