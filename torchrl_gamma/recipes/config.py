"""The recipes' configuration: checked once, before anything is built.

The recipes (``recipes/sac_gmve.py``, ``recipes/sac.py``) read their settings with hydra; this
module takes the result as any nested mapping with attribute access (hydra's ``DictConfig``, or
a ``types.SimpleNamespace``), so that it needs no hydra itself. Fields and their meaning:
``recipes/config/sac_gmve.yaml`` and ``docs/recipes.md``.
"""

from __future__ import annotations

import random
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
import torch

from torchrl_gamma._checks import (
    check_discounts,
    check_gamma,
    check_nonneg_int,
    check_positive_int,
)
from torchrl_gamma.envs import ENVIRONMENTS
from torchrl_gamma.functional.gmve import CONVENTIONS
from torchrl_gamma.functional.horizon_weights import resolve_combiner
from torchrl_gamma.objectives.schedule import DiscountSchedule
from torchrl_gamma.validation import DYNAMICS

__all__ = [
    "CRITIC_LOSSES",
    "FINGERPRINT_KEYS",
    "GAMMA_MODEL_TYPES",
    "ConfigError",
    "fingerprint",
    "horizon_weighting",
    "resolve_device",
    "seed_everything",
    "validate_config",
]

GAMMA_MODEL_TYPES = ("flow", "gan", "gaussian", "flow_matching", "simulator")
# the critic's regression loss (TorchRL's SACLoss ``loss_function``): l2 is the paper's
# ½(Q - y)², whose minimiser is the mean of the target; smooth_l1 (Huber, δ = 1; TorchRL's
# default) has a gradient of ±1 once |Q - y| > 1 and so regresses towards the target's median
CRITIC_LOSSES = ("l2", "smooth_l1", "l1")
# Config sections whose change makes a checkpoint unusable (network shapes, what is trained).
FINGERPRINT_KEYS = ("env", "value_target", "network", "gamma_model", "gmve", "replay_buffer")


class ConfigError(ValueError):
    """An impossible configuration, caught before training starts."""


@contextmanager
def _setting(key: str, fix: str) -> Iterator[None]:
    """The library's own check of the setting ``key`` (a ``ValueError``) as a one-line
    :class:`ConfigError` that names ``key`` and the override ``fix`` (``key=value``).

    Example:
        >>> with _setting("gmve.horizon", "gmve.horizon=1"):
        ...     check_nonneg_int(-1, "gmve.horizon")
        Traceback (most recent call last):
        ...
        torchrl_gamma.recipes.config.ConfigError: gmve.horizon must be >= 0, got -1 (e.g. gmve.horizon=1)
    """
    try:
        yield
    except ConfigError:
        raise
    except ValueError as err:
        message = str(err)
        if not message.startswith(key):
            message = f"{key}: {message}"
        raise ConfigError(f"{message} (e.g. {fix})") from None


def horizon_weighting(weighting):
    """``gmve.horizon_weighting`` as the estimator takes it: a name, or a plain list of numbers
    (the command line's ``[w0,w1]`` arrives as a config list).

    Example:
        >>> horizon_weighting("mean"), horizon_weighting((0.75, 0.25))
        ('mean', [0.75, 0.25])
    """
    if isinstance(weighting, str) or not isinstance(weighting, Sequence | Mapping):
        return weighting
    return list(weighting)


def validate_config(cfg) -> None:
    """Fail fast, with the fix, on settings that cannot work.

    Raises:
        ConfigError: what was given, what is expected, and the override that fixes it.
    """
    if cfg.env.name not in ENVIRONMENTS:
        raise ConfigError(
            f"unknown env {cfg.env.name!r}; available: {sorted(ENVIRONMENTS)} (e.g. env=pendulum)"
        )
    try:
        ENVIRONMENTS[cfg.env.name].check_installed()
    except gym.error.DependencyNotInstalled as err:
        others = ", ".join(sorted(n for n, spec in ENVIRONMENTS.items() if spec.requires is None))
        raise ConfigError(f"env={cfg.env.name}: {err} (or an env without it: {others})") from None
    if cfg.value_target not in ("gmve", "td0"):
        raise ConfigError(f"value_target must be 'gmve' or 'td0', got {cfg.value_target!r}")
    if cfg.device not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda but no CUDA device is available; use device=auto or cpu")
    _check_collector(cfg.collector)
    if cfg.optim.utd_ratio <= 0:
        raise ConfigError(f"optim.utd_ratio must be > 0, got {cfg.optim.utd_ratio}")
    with _setting("optim.gamma", "optim.gamma=0.99"):
        check_gamma(cfg.optim.gamma, "optim.gamma")
    _check_nstep(cfg)
    if cfg.optim.loss_function not in CRITIC_LOSSES:
        raise ConfigError(
            f"optim.loss_function must be one of {list(CRITIC_LOSSES)}, got "
            f"{cfg.optim.loss_function!r} (l2: the paper's ½(Q - y)²)"
        )
    if cfg.logger.backend not in ("wandb", "csv", "tensorboard"):
        raise ConfigError(
            f"logger.backend must be wandb, csv or tensorboard, got {cfg.logger.backend!r}"
        )
    if cfg.value_target == "gmve":
        _check_gmve(cfg)


