"""GammaModelLoss: API, keys, gradients, target network, terminations, schedule."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import SoftUpdate

from torchrl_gamma import (
    DiscountSchedule,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelModule,
    GANGammaModel,
)

OBS, ACT = 3, 2


def flow():
    return FlowGammaModel(OBS, ACT, num_layers=2, num_bins=4, hidden_sizes=(16,))


def gan():
    return GANGammaModel(OBS, ACT, hidden_sizes=(16,), noise_dim=3)


def flow_matching():
    return FlowMatchingGammaModel(OBS, ACT, hidden_sizes=(16,))


def actor():
    return TensorDictModule(torch.nn.Linear(OBS, ACT), ["observation"], ["action"])


def batch(n=8, terminated=None, shape=None):
    shape = (n,) if shape is None else shape
    term = torch.zeros(*shape, 1, dtype=torch.bool) if terminated is None else terminated
    return TensorDict(
        {
            "observation": torch.randn(*shape, OBS),
            "action": torch.randn(*shape, ACT),
            ("next", "observation"): torch.randn(*shape, OBS),
            ("next", "terminated"): term,
            ("next", "truncated"): torch.zeros(*shape, 1, dtype=torch.bool),
        },
        batch_size=shape,
    )


CASES = [
    pytest.param(flow, "density", id="density"),
    pytest.param(flow, "mle", id="mle"),
    pytest.param(gan, "gan", id="gan"),
    pytest.param(gan, "lsgan", id="lsgan"),
]


@pytest.mark.parametrize("make,objective", CASES)
def test_output_keys(make, objective):
    loss = GammaModelLoss(
        make(), actor_network=actor(), model_gamma=0.8, objective=objective, num_samples=4
    )
    out = loss(batch())
    assert out.batch_size == ()
    assert "loss_gamma_model" in out.keys()
    assert ("loss_discriminator" in out.keys()) == (objective in ("gan", "lsgan"))
    for key, value in out.items():
        assert value.shape == () and torch.isfinite(value), key
        if not key.startswith("loss_"):
            assert not value.requires_grad, key  # diagnostics are detached
    assert float(out["model_gamma"]) == pytest.approx(0.8)


@pytest.mark.parametrize("shape", [(6,), (3, 4)])
def test_any_batch_shape(shape):
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.5, objective="mle")
    assert torch.isfinite(loss(batch(shape=shape))["loss_gamma_model"])


def _grads(module):
    return {n: p.grad for n, p in module.named_parameters()}


@pytest.mark.parametrize("objective", ["density", "mle"])
def test_gradients_reach_exactly_the_gamma_model(objective):
    model, pi = flow(), actor()
    loss = GammaModelLoss(model, actor_network=pi, model_gamma=0.8, objective=objective)
    # loss.parameters() are the γ-model's, and the actor's are not among them
    assert {id(p) for p in loss.parameters()} == {id(p) for p in model.parameters()}
    loss(batch(32))["loss_gamma_model"].backward()
    for name, g in _grads(model).items():
        assert g is not None and g.abs().sum() > 0, name
    assert all(g is None for g in _grads(pi).values())
    for key, target in loss.target_gamma_model_params.items(True, True):
        assert not target.requires_grad and target.grad is None, key
    assert len(list(loss.parameters())) == len(list(model.parameters()))  # still, after forward


@pytest.mark.parametrize("objective", ["gan", "lsgan"])
def test_gan_generator_and_discriminator_losses_are_separable(objective):
    model, pi = gan(), actor()
    loss = GammaModelLoss(
        model, actor_network=pi, model_gamma=0.8, objective=objective, num_samples=4
    )
    out = loss(batch(16))
    out["loss_gamma_model"].backward(retain_graph=True)
    assert all(g is not None and g.abs().sum() > 0 for g in _grads(model.generator).values())
    assert all(g is None or g.abs().sum() == 0 for g in _grads(model.discriminator).values())
    model.zero_grad(set_to_none=True)
    out["loss_discriminator"].backward()
    assert all(g is not None and g.abs().sum() > 0 for g in _grads(model.discriminator).values())
    assert all(g is None for g in _grads(model.generator).values())
    assert all(g is None for g in _grads(pi).values())
    assert all(not t.requires_grad for t in loss.target_gamma_model_params.values(True, True))


def test_soft_update_moves_the_targets_and_only_them():
    model = flow()
    loss = GammaModelLoss(model, actor_network=actor(), model_gamma=0.8, objective="mle")
    updater = SoftUpdate(loss, tau=0.5)
    before = loss.target_gamma_model_params.clone()
    # at construction the target is a copy of the model, not the same tensors
    for key, value in loss.gamma_model_params.items(True, True):
        assert torch.equal(value.data, before[key])
        assert value.data_ptr() != loss.target_gamma_model_params[key].data_ptr()
    opt = torch.optim.SGD(loss.parameters(), lr=0.1)
    loss(batch(32))["loss_gamma_model"].backward()
    opt.step()
    updater.step()
    moved = [
        not torch.equal(loss.target_gamma_model_params[key], before[key])
        for key, value in loss.gamma_model_params.items(True, True)
        if isinstance(value, torch.nn.Parameter)
    ]
    assert all(moved)
    for key, value in loss.gamma_model_params.items(True, True):
        if isinstance(value, torch.nn.Parameter):
            expected = 0.5 * before[key] + 0.5 * value.data
            torch.testing.assert_close(loss.target_gamma_model_params[key], expected)


def test_target_network_is_used_for_bootstrap():
    """Changing only the target parameters changes the bootstrapped samples."""
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.99, objective="mle")
    s2, a2 = torch.randn(10, OBS), torch.randn(10, ACT)
    w = torch.ones(10) * 0.99
    torch.manual_seed(0)
    x1, _ = loss.target_samples(s2, a2, w, 3)
    with torch.no_grad():
        for t in loss.target_gamma_model_params.values(True, True):
            if t.is_floating_point():
                t.add_(0.5)
    torch.manual_seed(0)
    x2, _ = loss.target_samples(s2, a2, w, 3)
    assert not torch.allclose(x1, x2)


class FarAway(GammaModelModule):
    """Samples 1000 away from the state: any bootstrap sample is obvious."""

    def __init__(self, *args):
        super().__init__(*args)
        self.discriminator = torch.nn.Linear(OBS, 1)

    def sample(self, observation, action, num_samples=None):
        out = observation + 1000.0
        return out if num_samples is None else out.expand(num_samples, *out.shape)

    def discriminate(self, x, observation, action):
        return self.discriminator(x).squeeze(-1)


def test_terminated_rows_put_all_target_mass_on_single_step():
    terminated = torch.tensor([True, False] * 8)[:, None]
    td = batch(16, terminated=terminated)
    loss = GammaModelLoss(
        FarAway(OBS, ACT), actor_network=actor(), model_gamma=0.9, objective="gan", num_samples=400
    )
    obs, act, s2, term = loss._read(td)
    weight = torch.where(term, 0.0, 0.9)
    x, from_boot = loss.target_samples(s2, loss.next_action(s2), weight, 400)
    dist = (x - s2).norm(dim=-1)  # [400, 16]
    # terminated rows: every sample is N(s', 0.1² I) (|x - s'| < 0.1 * 6 with overwhelming odds)
    assert not from_boot[:, 0::2].any() and (dist[:, 0::2] < 0.6).all()
    # live rows bootstrap with frequency γ = 0.9 (400 draws each: std of the mean 0.015 per row)
    frac = from_boot[:, 1::2].float().mean()
    assert 0.87 < float(frac) < 0.93
    assert torch.equal(from_boot[:, 1::2], dist[:, 1::2] > 100)


def test_truncated_rows_bootstrap():
    td = batch(200)
    td["next", "truncated"] = torch.ones(200, 1, dtype=torch.bool)
    loss = GammaModelLoss(
        FarAway(OBS, ACT), actor_network=actor(), model_gamma=0.9, objective="gan", num_samples=8
    )
    out = loss(td)
    assert 0.85 < float(out["bootstrap_fraction"]) < 0.95


def test_density_objective_targets_the_mixture_log_density():
    """With the model equal to the target, the regression error is the mixture's log-ratio."""
    torch.manual_seed(0)
    model = flow()
    loss = GammaModelLoss(model, actor_network=actor(), model_gamma=0.0, objective="density")
    td = batch(64)
    obs, act, s2, _ = loss._read(td)
    # γ = 0: the target is exactly N(s', σ²I) and points are drawn from it
    out = loss(td)
    x = s2 + 0.0
    lp_target = loss.target_log_prob(x[None], s2, act, torch.zeros(64))[0]
    from torchrl_gamma.functional import gaussian_log_prob

    torch.testing.assert_close(lp_target, gaussian_log_prob(x, s2, 0.1))
    assert float(out["bootstrap_fraction"]) == 0.0


