"""The SAC baseline: ``recipes/sac_gmve.py`` with TD(0) value targets and no γ-model.

python recipes/sac.py                 # same defaults, same code, only the value target differs
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import report, train, update  # noqa: E402

__all__ = ["main", "update"]


@hydra.main(config_path="config", config_name="sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    report(train(cfg))


if __name__ == "__main__":
    main()
