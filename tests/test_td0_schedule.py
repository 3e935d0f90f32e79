"""The γ-MVE recipe's TD(0) weight per update: warm-up, then a linear switch-on."""

import pytest

from torchrl_gamma.functional import td0_weight_schedule


def test_warmup_is_plain_td0_then_gmve_at_once():
    w = [td0_weight_schedule(k, warmup_updates=3) for k in range(1, 7)]
    assert w == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_no_warmup_starts_with_gmve():
    assert td0_weight_schedule(1, warmup_updates=0) == 0.0


def test_switch_on_is_linear_and_ends_at_zero():
    w = [td0_weight_schedule(k, warmup_updates=2, switch_on_updates=4) for k in range(1, 9)]
    assert w == [1.0, 1.0, 0.75, 0.5, 0.25, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(update=0, warmup_updates=1), "update counts from 1"),
        (dict(update=1, warmup_updates=-1), "warmup_updates must be an integer >= 0"),
        (dict(update=1, warmup_updates=1, switch_on_updates=2.5), "switch_on_updates must be"),
    ],
)
def test_bad_arguments_say_what_is_expected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        td0_weight_schedule(**kwargs)
