"""SAC + γ-MVE (Janner et al. 2020, Algorithm 3) on Gymnasium/MuJoCo with TorchRL.

    python recipes/sac_gmve.py                          # Pendulum, ~10 min on 2 CPU cores
    python recipes/sac_gmve.py env=reacher gmve.reward=learned gmve.horizon=3 seed=2
    python recipes/sac_gmve.py +preset=mve              # MVE baseline (γ = 0, Gaussian model)
    python recipes/sac_gmve.py resume=true              # continue a killed run

Each iteration collects ``collector.frames_per_batch`` steps into the replay buffer; each
gradient step (:func:`common.update`) trains the γ-model by generative TD (on-policy: a' from
the current actor), then SAC's critics on γ-MVE targets, actor and α, then the targets.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import report, train, update  # noqa: E402

__all__ = ["main", "update"]


@hydra.main(config_path="config", config_name="sac_gmve", version_base="1.3")
def main(cfg: DictConfig) -> None:
    report(train(cfg))


if __name__ == "__main__":
    main()