def test_sample_gamma_sets_the_sampling_mixture():
    # None (default): the density objective samples from the mixture at the current model_gamma
    # (2000 rows: the bootstrap fractions' stds are <= 0.011, the bounds >= 4.5 of them)
    torch.manual_seed(0)
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.9, objective="density")
    assert loss.sample_gamma is None
    assert 0.87 < float(loss(batch(2000))["bootstrap_fraction"]) < 0.93
    loss.model_gamma = 0.5  # e.g. set by a DiscountSchedule
    assert 0.45 < float(loss(batch(2000))["bootstrap_fraction"]) < 0.55
    # a float stays fixed whatever model_gamma does
    fixed = GammaModelLoss(
        flow(), actor_network=actor(), model_gamma=0.9, objective="density", sample_gamma=0.3
    )
    fixed.model_gamma = 0.5
    assert fixed.sample_gamma == pytest.approx(0.3) and "sample_gamma" not in fixed.state_dict()
    out = fixed(batch(2000))
    assert 0.25 < float(out["bootstrap_fraction"]) < 0.35


@pytest.mark.parametrize("objective", ["mle", "gan", "td_cfm"])
def test_sample_gamma_is_refused_outside_the_density_objective(objective):
    make = {"mle": flow, "gan": gan, "td_cfm": flow_matching}[objective]
    with pytest.raises(ValueError, match="sample_gamma sets the density objective's sampling"):
        GammaModelLoss(
            make(), actor_network=actor(), model_gamma=0.9, objective=objective, sample_gamma=0.3
        )


