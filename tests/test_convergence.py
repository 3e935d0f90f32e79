"""The prediction benchmark's convergence loop: stopping rule, target-rate
schedule, best-state restore, training time without evaluation time."""

import math
import time

import pytest
import torch

from benchmarks.prediction.convergence import Plateau, polyak_rate, train_to_convergence

torch.set_num_threads(1)


def test_plateau_stops_patience_evaluations_after_the_best():
    """1/t decay to a floor at evaluation 9: improvements > 1 % until then, so it stops at 9 + 3."""
    curve = [1 / (t + 1) if t < 10 else 0.1 for t in range(40)]
    rule = Plateau(patience=3, min_rel=0.01)
    stops = [rule.update(v) for v in curve]
    assert stops.index(True) == 12
    assert (rule.best, rule.best_index) == (0.1, 9)


def test_plateau_ignores_improvements_below_min_rel_and_non_finite_values():
    rule = Plateau(patience=2, min_rel=0.05)
    assert not rule.update(1.0)
    assert not rule.update(0.96)  # 4 % better: not an improvement
    assert not rule.improved
    assert rule.update(float("nan"))  # second evaluation without improvement
    rule = Plateau(patience=2, min_rel=0.05)
    rule.update(1.0)
    assert not rule.update(0.9) and rule.improved and rule.best == 0.9


def test_plateau_counts_only_from_start():
    """Values before ``start`` (the discount curriculum) neither improve nor count."""
    rule = Plateau(patience=2, min_rel=0.0, start=3)
    assert [rule.update(v) for v in [0.1, 0.2, 0.3]] == [False] * 3
    assert rule.best == math.inf
    assert [rule.update(v) for v in [5.0, 5.0, 5.0]] == [False, False, True]
    assert (rule.best, rule.best_index) == (5.0, 3)


@pytest.mark.parametrize("kw", [dict(patience=0), dict(min_rel=1.0), dict(min_rel=-0.1)])
def test_plateau_bad_arguments(kw):
    with pytest.raises(ValueError):
        Plateau(**kw)


def test_polyak_rate_is_geometric_between_its_ends():
    rates = [polyak_rate(t, 100, 0.05, 0.005) for t in (0, 50, 100, 200)]
    assert rates[0] == 0.05 and rates[3] == rates[2]
    assert math.isclose(rates[1], math.sqrt(0.05 * 0.005))
    assert math.isclose(rates[2], 0.005)
    assert polyak_rate(70, 100, 0.05, None) == 0.05


class _Updater:
    tau = 0.0


class _Trainer:
    """Moves a scalar parameter to 1 - 1/(t + 1); records the rate it was given."""

    def __init__(self, model):
        self.model, self.t, self.target_updater, self.taus = model, 0, _Updater(), []

    def step(self, batch):
        self.t += 1
        self.taus.append(self.target_updater.tau)
        with torch.no_grad():
            self.model.weight.fill_(1 - 1 / (self.t + 1))


def _metric(model):
    """|w - 0.9|: best at w = 0.9, i.e. t = 9; worse afterwards."""
    time.sleep(0.01)  # evaluation time, which must not count as training time
    return {"emd": abs(model.weight.item() - 0.9), "other": 1.0}


def test_training_stops_on_the_plateau_and_restores_the_best_state():
    model = torch.nn.Linear(1, 1, bias=False)
    trainer = _Trainer(model)
    curve, info = train_to_convergence(
        model,
        trainer,
        lambda: None,
        _metric,
        max_steps=1000,
        eval_every=3,
        rule=Plateau(patience=4, min_rel=0.0),
        tau=0.1,
        tau_end=0.001,
    )
    steps = [p["step"] for p in curve]
    assert steps == list(range(3, 22, 3))  # best at step 9 (3rd eval), then 4 more
    assert info == dict(steps=21, best_step=9, seconds=info["seconds"], stopped=True)
    assert model.weight.item() == pytest.approx(0.9)  # the best state, not the last (0.95)
    assert info["seconds"] < 0.01 * len(curve)  # evaluations (10 ms each) not counted
    assert trainer.taus[0] == 0.1 and trainer.taus[-1] < trainer.taus[0]
    assert curve[-1]["tau"] == trainer.taus[-1] and model.training


def test_training_runs_to_max_steps_without_a_rule_and_without_evaluations():
    model = torch.nn.Linear(1, 1, bias=False)
    curve, info = train_to_convergence(
        model, _Trainer(model), lambda: None, _metric, max_steps=10, eval_every=4, rule=None,
        tau=0.1,
    )  # fmt: skip
    assert [p["step"] for p in curve] == [4, 8, 10]  # and always at the last update
    assert info["steps"] == 10 and not info["stopped"]
    assert model.weight.item() == pytest.approx(1 - 1 / 11)  # the last state
    curve, info = train_to_convergence(
        model, _Trainer(model), lambda: None, None, max_steps=5, eval_every=1, rule=None, tau=0.1
    )
    assert curve == [] and info["steps"] == 5


def test_training_errors():
    model = torch.nn.Linear(1, 1, bias=False)
    with pytest.raises(ValueError, match="stopping rule needs evaluate"):
        train_to_convergence(
            model, _Trainer(model), lambda: None, None, max_steps=5, eval_every=1,
            rule=Plateau(), tau=0.1,
        )  # fmt: skip
    with pytest.raises(KeyError, match="no 'value_rel'"):
        train_to_convergence(
            model, _Trainer(model), lambda: None, _metric, max_steps=5, eval_every=1,
            rule=Plateau(), tau=0.1, monitor="value_rel",
        )  # fmt: skip