def _check_nstep(cfg) -> None:
    n = cfg.optim.nstep
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise ConfigError(f"optim.nstep must be an integer >= 1, got {n!r}")
    if n > 1 and (cfg.collector.num_workers > 1 or cfg.collector.backend != "local"):
        raise ConfigError(
            f"optim.nstep={n} needs one local collector worker (collector.num_workers=1, "
            "collector.backend=local): n-step windows follow one trajectory stream"
        )


def fingerprint(cfg: Mapping) -> dict:
    """What a checkpoint must have been written with to be resumed under ``cfg`` (a plain,
    resolved mapping): the sections that shape the networks and the replay data, and
    ``optim.nstep`` when it is not 1 (n-step windows change what the buffer holds)."""
    found = {k: cfg[k] for k in FINGERPRINT_KEYS}
    if cfg["optim"].get("nstep", 1) != 1:
        found["nstep"] = cfg["optim"]["nstep"]
    return found


def _check_collector(c) -> None:
    if not 0 <= c.init_random_frames < c.total_frames:
        raise ConfigError(
            f"collector.init_random_frames ({c.init_random_frames}) must be >= 0 and below "
            f"collector.total_frames ({c.total_frames}), or no update would ever run"
        )
    if c.frames_per_batch < 1 or c.num_workers < 1:
        raise ConfigError("collector.frames_per_batch and collector.num_workers must be >= 1")
    if c.backend not in ("local", "ray"):
        raise ConfigError(f"collector.backend must be 'local' or 'ray', got {c.backend!r}")
    if c.frames_per_batch % c.num_workers:
        raise ConfigError(
            f"collector.frames_per_batch ({c.frames_per_batch}) must be a multiple of "
            f"collector.num_workers ({c.num_workers})"
        )


def _check_gmve(cfg) -> None:
    gv, gm = cfg.gmve, cfg.gamma_model
    with _setting("gmve.model_gamma, optim.gamma", "gmve.model_gamma=0.8 optim.gamma=0.99"):
        g, _ = check_discounts(gv.model_gamma, cfg.optim.gamma)
    fix = f"gamma_model.burn_in_model_gamma={g}"
    with _setting("gamma_model.burn_in_model_gamma", fix):  # the schedule's own rule
        DiscountSchedule.check(gm.burn_in_model_gamma, g, 0, 0)
    if gv.reward not in ("analytic", "learned"):
        raise ConfigError(f"gmve.reward must be analytic or learned, got {gv.reward!r}")
    if gv.reward == "analytic" and ENVIRONMENTS[cfg.env.name].analytic_reward is None:
        raise ConfigError(
            f"env {cfg.env.name!r} has no analytic reward module; use gmve.reward=learned"
        )
    if gv.reward_convention not in CONVENTIONS:
        raise ConfigError(
            f"gmve.reward_convention must be one of {list(CONVENTIONS)}, got "
            f"{gv.reward_convention!r} (e.g. gmve.reward_convention=departure)"
        )
    if gv.reward_convention == "arrival" and gv.reward == "analytic":
        raise ConfigError(
            "the environments' analytic rewards are departure-convention (r(s_t, a_t)); "
            "gmve.reward_convention=arrival would read them wrongly"
        )
    if gm.type not in GAMMA_MODEL_TYPES:
        raise ConfigError(
            f"gamma_model.type must be one of {GAMMA_MODEL_TYPES} (config group "
            f"gamma_model=...), got {gm.type!r}"
        )
    if gm.type != "simulator":  # a trained γ-model: its loss's samples and its γ schedule
        with _setting("gamma_model.num_samples", "gamma_model.num_samples=1"):
            check_positive_int(gm.num_samples, "gamma_model.num_samples")
        for key in ("burn_in_steps", "ramp_steps"):
            with _setting(f"gamma_model.{key}", f"gamma_model.{key}=1000"):
                check_nonneg_int(gm[key], f"gamma_model.{key}")
    for key in ("warmup_updates", "switch_on_updates"):
        with _setting(f"gmve.{key}", f"gmve.{key}=0"):
            check_nonneg_int(gv[key], f"gmve.{key}")
    with _setting("gmve.horizon", "gmve.horizon=1"):
        check_nonneg_int(gv.horizon, "gmve.horizon")
    with _setting("gmve.num_samples", "gmve.num_samples=4"):
        check_positive_int(gv.num_samples, "gmve.num_samples")
    weighting = horizon_weighting(gv.horizon_weighting)
    fix = "gmve.horizon_weighting=mean, or gmve.horizon_weighting=[0.5,0.5] at gmve.horizon=1"
    with _setting("gmve.horizon_weighting", fix):  # the weighting itself, against H
        resolve_combiner(weighting, gv.horizon)
    with _setting("gmve.horizon_weighting", "gmve.num_samples=4"):  # the rollouts M it needs
        resolve_combiner(weighting, gv.horizon, gv.num_samples)
    oracle_users = {
        "gmve.oracle_diagnostic": cfg.gmve.oracle_diagnostic,
        "gamma_model=simulator": cfg.gamma_model.type == "simulator",
    }
    for setting, used in oracle_users.items():
        if used and cfg.env.name not in DYNAMICS:
            raise ConfigError(
                f"{setting} needs a batched simulator of the env; env "
                f"{cfg.env.name!r} has none (available: {sorted(DYNAMICS)})"
            )


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when present, else CPU; ``cpu`` / ``cuda`` as given."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's legacy and torch's generators."""
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds legacy-RNG users (some envs)
    torch.manual_seed(seed)