def test_actor_samples_randomly_inside_forward():
    """LossModule.forward runs under DETERMINISTIC exploration; a' must still be sampled."""
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import ProbabilisticActor, TanhNormal

    net = torch.nn.Sequential(torch.nn.Linear(OBS, 2 * ACT), NormalParamExtractor())
    pi = ProbabilisticActor(
        TensorDictModule(net, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
    )
    loss = GammaModelLoss(flow(), actor_network=pi, model_gamma=0.5, objective="mle")
    s2 = torch.zeros(100, OBS)
    a = loss.next_action(s2)
    assert a.std(0).min() > 0.05


def test_set_keys_and_unknown_keys():
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.5, objective="mle")
    assert loss.tensor_keys.observation == "observation"
    assert loss.tensor_keys.action == "action"
    assert loss.tensor_keys.next_observation == ("next", "observation")
    assert loss.tensor_keys.terminated == ("next", "terminated")
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(reward="reward")
    td = batch(8)
    td.rename_key_(("next", "terminated"), ("next", "done_flag"))
    with pytest.raises(KeyError, match="could not find"):
        loss(td)
    loss.set_keys(terminated=("next", "done_flag"))
    assert torch.isfinite(loss(td)["loss_gamma_model"])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"objective": "wasserstein"}, r"objective must be one of .*got 'wasserstein'"),
        ({"model_gamma": 1.0}, r"model_gamma .* must lie in \[0, 1\), got 1.0"),
        ({"sigma": 0.0}, r"sigma .* must be > 0, got 0.0"),
        ({"num_samples": 0}, r"num_samples must be >= 1, got 0"),
        (
            {"objective": "density", "sample_gamma": -0.5},
            r"sample_gamma .* must lie in \[0, 1\)",
        ),
    ],
)
def test_bad_configuration_raises(kwargs, match):
    args = dict(actor_network=actor(), model_gamma=0.5, objective="mle")
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        GammaModelLoss(flow(), **args)


@pytest.mark.parametrize("objective", ["density", "mle"])
def test_density_objectives_refuse_models_without_density(objective):
    with pytest.raises(ValueError, match=f"objective '{objective}' needs a γ-model with a density"):
        GammaModelLoss(gan(), actor_network=actor(), model_gamma=0.5, objective=objective)


@pytest.mark.parametrize("objective", ["gan", "lsgan"])
def test_gan_objectives_refuse_models_without_discriminator(objective):
    with pytest.raises(ValueError, match="needs a γ-model with a discriminator"):
        GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.5, objective=objective)


def test_loss_defaults_paper_samples_per_pair():
    default = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.5)
    assert default.objective == "mle" and default.num_samples == 1 and default.sample_gamma is None
    assert (
        GammaModelLoss(gan(), actor_network=actor(), model_gamma=0.5, objective="gan").num_samples
        == 512
    )


def test_model_gamma_is_a_buffer_saved_in_state_dict():
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.5, objective="mle")
    loss.model_gamma = 0.75
    assert isinstance(loss.model_gamma, torch.Tensor) and float(loss.model_gamma) == 0.75
    state = loss.state_dict()
    assert "model_gamma" in state and "gamma" not in state and "sample_gamma" not in state
    other = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.1, objective="mle")
    other.load_state_dict(state)
    assert float(other.model_gamma) == 0.75


