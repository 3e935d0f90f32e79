"""γ-model generators: the GammaModelModule contract, FlowGammaModel, GANGammaModel."""

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_gamma import FlowGammaModel, GammaModelModule, GANGammaModel

SMALL_FLOW = dict(num_layers=3, num_bins=8, hidden_sizes=(32, 32))
SMALL_GAN = dict(hidden_sizes=(32, 32), noise_dim=4)


def small_flow(obs_dim=3, act_dim=2, **kw):
    return FlowGammaModel(obs_dim, act_dim, **{**SMALL_FLOW, **kw})


def small_gan(obs_dim=3, act_dim=2, **kw):
    return GANGammaModel(obs_dim, act_dim, **{**SMALL_GAN, **kw})


@torch.no_grad()
def randomize(model, scale=0.2):
    """Move every parameter away from the near-identity initialisation."""
    for p in model.parameters():
        p.add_(torch.randn_like(p) * scale)
    return model


MODELS = [pytest.param(small_flow, id="flow"), pytest.param(small_gan, id="gan")]


# --------------------------------------------------------------------- contract
@pytest.mark.parametrize("make", MODELS)
@pytest.mark.parametrize("batch", [(), (5,), (4, 3)])
@pytest.mark.parametrize("num_samples", [None, 1, 7])
def test_sample_shapes(make, batch, num_samples):
    model = make()
    obs, act = torch.randn(*batch, 3), torch.randn(*batch, 2)
    out = model.sample(obs, act, num_samples=num_samples)
    lead = () if num_samples is None else (num_samples,)
    assert out.shape == (*lead, *batch, 3)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("batch", [(), (5,), (4, 3)])
def test_flow_log_prob_shapes_and_broadcast(batch):
    model = randomize(small_flow())
    obs, act = torch.randn(*batch, 3), torch.randn(*batch, 2)
    x = model.sample(obs, act, num_samples=6)
    lp = model.log_prob(x, obs, act)
    assert lp.shape == (6, *batch)
    assert torch.isfinite(lp).all()
    # the leading samples dim broadcasts the condition: row by row gives the same numbers
    torch.testing.assert_close(lp[2], model.log_prob(x[2], obs, act))


@pytest.mark.parametrize("make", MODELS)
def test_forward_writes_sample_under_out_key(make):
    model = make()
    td = TensorDict(observation=torch.randn(4, 3), action=torch.randn(4, 2), batch_size=[4])
    out = model(td)
    assert out is td
    assert td["gamma", "observation"].shape == (4, 3)
    assert model.in_keys == ["observation", "action"]
    assert model.out_keys == [("gamma", "observation")]


@pytest.mark.parametrize("make", MODELS)
def test_custom_keys(make):
    model = make(in_keys=[("agent", "obs"), "act"], out_keys=["future"])
    td = TensorDict({("agent", "obs"): torch.randn(2, 3), "act": torch.randn(2, 2)}, [2])
    assert model(td)["future"].shape == (2, 3)


@pytest.mark.parametrize("make", MODELS)
def test_seeded_determinism(make):
    model = make()
    obs, act = torch.randn(5, 3), torch.randn(5, 2)
    torch.manual_seed(123)
    a = model.sample(obs, act, num_samples=3)
    torch.manual_seed(123)
    b = model.sample(obs, act, num_samples=3)
    torch.manual_seed(124)
    c = model.sample(obs, act, num_samples=3)
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.parametrize("make", MODELS)
@pytest.mark.parametrize(
    "obs_shape,act_shape,kwargs,match",
    [
        ((5, 4), (5, 2), {}, r"observation must have shape \[\*batch, 3\], got \[5, 4\]"),
        ((5, 3), (5, 1), {}, r"action must have shape \[\*batch, 2\], got \[5, 1\]"),
        (
            (5, 3),
            (4, 2),
            {},
            r"share their batch dims, got observation \[5, 3\] and action \[4, 2\]",
        ),
        ((5, 3), (1, 2), {}, r"share their batch dims"),  # no silent broadcast
        ((), (2,), {}, r"observation must have shape \[\*batch, 3\], got \[\]"),
        ((5, 3), (5, 2), {"num_samples": 0}, r"num_samples must be >= 1, got 0"),
        ((5, 3), (5, 2), {"num_samples": -2}, r"num_samples must be >= 0, got -2"),
        ((5, 3), (5, 2), {"num_samples": 2.5}, r"num_samples must be an integer, got 2.5"),
    ],
)
def test_bad_sample_inputs_raise(make, obs_shape, act_shape, kwargs, match):
    model = make()
    with pytest.raises(ValueError, match=match):
        model.sample(torch.randn(obs_shape), torch.randn(act_shape), **kwargs)


