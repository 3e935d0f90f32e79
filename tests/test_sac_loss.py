"""`LazyTD0SACLoss`: SACLoss's losses, without the TD(0) bootstrap its γ-MVE estimator ignores."""

import copy

import pytest
import torch
from _update_fixture import build
from torchrl.objectives import SACLoss

from torchrl_gamma import LazyTD0SACLoss


def _with_parents_target_counted(monkeypatch) -> list:
    calls = []
    parent = SACLoss._compute_target_v2

    def counted(self, tensordict):
        calls.append(type(self).__name__)
        return parent(self, tensordict)

    monkeypatch.setattr(SACLoss, "_compute_target_v2", counted)
    return calls


@pytest.mark.parametrize("td0_weight", [0.0, 0.25, 1.0])
def test_the_same_losses_and_random_stream_as_sacloss(monkeypatch, td0_weight):
    """Same networks, estimator and seed: the plain SACLoss and the lazy one give equal losses
    and leave the RNG in the same state; only a pure γ-MVE target (w = 0) skips SACLoss's
    TD(0) bootstrap (the actor pass and the target critics on s')."""
    _, parts, buffer = build("gmve_flow")
    lazy = parts.sac_loss
    assert isinstance(lazy, LazyTD0SACLoss)
    plain = copy.deepcopy(lazy)
    plain.__class__ = SACLoss  # the same modules and estimator settings, TorchRL's own path
    estimators = (lazy.value_estimator, plain.value_estimator)
    assert estimators[0] is not estimators[1]
    batch = buffer.sample()
    calls = _with_parents_target_counted(monkeypatch)
    outs, states = [], []
    for loss, est in zip((lazy, plain), estimators, strict=True):
        est.td0_weight = td0_weight
        torch.manual_seed(3)
        outs.append(loss(batch.clone()))
        states.append(torch.get_rng_state())
    assert est.reads_next_value == (td0_weight > 0)
    for key in ("loss_qvalue", "loss_actor", "loss_alpha"):
        assert torch.equal(outs[0][key], outs[1][key]), key
    assert torch.equal(states[0], states[1])
    skipped = td0_weight == 0
    assert calls == (["SACLoss"] if skipped else ["LazyTD0SACLoss", "SACLoss"])


def test_an_estimator_without_the_flag_takes_sacloss_path(monkeypatch):
    """TorchRL's own TD(0) estimator (no ``reads_next_value``): SACLoss's computation."""
    from torchrl.objectives import ValueEstimators

    _, parts, buffer = build("gmve_flow")
    loss = parts.sac_loss
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    calls = _with_parents_target_counted(monkeypatch)
    loss(buffer.sample())
    assert calls == ["LazyTD0SACLoss"]
