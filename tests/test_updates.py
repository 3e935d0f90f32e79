"""`ForeachSoftUpdate` and `make_adam`: the same updates as TorchRL's SoftUpdate and Adam."""

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.objectives import SoftUpdate

from torchrl_gamma import FlowGammaModel, GammaModelLoss
from torchrl_gamma.objectives.updates import ForeachSoftUpdate, make_adam


def _loss():
    model = FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,))
    actor = TensorDictModule(torch.nn.Linear(3, 1), ["observation"], ["action"])
    return GammaModelLoss(model, actor_network=actor, model_gamma=0.5)


def _perturb(loss, seed):
    g = torch.Generator().manual_seed(seed)
    for p in loss.gamma_model_params.values(True, True):
        if isinstance(p, torch.nn.Parameter):  # what the updaters average (not buffers)
            p.data.add_(torch.randn(p.shape, generator=g, dtype=p.dtype))


def _param_keys(loss):
    return [
        k for k, p in loss.gamma_model_params.items(True, True) if isinstance(p, torch.nn.Parameter)
    ]  # noqa: E501


def test_foreach_soft_update_is_bit_identical_to_soft_update():
    ours, ref = _loss(), _loss()
    ref.load_state_dict(ours.state_dict())
    u_ours, u_ref = ForeachSoftUpdate(ours, tau=0.05), SoftUpdate(ref, tau=0.05)
    start = ours.target_gamma_model_params.clone()
    for step in range(5):
        _perturb(ours, step)
        _perturb(ref, step)
        u_ours.step()
        u_ref.step()
    a, b = ours.target_gamma_model_params, ref.target_gamma_model_params
    assert all(torch.equal(a.get(k), b.get(k)) for k in b.keys(True, True))
    assert all(not torch.equal(a.get(k), start.get(k)) for k in _param_keys(ours))  # moved


def test_foreach_soft_update_follows_replaced_parameters():
    """After ``loss.double()`` the parameter tensors are new: the update must move those."""
    loss = _loss()
    updater = ForeachSoftUpdate(loss, tau=1.0)
    updater.step()
    loss.double()
    _perturb(loss, 0)
    updater.step()  # tau = 1: the targets become the sources
    src, tgt = loss.gamma_model_params, loss.target_gamma_model_params
    for k in _param_keys(loss):
        assert tgt.get(k).dtype == torch.float64
        assert torch.equal(tgt.get(k), src.get(k))


@pytest.mark.parametrize("tau", [0.0, -0.1, 1.5])
def test_foreach_soft_update_bad_tau_raises(tau):
    with pytest.raises(ValueError, match="tau must be in"):
        ForeachSoftUpdate(_loss(), tau=tau)


def test_fused_adam_takes_the_same_steps_as_adam():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Linear(32, 1))
    twin = torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Linear(32, 1))
    twin.load_state_dict(net.state_dict())
    fused, plain = (
        make_adam(net.parameters(), lr=1e-2),
        torch.optim.Adam(twin.parameters(), lr=1e-2),
    )
    x, y = torch.randn(64, 4), torch.randn(64, 1)
    start = [p.detach().clone() for p in net.parameters()]
    for _ in range(20):
        for model, opt in ((net, fused), (twin, plain)):
            opt.zero_grad()
            (model(x) - y).pow(2).mean().backward()
            opt.step()
    assert fused.defaults["fused"] is True
    for p, q, p0 in zip(net.parameters(), twin.parameters(), start, strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
        assert (p - p0).abs().max() > 1e-2  # 20 steps of lr 1e-2 moved every tensor