@pytest.mark.parametrize("make", MODELS)
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("where", ["observation", "action"])
def test_non_finite_inputs_raise(make, bad, where):
    model = make(validate_args=True)  # the finiteness check is opt-in
    obs, act = torch.randn(5, 3), torch.randn(5, 2)
    (obs if where == "observation" else act)[2, 1] = bad
    with pytest.raises(ValueError, match=rf"{where} contains non-finite values"):
        model.sample(obs, act)


def test_validate_args_false_skips_finiteness_check():
    obs = torch.full((2, 3), float("nan"))
    for model in (small_gan(validate_args=False), small_gan()):  # off by default: no host sync
        assert torch.isnan(model.sample(obs, torch.zeros(2, 2))).any()


@pytest.mark.parametrize("make", MODELS)
def test_shapes_are_checked_whatever_validate_args(make):
    with pytest.raises(ValueError, match=r"action must have shape \[\*batch, 2\]"):
        make(validate_args=False).sample(torch.randn(2, 3), torch.zeros(2, 1))


def test_bad_log_prob_inputs_raise():
    model = small_flow(validate_args=True)
    obs, act = torch.randn(5, 3), torch.randn(5, 2)
    with pytest.raises(
        ValueError, match=r"future_observation has batch shape \[4\], expected \[5\]"
    ):
        model.log_prob(torch.randn(4, 3), obs, act)
    with pytest.raises(ValueError, match=r"future_observation must have shape \[\*batch, 3\]"):
        model.log_prob(torch.randn(5, 2), obs, act)
    x = torch.randn(5, 3)
    x[0, 0] = float("nan")
    with pytest.raises(ValueError, match="future_observation contains non-finite"):
        model.log_prob(x, obs, act)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"observation_dim": 0}, r"observation_dim must be >= 1, got 0"),
        ({"action_dim": 1.5}, r"action_dim must be an integer, got 1.5"),
        ({"in_keys": ["observation"]}, r"in_keys must be \[observation_key, action_key\]"),
        ({"out_keys": ["a", "b"]}, r"out_keys must be \[sample_key\]"),
        ({"tail_bound": 0.0}, r"tail_bound must be > 0, got 0.0"),
        ({"num_layers": 0}, r"num_layers must be >= 1, got 0"),
        ({"hidden_sizes": ()}, r"hidden_sizes must list at least one"),
    ],
)
def test_bad_flow_construction_raises(kwargs, match):
    args = {"observation_dim": 3, "action_dim": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        FlowGammaModel(**args)


# -------------------------------------------------------------------------- flow
def test_flow_class_defaults_are_the_recipes():
    model = FlowGammaModel(3, 1)  # 4 layers, 16 bins, 2x128, delta targets, no finiteness check
    assert len(model.transform._transforms) == 4
    assert model.param.delta and not model.validate_args
    coupling = model.transform._transforms[0]
    assert coupling.num_bins == 16 and coupling.tail_bound == 10.0
    assert [m.out_features for m in coupling.transform_net.net if hasattr(m, "out_features")][
        :2
    ] == [128, 128]


def test_flow_log_prob_of_samples_is_finite_at_paper_defaults():
    # the paper's flow (the class defaults before they became the recipe's), pinned
    model = FlowGammaModel(
        3, 1, num_layers=6, hidden_sizes=(256, 256, 256), delta=False, validate_args=True
    )  # 6 layers, 16 bins, 3x256
    assert len(model.transform._transforms) == 6
    coupling = model.transform._transforms[0]
    assert coupling.num_bins == 16 and coupling.tail_bound == 10.0 and coupling.tails == "linear"
    assert [m.out_features for m in coupling.transform_net.net if hasattr(m, "out_features")][
        :3
    ] == [256, 256, 256]
    obs, act = torch.randn(64, 3), torch.randn(64, 1)
    assert torch.isfinite(model.log_prob(model.sample(obs, act), obs, act)).all()


@pytest.mark.parametrize("obs_dim", [1, 2, 5])
def test_flow_forward_inverse_round_trip(obs_dim):
    model = randomize(small_flow(obs_dim, 2))
    n = 256
    z = torch.randn(n, obs_dim) * 6  # some beyond the tail bound 10: identity tails
    z[:8] = 14.0
    context = model.param.context(torch.randn(n, obs_dim), torch.randn(n, 2))
    with torch.no_grad():
        u, logdet_inv = model.transform.inverse(z, context=context)
        z_back, logdet_fwd = model.transform(u, context=context)
    torch.testing.assert_close(z_back, z, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(logdet_fwd, -logdet_inv, atol=1e-4, rtol=1e-4)
    assert not torch.allclose(u, z)  # the transform is not trivially the identity


def test_flow_sample_and_log_prob_agree_with_change_of_variables():
    """log μ(sample) = log N(z) - log|det ∂u/∂z| - Σ log scale, with z the noise used."""
    model = randomize(small_flow(3, 2, delta=True))
    model.set_normalization(target_loc=[0.5, -1.0, 2.0], target_scale=[2.0, 0.5, 3.0])
    obs, act = torch.randn(32, 3), torch.randn(32, 2)
    torch.manual_seed(5)
    x = model.sample(obs, act)
    torch.manual_seed(5)
    z = torch.randn(32, 3)
    with torch.no_grad():
        _, logdet_inv = model.transform.inverse(z, context=model.param.context(obs, act))
    expected = (
        -0.5 * (z.pow(2).sum(-1) + 3 * math.log(2 * math.pi))
        - logdet_inv
        - math.log(2.0 * 0.5 * 3.0)
    )
    torch.testing.assert_close(model.log_prob(x, obs, act), expected, atol=1e-4, rtol=1e-4)


def test_mask_free_spline_equals_nflows_spline():
    """Our fixed-shape coupling computes exactly nflows' linear-tail spline, inside and out."""
    from nflows.transforms import PiecewiseRationalQuadraticCouplingTransform

    coupling = small_flow().transform._transforms[0]
    x = torch.randn(200, 2) * 8  # about a fifth of the entries outside [-10, 10]
    params = torch.randn(200, 2, 3 * 8 - 1) * 3
    for inverse in (False, True):
        ours = coupling._piecewise_cdf(x, params.clone(), inverse=inverse)
        ref = PiecewiseRationalQuadraticCouplingTransform._piecewise_cdf(
            coupling, x, params.clone(), inverse=inverse
        )
        torch.testing.assert_close(ours[0], ref[0], rtol=0, atol=0)
        torch.testing.assert_close(ours[1], ref[1], rtol=0, atol=0)


def _integrate(model, grid_1d, dim, obs, act):
    mesh = torch.stack(torch.meshgrid(*([grid_1d] * dim), indexing="ij"), -1).reshape(-1, dim)
    with torch.no_grad():
        density = model.log_prob(mesh, obs.expand(len(mesh), -1), act.expand(len(mesh), -1)).exp()
    step = float(grid_1d[1] - grid_1d[0])
    return float(density.sum()) * step**dim


@pytest.mark.parametrize("delta", [False, True])
def test_flow_density_integrates_to_one_1d(delta):
    """Riemann sum on a fine grid; the density is C^1, so the error is far below 1e-3."""
    torch.manual_seed(1)
    model = randomize(small_flow(1, 2, delta=delta))
    model.set_normalization(obs_loc=[1.0], obs_scale=[2.0], target_loc=[0.5], target_scale=[1.5])
    grid = torch.linspace(-40, 40, 16001)
    for _ in range(3):
        obs, act = torch.randn(1, 1) * 2, torch.randn(1, 2)
        assert _integrate(model, grid, 1, obs, act) == pytest.approx(1.0, abs=2e-3)
    # and the density is far from the base Gaussian's: the check is not trivial
    x = torch.linspace(-3, 3, 61)[:, None]
    lp = model.log_prob(x, torch.zeros(61, 1), torch.zeros(61, 2))
    base = torch.distributions.Normal(0.5, 1.5)  # N(target_loc, target_scale) at s = 0
    base = base.log_prob(x[:, 0])
    assert (lp - base).abs().max() > 0.1


@pytest.mark.parametrize("delta", [False, True])
def test_flow_density_integrates_to_one_2d(delta):
    torch.manual_seed(2)
    model = randomize(small_flow(2, 1, delta=delta))
    model.set_normalization(target_scale=[1.2, 0.8])
    grid = torch.linspace(-16, 16, 641)
    for _ in range(3):
        obs, act = torch.randn(1, 2), torch.randn(1, 1)
        assert _integrate(model, grid, 2, obs, act) == pytest.approx(1.0, abs=1e-2)


def test_flow_gradients_reach_every_parameter():
    model = small_flow()
    obs, act = torch.randn(64, 3), torch.randn(64, 2)
    x = model.sample(obs, act).detach()
    (-model.log_prob(x, obs, act).mean()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_flow_samples_are_reparameterised():
    model = small_flow()
    obs, act = torch.randn(16, 3), torch.randn(16, 2)
    model.sample(obs, act, num_samples=2).pow(2).sum().backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0


def test_flow_delta_parameterisation_follows_the_state():
    """With delta=True the model generates s_e - s: shifting s and the normalisation by the
    same amount shifts the samples by it (the context is normalised, so it is unchanged)."""
    shift = torch.tensor([10.0, -5.0, 3.0])
    model = randomize(small_flow(delta=True))
    obs, act = torch.randn(8, 3), torch.randn(8, 2)
    torch.manual_seed(0)
    a = model.sample(obs, act, num_samples=4)
    model.set_normalization(obs_loc=shift)
    torch.manual_seed(0)
    b = model.sample(obs + shift, act, num_samples=4)
    torch.testing.assert_close(b, a + shift, atol=1e-5, rtol=1e-5)
    absolute = small_flow(delta=False)
    absolute.load_state_dict(model.state_dict())
    torch.manual_seed(0)
    c = absolute.sample(obs + shift, act, num_samples=4)
    torch.testing.assert_close(c, a - obs, atol=1e-5, rtol=1e-5)  # same u, no offset added


def test_fit_normalization_and_state_dict():
    model = small_flow(delta=False)
    data = torch.randn(1000, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([0.0, 10.0, -2.0])
    model.fit_normalization(data)
    torch.testing.assert_close(model.param.obs_loc, data.mean(0))
    torch.testing.assert_close(model.param.target_scale, data.std(0))
    state = model.state_dict()
    assert "param.target_scale" in state and "param.obs_loc" in state
    delta = small_flow(delta=True)
    delta.fit_normalization(data)
    torch.testing.assert_close(delta.param.target_loc, torch.zeros(3))
    torch.testing.assert_close(delta.param.target_scale, data.std(0) * math.sqrt(2))
    # normalised samples live near the spline domain: scale from data keeps |u| small
    u = model.param.encode(data, data)
    assert u.abs().max() < 10


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"target_scale": [1.0, 0.0, 1.0]}, r"target_scale must be > 0 everywhere"),
        ({"obs_scale": [1.0, -1.0, 1.0]}, r"obs_scale must be > 0 everywhere"),
        ({"obs_loc": [1.0, 2.0]}, r"obs_loc must have shape \[3\], got \[2\]"),
        ({"target_loc": [float("nan")] * 3}, r"target_loc must be finite"),
    ],
)
def test_bad_normalization_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        small_flow().set_normalization(**kwargs)


