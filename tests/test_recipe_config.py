"""The recipe's configuration errors are the library's own checks, named by their config key:
``ConfigError("<key>: <the library's ValueError> (e.g. <the override that fixes it>)")``, on one
line, raised before anything is built."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_gamma._checks import (
    check_discounts,
    check_gamma,
    check_nonneg_int,
    check_positive_int,
)
from torchrl_gamma.functional.horizon_weights import resolve_combiner
from torchrl_gamma.objectives import DiscountSchedule
from torchrl_gamma.recipes import config as recipe_config
from torchrl_gamma.recipes.config import ConfigError, validate_config

CONFIG_DIR = Path(__file__).resolve().parents[1] / "recipes" / "config"


def compose_config(overrides=(), name="sac_gmve"):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(name, overrides=list(overrides))


def library_message(check, *args) -> str:
    """What the library's ``check(*args)`` raises."""
    with pytest.raises(ValueError) as raised:
        check(*args)
    return str(raised.value)


# overrides -> (the config key the error names, the library's check and its arguments, the fix)
CASES = {
    "model_gamma above gamma": (
        ["gmve.model_gamma=0.995"],
        "gmve.model_gamma, optim.gamma",
        (check_discounts, 0.995, 0.99),
        "gmve.model_gamma=0.8",
    ),
    "gamma not below 1": (
        ["optim.gamma=1.0"],
        "optim.gamma",
        (check_gamma, 1.0, "optim.gamma"),
        "optim.gamma=0.99",
    ),
    "burn-in outside [0, 1)": (
        ["gamma_model.burn_in_model_gamma=-0.5"],
        "gamma_model.burn_in_model_gamma",
        (DiscountSchedule.check, -0.5, 0.8, 0, 0),
        "gamma_model.burn_in_model_gamma=0.8",
    ),
    "warm-up not an integer": (
        ["gmve.warmup_updates=2.5"],
        "gmve.warmup_updates",
        (check_nonneg_int, 2.5, "gmve.warmup_updates"),
        "gmve.warmup_updates=0",
    ),
    "negative switch-on": (
        ["gmve.switch_on_updates=-1"],
        "gmve.switch_on_updates",
        (check_nonneg_int, -1, "gmve.switch_on_updates"),
        "gmve.switch_on_updates=0",
    ),
    "negative horizon": (
        ["gmve.horizon=-1"],
        "gmve.horizon",
        (check_nonneg_int, -1, "gmve.horizon"),
        "gmve.horizon=1",
    ),
    "no rollouts": (
        ["gmve.num_samples=0"],
        "gmve.num_samples",
        (check_positive_int, 0, "gmve.num_samples"),
        "gmve.num_samples=4",
    ),
    "no target samples": (
        ["gamma_model.num_samples=0"],
        "gamma_model.num_samples",
        (check_positive_int, 0, "gamma_model.num_samples"),
        "gamma_model.num_samples=1",
    ),
    "negative ramp": (
        ["gamma_model.ramp_steps=-1"],
        "gamma_model.ramp_steps",
        (check_nonneg_int, -1, "gamma_model.ramp_steps"),
        "gamma_model.ramp_steps=1000",
    ),
    "unknown weighting": (
        ["gmve.horizon_weighting=steve"],
        "gmve.horizon_weighting",
        (resolve_combiner, "steve", 1),
        "gmve.horizon_weighting=mean",
    ),
    "weights not summing to 1": (
        ["gmve.horizon_weighting=[0.5,0.6]"],
        "gmve.horizon_weighting",
        (resolve_combiner, [0.5, 0.6], 1),
        "gmve.horizon_weighting=[0.5,0.5] at gmve.horizon=1",
    ),
    "one weight per horizon": (
        ["gmve.horizon_weighting=[0.5,0.5]", "gmve.horizon=2"],
        "gmve.horizon_weighting",
        (resolve_combiner, [0.5, 0.5], 2),
        "gmve.horizon_weighting=mean",
    ),
    "inverse variance from one rollout": (
        ["gmve.horizon_weighting=inverse_variance", "gmve.num_samples=1"],
        "gmve.horizon_weighting",
        (resolve_combiner, "inverse_variance", 1, 1),
        "gmve.num_samples=4",
    ),
    "shrinkage from one rollout": (
        ["gmve.horizon_weighting=shrinkage", "gmve.num_samples=1"],
        "gmve.horizon_weighting",
        (resolve_combiner, "shrinkage", 1, 1),
        "gmve.num_samples=4",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_config_error_is_the_librarys_message_under_its_config_key(case):
    overrides, key, (check, *args), fix = CASES[case]
    with pytest.raises(ConfigError) as raised:
        validate_config(compose_config(overrides))
    message = str(raised.value)
    assert message.startswith(key), message
    assert library_message(check, *args) in message, message
    assert "(e.g. " in message and fix in message and "\n" not in message, message


def test_the_value_discount_is_checked_for_the_sac_baseline_too():
    with pytest.raises(ConfigError, match=r"^optim.gamma \(the value discount γ̃\) must lie in"):
        validate_config(compose_config(["optim.gamma=1.5"], name="sac"))


def test_the_weighting_rules_are_the_combiners_own(monkeypatch):
    """Whatever resolve_combiner refuses, the recipe refuses, with its message: the recipe keeps
    no list of weightings, or of the rollouts each needs, of its own."""
    calls = []

    def refuse(weighting, horizon=None, num_samples=None):
        calls.append((weighting, horizon, num_samples))
        raise ValueError("the library's reason")

    monkeypatch.setattr(recipe_config, "resolve_combiner", refuse)
    with pytest.raises(ConfigError) as raised:
        validate_config(compose_config())
    assert calls == [("inverse_variance", 1, None)]
    assert str(raised.value).startswith("gmve.horizon_weighting: the library's reason (e.g. ")


def test_the_rollouts_check_is_given_the_configured_num_samples(monkeypatch):
    """The M check is resolve_combiner's (the combiner's declared min_samples), given the
    configuration's gmve.num_samples; the weighting itself is checked first, without it."""
    seen = {}

    def record(weighting, horizon=None, num_samples=None):
        seen[num_samples] = weighting
        return resolve_combiner(weighting, horizon, num_samples)

    monkeypatch.setattr(recipe_config, "resolve_combiner", record)
    validate_config(compose_config(["gmve.horizon_weighting=mean", "gmve.num_samples=3"]))
    assert seen == {None: "mean", 3: "mean"}


def test_a_burn_in_above_the_model_discount_is_the_schedules_own_error():
    """burn-in at most γ is DiscountSchedule's rule: its message, under the config key."""
    with pytest.raises(ConfigError) as raised:
        validate_config(compose_config(["gamma_model.burn_in_model_gamma=0.9"]))
    with pytest.raises(ValueError) as library:
        DiscountSchedule.check(0.9, 0.8, 0, 0)
    assert str(raised.value) == (
        f"gamma_model.burn_in_model_gamma: {library.value} "
        "(e.g. gamma_model.burn_in_model_gamma=0.8)"
    )


def test_an_unknown_reward_convention_is_refused_before_the_build():
    with pytest.raises(ConfigError, match=r"gmve.reward_convention must be one of \['departure'"):
        validate_config(compose_config(["gmve.reward_convention=before"]))


@pytest.mark.parametrize("group", ["flow", "flow_matching", "gan", "gaussian", "simulator"])
def test_every_shipped_gamma_model_group_passes_the_checks(group):
    validate_config(compose_config([f"gamma_model={group}"]))


def test_the_shipped_presets_pass_the_checks():
    validate_config(compose_config(["+preset=mve"]))
    validate_config(compose_config(name="sac"))
