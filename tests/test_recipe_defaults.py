"""One default per setting: each recipe config value that sets a class parameter equals that
parameter's default, except for the deliberate overrides of :data:`OVERRIDES` (each with its
reason). Changing a YAML value or a class default without the other fails here.

Where a key goes is :func:`targets` (read off ``torchrl_gamma/recipes/builders.py`` and the
update step of ``recipes/sac_gmve.py``); :func:`test_the_mapping_is_what_the_recipe_passes`
checks it against what the recipe really passes."""

from __future__ import annotations

import functools
import inspect
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives import SACLoss

import recipes.sac_gmve as recipe
from torchrl_gamma.envs import make_env
from torchrl_gamma.functional import td0_weight_schedule
from torchrl_gamma.modules import FlowGammaModel, RewardModel
from torchrl_gamma.objectives import DiscountSchedule, GammaModelLoss, GammaModelTrainer
from torchrl_gamma.recipes.builders import (
    GAMMA_MODEL_CLASSES,
    GAMMA_MODEL_KEYS,
    build_parts,
    make_gamma_model,
    make_sac,
)
from torchrl_gamma.recipes.oracle import oracle_diagnostic
from torchrl_gamma.value import GammaMVEEstimator

CONFIG_DIR = Path(__file__).resolve().parents[1] / "recipes" / "config"
GROUPS = ("flow", "flow_matching", "gan", "gaussian")  # gamma_model=...; flow is the default
FROM_SAC_LOSS = GammaMVEEstimator.from_sac_loss
REQUIRED = "(required: no default)"

# (gamma_model group, config key) -> why the recipe does not use the class default
OVERRIDES = {
    ("flow_matching", "gamma_model.objective"): (
        "a flow-matching γ-model has no density for mle: it trains by TD²-CFM (td2_cfm)"
    ),
    ("gan", "gamma_model.objective"): (
        "a GAN has no density for mle: it trains adversarially (lsgan, least squares)"
    ),
    ("gan", "gamma_model.num_samples"): (
        "32 target samples per (s, a): the paper's 512 (the GAN objectives' default) are slow "
        "on a CPU"
    ),
    ("gan", "gamma_model.lr"): (
        "adversarial training at 1e-4, a tenth of the density models' rate (with the GAN's "
        "Adam betas (0.5, 0.9), builders.make_gamma_trainer)"
    ),
    ("gaussian", "gamma_model.burn_in_model_gamma"): (
        "a single-step model (γ = 0 for MVE) needs no burn-in at a shorter horizon"
    ),
    ("gaussian", "gamma_model.burn_in_steps"): "a single-step model needs no burn-in",
    ("gaussian", "gamma_model.ramp_steps"): "a single-step model needs no burn-in",
}

# keys that set no class parameter with a default of its own: the recipe's switches and sizes
RECIPE_ONLY = {
    "gamma_model.type": "picks the class (builders.GAMMA_MODEL_CLASSES)",
    "gamma_model.batch_size": "the γ-model's replay batch (recipes/sac_gmve.py, update)",
    "gmve.reward": "which reward module builders uses: analytic or a learned RewardModel",
    "gmve.reward_lr": "the learned reward model's Adam rate",
    "gmve.clamp_to_observation_spec": "whether builders samples through a ClampedGammaModel",
    "gmve.oracle_diagnostic": "whether builders adds the oracle estimator",
}


def _estimator(param: str) -> list:
    return [(FROM_SAC_LOSS, param), (GammaMVEEstimator, param)]


def targets(group: str) -> dict[str, list[tuple[object, str]]]:
    """Config key -> the (callable, parameter) pairs it sets, for ``gamma_model=group``."""
    model = GAMMA_MODEL_CLASSES[group]
    own = inspect.signature(model).parameters
    return {
        # builders.make_gamma_model: the family's constructor arguments
        **{f"gamma_model.{k}": [(model, k)] for k in GAMMA_MODEL_KEYS if k in own},
        # builders.make_gamma_trainer
        "gamma_model.objective": [(GammaModelLoss, "objective")],
        "gamma_model.sigma": [(GammaModelLoss, "sigma")],
        "gamma_model.num_samples": [(GammaModelLoss, "num_samples")],
        "gamma_model.lr": [(GammaModelTrainer, "lr")],
        "gamma_model.tau": [(GammaModelTrainer, "tau")],
        "gamma_model.burn_in_model_gamma": [(DiscountSchedule, "start")],
        "gamma_model.burn_in_steps": [(DiscountSchedule, "burn_in_steps")],
        "gamma_model.ramp_steps": [(DiscountSchedule, "ramp_steps")],
        # builders.make_estimator (GammaMVEEstimator.from_sac_loss, which builds the estimator)
        "gmve.model_gamma": [
            *_estimator("model_gamma"),
            (GammaModelLoss, "model_gamma"),
            (DiscountSchedule, "end"),
        ],
        "gmve.horizon": _estimator("horizon"),
        "gmve.num_samples": _estimator("num_samples"),
        "gmve.reward_convention": _estimator("reward_convention"),
        "gmve.horizon_weighting": _estimator("horizon_weighting"),
        "optim.gamma": [(GammaMVEEstimator, "gamma")],  # from_sac_loss's None: the SAC loss's
        # recipes/sac_gmve.py, update
        "gmve.warmup_updates": [(td0_weight_schedule, "warmup_updates")],
        "gmve.switch_on_updates": [(td0_weight_schedule, "switch_on_updates")],
        "gmve.oracle_diagnostic_samples": [(oracle_diagnostic, "num_samples")],
        # builders: the learned reward model (gmve.reward=learned) and SAC (TorchRL's SACLoss)
        "network.hidden_sizes": [(RewardModel, "hidden_sizes")],
        "optim.alpha_init": [(SACLoss, "alpha_init")],
        "optim.loss_function": [(SACLoss, "loss_function")],
    }


