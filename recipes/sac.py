"""The SAC baseline: the loop of ``recipes/sac_gmve.py`` with TD(0) value targets, no γ-model.

    python recipes/sac.py                 # same defaults and code; only the value target differs
    python -m recipes.sac                 # the same, as a module of the checkout's root

``recipes/config/sac.yaml`` is ``sac_gmve.yaml`` with ``value_target: td0``.
"""

from __future__ import annotations

import hydra

from torchrl_gamma.recipes.cli import report, run_or_exit

if __package__:  # python -m recipes.sac, or imported as recipes.sac
    from .sac_gmve import train
else:  # python recipes/sac.py: Python puts the script's folder, recipes/, first on sys.path
    from sac_gmve import train


@hydra.main(config_path="config", config_name="sac", version_base="1.3")
def main(cfg) -> None:
    report(run_or_exit(train, cfg))


if __name__ == "__main__":
    main()
