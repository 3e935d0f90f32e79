"""No host syncs in the update: counted as ``aten._local_scalar_dense`` calls (what ``.item()``,
``float(t)``, ``bool(t)`` and ``if t:`` dispatch to) under a ``TorchDispatchMode``.

On a GPU each is a pipeline stall. The counts hold on the CPU too (the op is dispatched on any
device), so these tests need no GPU. Every count is of the *second* forward of a loss: the first
builds what is reused (the actor's ``TanhNormal``, whose constructor reads its bounds).
"""

import collections

import pytest
import torch
from _sac import ACT, OBS, make_sac_loss, reward_module, transitions
from tensordict import TensorDict
from torch.utils._python_dispatch import TorchDispatchMode
from torchrl.objectives import SACLoss, ValueEstimators

from torchrl_gamma import (
    ClampedGammaModel,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaMVEEstimator,
    GANGammaModel,
    GaussianGammaModel,
    LazyTD0SACLoss,
)
from torchrl_gamma.functional import combine_mean, combine_shrinkage

SYNC_OPS = ("_local_scalar_dense", "equal", "is_nonzero", "nonzero")


class SyncCounter(TorchDispatchMode):
    """Counts the host-sync ops dispatched inside the block."""

    def __init__(self):
        super().__init__()
        self.counts = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__
        if name in SYNC_OPS:
            self.counts[name] += 1
        return func(*args, **(kwargs or {}))

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def syncs(fn) -> collections.Counter:
    fn()  # the first call builds what later calls reuse
    with SyncCounter() as counter:
        fn()
    return counter.counts


def test_the_counter_sees_a_sync():
    x = torch.ones(3)
    assert syncs(lambda: float(x.sum()))["_local_scalar_dense"] == 1
    assert syncs(lambda: bool((x > 0).all()))["_local_scalar_dense"] == 1
    assert syncs(lambda: x * 2) == collections.Counter()


MODELS = {
    "flow": lambda: FlowGammaModel(OBS, ACT, num_layers=2, hidden_sizes=(16,)),
    "flow_matching": lambda: FlowMatchingGammaModel(OBS, ACT, hidden_sizes=(16,)),
    "gaussian": lambda: GaussianGammaModel(OBS, ACT, hidden_sizes=(16,)),
    "gan": lambda: GANGammaModel(OBS, ACT, hidden_sizes=(16,)),
    "clamped_flow": lambda: ClampedGammaModel(
        FlowGammaModel(OBS, ACT, num_layers=2, hidden_sizes=(16,)),
        low=-torch.ones(OBS),
        high=torch.ones(OBS),
    ),
}


def sac_syncs(loss_cls, estimator_kwargs=None, model="flow"):
    loss = make_sac_loss()
    if loss_cls is not SACLoss:  # the same networks and parameters, in the other loss class
        loss = loss_cls(
            loss.actor_network,
            loss.qvalue_network,
            num_qvalue_nets=2,
            action_spec=loss._action_spec,
        )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    if estimator_kwargs is not None:
        est = GammaMVEEstimator.from_sac_loss(
            loss,
            gamma_model=MODELS[model](),
            reward_network=reward_module(),
            model_gamma=0.8,
            **estimator_kwargs,
        )
        loss.make_value_estimator(est)
    td = transitions()
    return syncs(lambda: loss(td.clone()))