def compose_group(group: str | None, overrides=()):
    """``sac_gmve`` with ``gamma_model=group`` (``None``: the default)."""
    chosen = [] if group is None else [f"gamma_model={group}"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("sac_gmve", overrides=[*chosen, *overrides])


def _plain(value):
    """Lists (and config lists) as tuples, so that ``[128, 128]`` equals ``(128, 128)``."""
    if OmegaConf.is_config(value):
        value = OmegaConf.to_container(value, resolve=True)
    return tuple(value) if isinstance(value, list | tuple) else value


def _name(target) -> str:
    return target.__qualname__


@functools.cache
def _actor():
    env = make_env("pendulum", seed=0)
    return make_sac(
        env,
        hidden_sizes=[8],
        alpha_init=1.0,
        loss_function="l2",
        gamma=0.99,
        device=torch.device("cpu"),
    )[1]


def class_default(target, param: str, group: str, cfg):
    """``target``'s default for ``param``; ``GammaModelLoss``'s ``num_samples=None`` as the
    loss resolves it for the group's objective (1, or 512 for a GAN objective)."""
    default = inspect.signature(target).parameters[param].default
    if default is inspect.Parameter.empty:
        return REQUIRED
    if (target, param) == (GammaModelLoss, "num_samples") and default is None:
        model = make_gamma_model(group, 3, 1, hidden_sizes=(8,))
        objective = cfg.gamma_model.objective
        loss = GammaModelLoss(model, actor_network=_actor(), model_gamma=0.5, objective=objective)
        return loss.num_samples
    return _plain(default)


def differences(cfg, group: str) -> dict[str, tuple]:
    """Config key -> (its value, {target: default}) where the value is not every default."""
    found = {}
    for key, where in targets(group).items():
        if OmegaConf.select(cfg, key, default=REQUIRED) == REQUIRED:
            continue  # this group has no such key (the class default applies)
        value = _plain(OmegaConf.select(cfg, key))
        defaults = {f"{_name(t)}({p}=)": class_default(t, p, group, cfg) for t, p in where}
        if any(d != value for d in defaults.values() if d != REQUIRED):
            found[key] = (value, defaults)
    return found


def test_the_default_config_is_the_flow_group():
    assert compose_group(None) == compose_group("flow")


@pytest.mark.parametrize("group", GROUPS)
def test_a_config_value_is_its_class_default_unless_a_deliberate_override(group):
    found = differences(compose_group(group), group)
    deliberate = {key for g, key in OVERRIDES if g == group}
    undeclared = {k: v for k, v in found.items() if k not in deliberate}
    assert not undeclared, (
        f"gamma_model={group}: these config values differ from the class defaults they set; "
        f"make them agree, or add the key to OVERRIDES with the reason: {undeclared}"
    )
    stale = deliberate - set(found)
    assert not stale, f"gamma_model={group}: no longer an override, remove from OVERRIDES: {stale}"


def test_every_deliberate_override_is_a_real_mapped_key_that_still_differs():
    for (group, key), reason in OVERRIDES.items():
        assert group in GROUPS and reason, (group, key)
        cfg = compose_group(group)
        assert OmegaConf.select(cfg, key, default=REQUIRED) != REQUIRED, f"{key} not in {group}"
        assert key in targets(group), f"{key} ({group}) sets no class parameter"
        assert key in differences(cfg, group), f"{key} ({group}) is the class default now"


@pytest.mark.parametrize("group", GROUPS)
def test_every_gamma_model_and_gmve_key_sets_a_class_parameter_or_is_the_recipes(group):
    cfg = compose_group(group)
    keys = {f"{section}.{k}" for section in ("gamma_model", "gmve") for k in cfg[section]}
    unmapped = keys - set(targets(group)) - set(RECIPE_ONLY)
    assert not unmapped, f"map these keys in targets() or list them in RECIPE_ONLY: {unmapped}"
    assert set(RECIPE_ONLY) <= keys, set(RECIPE_ONLY) - keys


def _spy(monkeypatch, owner, name: str, calls: dict, key) -> None:
    """Record the arguments every call of ``owner.name`` is given (by parameter name)."""
    original = getattr(owner, name)
    signature = inspect.signature(original)

    @functools.wraps(original)
    def spy(*args, **kwargs):
        calls.setdefault(key, []).append(dict(signature.bind(*args, **kwargs).arguments))
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, spy)