def test_discount_schedule_drives_the_loss():
    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.99, objective="mle")
    schedule = DiscountSchedule(loss, start=0.5, end=0.99, burn_in_steps=3, ramp_steps=2)
    assert float(loss.model_gamma) == 0.5
    seen = [schedule.step() for _ in range(7)]
    assert seen == pytest.approx([0.5, 0.5, 0.5, 0.5, 0.745, 0.99, 0.99])
    assert float(loss.model_gamma) == pytest.approx(0.99)
    resumed = DiscountSchedule(loss, start=0.5, end=0.99, burn_in_steps=3, ramp_steps=2)
    resumed.load_state_dict(schedule.state_dict())
    assert float(loss.model_gamma) == pytest.approx(0.99) and resumed.step() == pytest.approx(0.99)
    with pytest.raises(ValueError, match=r"end .* must lie in \[0, 1\)"):
        DiscountSchedule(loss, start=0.5, end=1.0, burn_in_steps=1)


# ------------------------------------------------------------------- trainer
def test_trainer_steps_model_and_target():
    from torchrl_gamma import GammaModelTrainer

    model = flow()
    loss = GammaModelLoss(model, actor_network=actor(), model_gamma=0.8, objective="mle")
    trainer = GammaModelTrainer(loss, lr=1e-2, tau=0.5)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    target_before = loss.target_gamma_model_params.clone()
    out = trainer.step(batch(32))
    assert not out["loss_gamma_model"].requires_grad and trainer.num_updates == 1
    changed = [
        not torch.equal(before[k], v)
        for k, v in model.state_dict().items()
        if v.is_floating_point() and "param." not in k
    ]
    assert all(changed)
    assert not torch.equal(
        target_before["transform", "_transforms", "0", "transform_net", "net", "0", "weight"],
        loss.target_gamma_model_params[
            "transform", "_transforms", "0", "transform_net", "net", "0", "weight"
        ],
    )


def test_trainer_gan_uses_two_optimizers():
    from torchrl_gamma import GammaModelTrainer

    model = gan()
    loss = GammaModelLoss(
        model, actor_network=actor(), model_gamma=0.8, objective="gan", num_samples=4
    )
    trainer = GammaModelTrainer(loss, lr=1e-2, discriminator_lr=1e-3, betas=(0.5, 0.9))
    gen = {id(p) for g in trainer.optimizer.param_groups for p in g["params"]}
    disc = {id(p) for g in trainer.discriminator_optimizer.param_groups for p in g["params"]}
    assert gen == {id(p) for p in model.generator.parameters()}
    assert disc == {id(p) for p in model.discriminator.parameters()}
    assert trainer.discriminator_optimizer.param_groups[0]["lr"] == 1e-3
    d_before = [p.clone() for p in model.discriminator.parameters()]
    out = trainer.step(batch(16))
    assert "loss_discriminator" in out.keys()
    assert any(
        not torch.equal(a, b)
        for a, b in zip(d_before, model.discriminator.parameters(), strict=True)
    )


def test_trainer_state_dict_round_trip_and_schedule():
    from torchrl_gamma import GammaModelTrainer

    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.9, objective="mle")
    schedule = DiscountSchedule(loss, start=0.5, end=0.9, burn_in_steps=1, ramp_steps=2)
    trainer = GammaModelTrainer(loss, schedule=schedule)
    seen = []
    for _ in range(4):
        trainer.step(batch(8))
        seen.append(float(loss.model_gamma))
    assert seen == pytest.approx([0.5, 0.5, 0.7, 0.9])
    state = trainer.state_dict()
    loss2 = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.9, objective="mle")
    loss2.load_state_dict(loss.state_dict())
    trainer2 = GammaModelTrainer(
        loss2, schedule=DiscountSchedule(loss2, start=0.5, end=0.9, burn_in_steps=1, ramp_steps=2)
    )
    trainer2.load_state_dict(state)
    assert trainer2.num_updates == 4 and trainer2.schedule.step_count == 4
    assert float(loss2.model_gamma) == pytest.approx(0.9)
    assert (
        trainer2.optimizer.state_dict()["state"].keys()
        == trainer.optimizer.state_dict()["state"].keys()
    )


def test_trainer_bad_arguments():
    from torchrl_gamma import GammaModelTrainer

    loss = GammaModelLoss(flow(), actor_network=actor(), model_gamma=0.9, objective="mle")
    with pytest.raises(ValueError, match=r"tau must be in \(0, 1\], got 0"):
        GammaModelTrainer(loss, tau=0)
    with pytest.raises(ValueError, match="loss must be a GammaModelLoss"):
        GammaModelTrainer(torch.nn.Linear(2, 2))