@pytest.mark.parametrize("loss_cls", [SACLoss, LazyTD0SACLoss])
@pytest.mark.parametrize(
    "weighting,num_samples",
    [
        ("last", 1),
        ("last", 4),
        ("mean", 1),
        ("mean", 4),
        ("inverse_variance", 2),
        ("inverse_variance", 4),
        ("shrinkage", 2),
        ((0.25, 0.25, 0.5), 1),
        (combine_mean, 1),
        (combine_shrinkage, 4),
    ],
)
@pytest.mark.parametrize("horizon", [0, 2])
def test_gmve_adds_no_sync_to_a_sac_forward(loss_cls, weighting, num_samples, horizon):
    if horizon == 0 and isinstance(weighting, tuple):
        weighting = (1.0,)
    baseline = sac_syncs(SACLoss)
    got = sac_syncs(
        loss_cls,
        dict(horizon=horizon, num_samples=num_samples, horizon_weighting=weighting),
    )
    # TorchRL's own SACLoss forward reads its TanhNormal's bounds (2 syncs per distribution it
    # builds): the baseline. The estimator adds none, whatever the combiner and M; the lazy
    # loss skips the TD(0) bootstrap's distribution, so it has fewer.
    assert baseline["_local_scalar_dense"] > 0
    assert set(got) <= {"_local_scalar_dense"}, got
    if loss_cls is SACLoss or horizon == 0:  # H = 0 is TD(0): the lazy loss computes it too
        assert got == baseline, (baseline, got)
    else:
        assert got["_local_scalar_dense"] < baseline["_local_scalar_dense"], (baseline, got)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_gmve_adds_no_sync_with_any_gamma_model(model):
    baseline = sac_syncs(SACLoss)
    got = sac_syncs(SACLoss, dict(horizon=3), model=model)  # STEVE, M = 4: the default
    assert got == baseline, (baseline, got)


def test_the_estimator_alone_makes_no_sync():
    loss = make_sac_loss()
    est = GammaMVEEstimator.from_sac_loss(
        loss,
        gamma_model=MODELS["flow"](),
        reward_network=reward_module(),
        model_gamma=0.8,
        horizon=3,
    )
    td = transitions()
    assert syncs(lambda: est.value_estimate(td.clone())) == collections.Counter()
    # a changed γ̃ is read once, then not again
    est.gamma.fill_(0.95)
    assert syncs(lambda: est.value_estimate(td.clone())) == collections.Counter()
    assert est._gamma == pytest.approx(0.95)


def gamma_loss_batch(n=16, seed=2):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randn(n, OBS, generator=g),
            "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            ("next", "observation"): torch.randn(n, OBS, generator=g),
            ("next", "terminated"): torch.rand(n, 1, generator=g) < 0.2,
        },
        [n],
    )


@pytest.mark.parametrize(
    "objective,model",
    [
        ("mle", "flow"),
        ("density", "flow"),
        ("mle", "gaussian"),
        ("gan", "gan"),
        ("lsgan", "gan"),
        ("td_cfm", "flow_matching"),
        ("td_cfm_c", "flow_matching"),
        ("td2_cfm", "flow_matching"),
    ],
)
def test_a_gamma_model_loss_forward_makes_no_sync(objective, model):
    sac = make_sac_loss()  # a TanhNormal actor, as in control
    loss = GammaModelLoss(
        MODELS[model](), actor_network=sac.actor_network, model_gamma=0.9, objective=objective
    )
    td = gamma_loss_batch()
    assert syncs(lambda: loss(td.clone())) == collections.Counter()


def test_validate_args_is_the_one_opt_in_sync():
    model = FlowGammaModel(OBS, ACT, num_layers=2, hidden_sizes=(16,), validate_args=True)
    obs, act = torch.randn(4, OBS), torch.randn(4, ACT)
    assert syncs(lambda: model.sample(obs, act))["_local_scalar_dense"] == 2  # s and a checked
    model.validate_args = False
    assert syncs(lambda: model.sample(obs, act)) == collections.Counter()


def test_td2_cfm_still_refuses_a_target_with_other_statistics():
    sac = make_sac_loss()
    model = MODELS["flow_matching"]()
    loss = GammaModelLoss(
        model, actor_network=sac.actor_network, model_gamma=0.9, objective="td2_cfm"
    )
    td = gamma_loss_batch()
    loss(td)
    model.fit_normalization(torch.randn(100, OBS) * 3)  # the model alone: the target differs
    with pytest.raises(RuntimeError, match="share the normalisation"):
        loss(td)
    loss.fit_normalization(torch.randn(100, OBS) * 3)  # both: fine again, and sync-free
    assert syncs(lambda: loss(td.clone())) == collections.Counter()