@pytest.mark.parametrize("group", GROUPS)
def test_the_mapping_is_what_the_recipe_passes(group, monkeypatch):
    """Build the recipe's parts and run one update with every target recorded: each mapped
    key's value reaches its target's parameter (so :func:`targets` compares the right pairs)."""
    calls = {}
    for cls in (
        GAMMA_MODEL_CLASSES[group],
        GammaModelLoss,
        GammaModelTrainer,
        DiscountSchedule,
        GammaMVEEstimator,
        SACLoss,
        RewardModel,
    ):
        _spy(monkeypatch, cls, "__init__", calls, cls)
    original = FROM_SAC_LOSS.__func__
    signature = inspect.signature(original)

    def from_sac_loss(cls, *args, **kwargs):
        calls.setdefault(FROM_SAC_LOSS, []).append(
            dict(signature.bind(cls, *args, **kwargs).arguments)
        )
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(GammaMVEEstimator, "from_sac_loss", classmethod(from_sac_loss))
    for fn in (td0_weight_schedule, oracle_diagnostic):
        _spy(monkeypatch, recipe, fn.__name__, calls, fn)
    small = [
        "network.hidden_sizes=[16,16]",
        "gamma_model.hidden_sizes=[16]",
        "replay_buffer.batch_size=16",
        "gamma_model.batch_size=16",
        "gmve.oracle_diagnostic_samples=2",
        "gmve.warmup_updates=0",
    ]
    # every target in play: a learned reward model, the oracle's comparison, γ-MVE targets
    cfg = compose_group(group, [*small, "gmve.reward=learned", "gmve.oracle_diagnostic=true"])
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    buffer = ReplayBuffer(storage=LazyTensorStorage(100))
    buffer.extend(env.rollout(50, break_when_any_done=False).reshape(-1))
    recipe.update(parts, buffer, cfg)

    key_of = {FROM_SAC_LOSS: FROM_SAC_LOSS}
    for key, where in targets(group).items():
        if OmegaConf.select(cfg, key, default=REQUIRED) == REQUIRED:
            continue
        value = _plain(OmegaConf.select(cfg, key))
        for target, param in where:
            made = calls.get(key_of.get(target, target))
            assert made, f"{_name(target)} was never called"
            passed = {_plain(call.get(param, REQUIRED)) for call in made}
            assert passed == {value}, f"{key}={value!r} -> {_name(target)}({param}=): {passed}"


def test_a_changed_yaml_value_or_class_default_fails_the_check(monkeypatch):
    """The check can fail: a YAML value off its class default, or a class default moved
    without the YAML, each shows up as an undeclared difference."""
    assert "gamma_model.num_bins" in differences(
        compose_group("flow", ["gamma_model.num_bins=8"]), "flow"
    )
    assert "gmve.num_samples" in differences(compose_group("flow", ["gmve.num_samples=8"]), "flow")
    cfg = compose_group("flow")
    monkeypatch.setitem(FlowGammaModel.__init__.__kwdefaults__, "num_bins", 8)
    monkeypatch.setitem(FROM_SAC_LOSS.__func__.__kwdefaults__, "horizon", 3)
    found = differences(cfg, "flow")
    assert {"gamma_model.num_bins", "gmve.horizon"} <= set(found), found
    assert found["gamma_model.num_bins"] == (16, {"FlowGammaModel(num_bins=)": 8})


def test_another_familys_option_is_left_to_its_family_and_a_missing_one_to_the_class():
    """make_gamma_model passes a family only its own options (an override shared by runs of
    every family sets the others'); an option not given takes the class's default."""
    built = make_gamma_model("gaussian", 3, 1, num_layers=2, num_bins=4, hidden_sizes=[8])
    assert type(built).__name__ == "GaussianGammaModel"
    with pytest.raises(TypeError, match="bogus"):
        make_gamma_model("gaussian", 3, 1, bogus=1)
    calls = {}
    with pytest.MonkeyPatch.context() as patch:
        _spy(patch, FlowGammaModel, "__init__", calls, FlowGammaModel)
        make_gamma_model("flow", 3, 1)
    assert set(calls[FlowGammaModel][0]) == {
        "self",
        "observation_dim",
        "action_dim",
        "validate_args",
    }
