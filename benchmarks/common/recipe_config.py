"""The recipe's hydra configuration (``recipes/config/``), composed the way the recipe's own
command line composes it: every benchmark that runs or rebuilds a recipe starts here."""

from __future__ import annotations

from collections.abc import Iterable

from benchmarks import ROOT

CONFIG_DIR = ROOT / "recipes" / "config"


def recipe_config(name: str, overrides: Iterable[str] = ()):
    """``recipes/config/<name>.yaml`` (``"sac"`` or ``"sac_gmve"``) with hydra ``overrides``.

    Example:
        >>> recipe_config("sac", ["env=acrobot"]).env.name
        'acrobot'
    """
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(name, overrides=list(overrides))