def test_fit_normalization_needs_two_rows():
    with pytest.raises(ValueError, match="at least 2 observations, got 1"):
        small_flow().fit_normalization(torch.randn(1, 3))


# --------------------------------------------------------------------------- GAN
def test_gan_defaults_match_paper():
    model = GANGammaModel(3, 1)
    linears = [m for m in model.generator if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [256, 256, 3]
    assert any(isinstance(m, torch.nn.LeakyReLU) for m in model.generator)
    linears = [m for m in model.discriminator if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [256, 256, 1]


def test_gan_reparameterised_gradients_reach_generator_only():
    model = small_gan()
    obs, act = torch.randn(16, 3), torch.randn(16, 2)
    model.sample(obs, act, num_samples=3).pow(2).sum().backward()
    for p in model.generator_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0
    for p in model.discriminator.parameters():
        assert p.grad is None


@pytest.mark.parametrize("batch", [(), (5,), (4, 3)])
def test_gan_discriminator_scores_shape(batch):
    model = small_gan(delta=True)
    obs, act = torch.randn(*batch, 3), torch.randn(*batch, 2)
    x = model.sample(obs, act, num_samples=6)
    assert model.discriminate(x, obs, act).shape == (6, *batch)
    assert model.discriminate(x[0], obs, act).shape == batch
    with pytest.raises(ValueError, match="future_observation has batch shape"):
        model.discriminate(torch.randn(7, 2, 3), torch.randn(5, 3), torch.randn(5, 2))


def test_gan_has_no_density():
    model = small_gan()
    assert not model.has_log_prob and small_flow().has_log_prob
    with pytest.raises(NotImplementedError, match="GANGammaModel has no tractable density"):
        model.log_prob(torch.randn(2, 3), torch.randn(2, 3), torch.randn(2, 2))


def test_gan_noise_dim_changes_generator_input():
    model = GANGammaModel(3, 2, noise_dim=7, hidden_sizes=(8,))
    assert model.generator[0].in_features == 7 + 3 + 2


# ---------------------------------------------------------- extension point
class ShiftModel(GammaModelModule):
    """Implements only `sample` (the documented extension point): s_e = s + 1 + noise."""

    def sample(self, observation, action, num_samples=None):
        shape = observation.shape if num_samples is None else (num_samples, *observation.shape)
        return observation + 1.0 + 0.01 * torch.randn(shape)


def test_sample_only_subclass_works_as_module():
    model = ShiftModel(3, 2)
    assert not model.has_log_prob
    td = model(TensorDict(observation=torch.zeros(4, 3), action=torch.zeros(4, 2), batch_size=[4]))
    assert td["gamma", "observation"].shape == (4, 3)
    with pytest.raises(NotImplementedError, match="ShiftModel has no tractable density"):
        model.log_prob(torch.zeros(4, 3), torch.zeros(4, 3), torch.zeros(4, 2))


def test_base_without_sampler_raises():
    with pytest.raises(NotImplementedError, match="GammaModelModule must implement _sample"):
        GammaModelModule(3, 2).sample(torch.zeros(3), torch.zeros(2))


def test_clamped_gamma_model_projects_samples():
    from torchrl_gamma import ClampedGammaModel

    inner = small_gan()
    model = ClampedGammaModel(
        inner, low=[-1.0, -1.0, -2.0], high=[1.0, 1.0, 2.0], angle_pairs=[(0, 1)]
    )
    obs, act = torch.randn(200, 3) * 5, torch.randn(200, 2)
    x = model.sample(obs, act, num_samples=3)
    assert x.shape == (3, 200, 3)
    torch.testing.assert_close(x[..., 0] ** 2 + x[..., 1] ** 2, torch.ones(3, 200))
    assert x[..., 2].abs().max() <= 2.0
    assert not model.has_log_prob and list(model.parameters()) == []
    with pytest.raises(ValueError, match=r"low and high must have shape \[3\]"):
        ClampedGammaModel(inner, low=[0.0], high=[1.0])
    with pytest.raises(ValueError, match="need low <= high"):
        ClampedGammaModel(inner, low=[1.0] * 3, high=[0.0] * 3)
    with pytest.raises(ValueError, match="angle_pairs entries"):
        ClampedGammaModel(inner, low=[0.0] * 3, high=[1.0] * 3, angle_pairs=[(0, 5)])


def test_clamped_gamma_model_keeps_constant_entries_and_recomputes_derived_ones():
    """``constant_dims`` copies the conditioning state's entries into every sample (so a
    composed rollout keeps its start's); ``derived`` runs last; reachable states are fixed
    points (Reacher's target and fingertip on real observations)."""
    from torchrl_gamma import ClampedGammaModel
    from torchrl_gamma.envs import ENVIRONMENTS

    inner = small_gan()
    inf = [float("inf")] * 3
    model = ClampedGammaModel(
        inner, low=[-v for v in inf], high=inf, constant_dims=[2],
        derived=lambda x: torch.cat([x[..., :1], x[..., :1] * 2, x[..., 2:]], -1),
    )  # fmt: skip
    obs, act = torch.randn(50, 3), torch.randn(50, 2)
    x = model.sample(obs, act, num_samples=4)
    assert torch.equal(x[..., 2], obs[:, 2].expand(4, 50))
    assert torch.equal(x[..., 1], 2 * x[..., 0])
    with pytest.raises(ValueError, match="pass them as project"):
        model.project(x)
    with pytest.raises(ValueError, match="constant_dims must be indices"):
        ClampedGammaModel(inner, low=[0.0] * 3, high=[1.0] * 3, constant_dims=[3])
    with pytest.raises(ValueError, match="derived must be a function"):
        ClampedGammaModel(inner, low=[0.0] * 3, high=[1.0] * 3, derived=3)
    spec = ENVIRONMENTS["reacher"]
    from torchrl_gamma.envs import make_env

    real = make_env("reacher", seed=0).rollout(30)["observation"]
    torch.testing.assert_close(spec.derived(real), real, atol=1e-5, rtol=0)
    assert spec.constant_dims == (4, 5) and bool((real[:, 4:6] == real[:1, 4:6]).all())
