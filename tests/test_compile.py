"""`compile=true`: γ-model kernels trace whole, the recipe's compiled update does not recompile
after its warm-up, and a compiled update gives the recorded (eager) losses."""

import pytest
import torch
import torch._dynamo
import torch._dynamo.utils as dynamo_utils
from _update_fixture import build, load_golden, recorded_updates

from torchrl_gamma import (
    FlowGammaModel,
    FlowMatchingGammaModel,
    GANGammaModel,
    GaussianGammaModel,
)

FAMILIES = {
    "flow": lambda: FlowGammaModel(3, 1, num_layers=2, hidden_sizes=(16,)),
    "gan": lambda: GANGammaModel(3, 1, hidden_sizes=(16,)),
    "gaussian": lambda: GaussianGammaModel(3, 1, hidden_sizes=(16,)),
    "flow_matching": lambda: FlowMatchingGammaModel(3, 1, hidden_sizes=(16,), num_steps=3),
}


@pytest.fixture(autouse=True)
def _fresh_dynamo():
    torch._dynamo.reset()
    dynamo_utils.counters.clear()
    yield
    torch._dynamo.reset()


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_compiled_kernels_trace_whole_and_match_eager(family):
    """``fullgraph=True`` (the default) raises on any graph break; the eager backend replays
    the captured graph with the same kernels, so results are bit-identical."""
    model = FAMILIES[family]()
    obs, act = torch.randn(7, 3), torch.randn(7, 1)
    torch.manual_seed(1)
    ref = model.sample(obs, act, num_samples=4)
    ref_lp = model.log_prob(ref, obs, act) if model.has_log_prob else None
    assert model.compile_kernels(backend="eager") is model
    torch.manual_seed(1)
    got = model.sample(obs, act, num_samples=4)
    assert torch.equal(got, ref)
    if ref_lp is not None:
        assert torch.equal(model.log_prob(got, obs, act), ref_lp)
    assert dynamo_utils.counters["stats"]["unique_graphs"] >= 1
    assert not dynamo_utils.counters["graph_break"]


@pytest.mark.slow
@pytest.mark.parametrize("sac_loss", [False, True])
def test_compiled_recipe_update_does_not_recompile_after_warmup(sac_loss):
    """TD(0) warm-up, the switch to γ-MVE targets, then 30 more updates: no new graph."""
    from recipes.sac_gmve import update
    from torchrl_gamma.recipes.compile import compile_parts

    cfg, parts, buffer = build("gmve_flow", ["gmve.warmup_updates=4"])
    compile_parts(parts, backend="eager", sac_loss=sac_loss)
    for _ in range(10):  # 4 updates on TD(0) targets, then γ-MVE targets
        update(parts, buffer, cfg, with_metrics=False)
    assert parts.sac_loss.value_estimator.horizon == 1
    graphs = dynamo_utils.counters["stats"]["unique_graphs"]
    breaks = dict(dynamo_utils.counters["graph_break"])
    for _ in range(30):
        update(parts, buffer, cfg, with_metrics=False)
    assert dynamo_utils.counters["stats"]["unique_graphs"] == graphs
    assert sum(dynamo_utils.counters["graph_break"].values()) == sum(breaks.values())
    # the breaks that remain, all known: none in the estimator's compiled rollout (it reads no
    # host value), and, with the SAC loss compiled, its target (which asks the estimator
    # whether it reads the TD(0) bootstrap, a setting that changes in training) and the
    # estimator are kept out of the SAC graph on purpose
    target = "LazyTD0SACLoss._compute_target_v2"
    allowed = [target, "GammaMVEEstimator.value_estimate"] if sac_loss else []
    assert all(any(a in reason for a in allowed) for reason in breaks), breaks
    if sac_loss:
        assert any(target in reason for reason in breaks)


@pytest.mark.slow
def test_inductor_compiled_update_gives_the_recorded_losses():
    """Inductor-compiled kernels and SAC loss, eager random draws: the golden losses to float
    rounding (the cold compilation costs about a minute on 2 CPU cores)."""
    golden = load_golden()["gmve_flow"]
    got = recorded_updates("gmve_flow", compile_backend="inductor")
    for step, (g, w) in enumerate(zip(got, golden, strict=True)):
        for key in w:
            assert g[key] == pytest.approx(w[key], rel=1e-4, abs=1e-5), (step, key)
