"""Flow-matching γ-model: integrators, the Gaussian closed form, TD-CFM / TD²-CFM targets."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_gamma import FlowGammaModel, FlowMatchingGammaModel, GammaModelLoss
from torchrl_gamma.functional import gaussian_marginal_velocity, integrate, linear_path


# ------------------------------------------------------------------------- integrators
@pytest.mark.parametrize("method,order", [("euler", 1), ("midpoint", 2)])
def test_integrator_convergence_order(method, order):
    """du/dt = -u from 1: the error shrinks by 2^order when the step count doubles."""
    exact = torch.exp(torch.tensor(-1.0, dtype=torch.float64))
    errors = [
        float(
            (
                integrate(lambda u, t: -u, torch.ones(1, 1, dtype=torch.float64), 1.0, n, method)
                - exact
            ).abs()
        )
        for n in (16, 32)
    ]
    assert errors[0] / errors[1] == pytest.approx(2**order, rel=0.1)


def test_integrate_per_row_end_time_and_errors():
    """du/dt = 1 integrates exactly to u0 + t_end, row by row."""
    t_end = torch.tensor([[0.2], [0.7], [1.0]])
    u = integrate(lambda u, t: torch.ones_like(u), torch.zeros(3, 2), t_end, 3, "euler")
    torch.testing.assert_close(u, t_end.expand(3, 2))
    # time-dependent field du/dt = 2t: u(t) = t², exact for midpoint
    u = integrate(lambda u, t: 2 * t.expand_as(u), torch.zeros(3, 1), t_end, 5, "midpoint")
    torch.testing.assert_close(u, t_end**2)
    with pytest.raises(ValueError, match="method must be one of"):
        integrate(lambda u, t: u, torch.zeros(1, 1), method="rk4")
    with pytest.raises(ValueError, match="num_steps"):
        integrate(lambda u, t: u, torch.zeros(1, 1), num_steps=0)


# ------------------------------------------------------------------ Gaussian closed form
def _ols(points, targets):
    """Per-dimension least squares target ≈ a + k * point; returns (a, k) as [D] tensors."""
    p, y = points.reshape(-1, points.shape[-1]).double(), targets.reshape(-1, points.shape[-1])
    y = y.double()
    pc, yc = p - p.mean(0), y - y.mean(0)
    k = (pc * yc).mean(0) / pc.pow(2).mean(0)
    return y.mean(0) - k * p.mean(0), k


def _closed_form(t, mean, std):
    """Intercept and slope of the marginal field at time t (see gaussian_marginal_velocity)."""
    k = (t * std**2 - (1 - t)) / ((1 - t) ** 2 + t**2 * std**2)
    return mean - k * t * mean, k


def test_marginal_velocity_is_the_conditional_expectation_of_the_path_velocity():
    """Regressing u1 - u0 on u_t (independent Gaussian ends) recovers the closed form.
    200k pairs: the slope's standard error is ~3e-3; 0.03 allowed."""
    g = torch.Generator().manual_seed(0)
    mean, std, t = torch.tensor([2.0, -1.0]), torch.tensor([0.5, 1.5]), 0.3
    u0 = torch.randn(200_000, 2, generator=g)
    u1 = mean + std * torch.randn(200_000, 2, generator=g)
    ut, v = linear_path(u0, u1, torch.full((200_000, 1), t))
    a, k = _ols(ut, v)
    a_exact, k_exact = _closed_form(t, mean, std)
    torch.testing.assert_close(k.float(), k_exact, atol=0.03, rtol=0)
    torch.testing.assert_close(a.float(), a_exact, atol=0.03, rtol=0)
    torch.testing.assert_close(
        gaussian_marginal_velocity(ut[:5], torch.full((5, 1), t), mean, std),
        a_exact + k_exact * ut[:5],
    )


def test_marginal_field_transports_noise_to_the_gaussian_exactly():
    """Its flow is the affine map u0 -> m + s u0 (checked to the integrator's accuracy)."""
    mean, std = torch.tensor([2.0, -1.0]), torch.tensor([0.5, 1.5])
    u0 = torch.randn(100, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    u1 = integrate(lambda u, t: gaussian_marginal_velocity(u, t, mean, std), u0, 1.0, 200)
    torch.testing.assert_close(u1, mean + std * u0, atol=1e-4, rtol=0)


# --------------------------------------------------------------- the loss's regression pairs
class AnalyticField(FlowMatchingGammaModel):
    """A flow-matching γ-model whose field is the closed form for N(m̄, s̄²) (in its latent),
    whatever (s, a): its samples are exactly (m̄ + s̄ u0) relative to s (delta targets)."""

    M, S = torch.tensor([0.5, -0.3]), torch.tensor([0.4, 0.8])

    def field(self, u, t, context):
        return gaussian_marginal_velocity(u, t.expand(*u.shape[:-1], 1), self.M, self.S)


def _loss(objective, model=None, num_samples=20_000, sigma=0.1, model_gamma=0.9):
    model = model or AnalyticField(2, 1, hidden_sizes=(4,), num_steps=50, validate_args=False)
    actor = TensorDictModule(torch.nn.Linear(2, 1), ["observation"], ["action"])
    return GammaModelLoss(
        model,
        actor_network=actor,
        model_gamma=model_gamma,
        objective=objective,
        sigma=sigma,
        num_samples=num_samples,
    )


S_, A_, S2_ = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.3]]), torch.tensor([[1.5, 1.0]])
C = S2_ - S_  # the latent shift between the target (relative to s') and the model (to s)


@pytest.mark.parametrize("objective", ["td_cfm", "td_cfm_c", "td2_cfm"])
def test_single_step_targets_match_the_closed_form_field(objective):
    """Single-step endpoints u1 = (s' + σε) - s ~ N(s' - s, σ²): regressing the targets on the
    points at t = 0.6 gives the closed-form field of that Gaussian (0.03, as above)."""
    torch.manual_seed(0)
    pairs = _loss(objective).flow_matching_pairs(S_, A_, S2_, A_, t=torch.tensor(0.6))
    a, k = _ols(*pairs["single"])
    a_exact, k_exact = _closed_form(0.6, C[0], torch.full((2,), 0.1))
    torch.testing.assert_close(k.float(), k_exact, atol=0.03, rtol=0)
    torch.testing.assert_close(a.float(), a_exact, atol=0.03, rtol=0)


def test_td_cfm_bootstrap_targets_regress_to_the_shifted_target_field():
    """td_cfm: endpoints are the target model's samples m̄ + s̄ u0 + c, fresh path noise; the
    conditional mean of the targets is the closed-form field of N(m̄ + c, s̄²)."""
    torch.manual_seed(0)
    pairs = _loss("td_cfm").flow_matching_pairs(S_, A_, S2_, A_, t=torch.tensor(0.6))
    a, k = _ols(*pairs["bootstrap"])
    a_exact, k_exact = _closed_form(0.6, AnalyticField.M + C[0], AnalyticField.S)
    torch.testing.assert_close(k.float(), k_exact, atol=0.03, rtol=0)
    torch.testing.assert_close(a.float(), a_exact, atol=0.03, rtol=0)


def test_td2_cfm_targets_are_the_target_field_itself_exactly():
    """td2_cfm: each target *is* the marginal field of N(m̄ + c, s̄²) at its point (no
    regression noise at all), and the points follow the marginal path N(t(m̄+c), ·)."""
    torch.manual_seed(0)
    t = torch.rand(20_000, 1, 1)
    pairs = _loss("td2_cfm").flow_matching_pairs(S_, A_, S2_, A_, t=t)
    u, v = pairs["bootstrap"]
    mean = AnalyticField.M + C[0]
    expected = gaussian_marginal_velocity(u, pairs["t"], mean, AnalyticField.S)
    torch.testing.assert_close(v, expected, atol=1e-5, rtol=1e-5)
    z = (u - pairs["t"] * mean) / (
        (1 - pairs["t"]) ** 2 + pairs["t"] ** 2 * AnalyticField.S**2
    ).sqrt()
    assert float(z.mean().abs()) < 0.03 and float(z.std()) == pytest.approx(1.0, abs=0.03)


def test_coupled_td_cfm_targets_follow_the_straight_noise_to_sample_line():
    """td_cfm_c: the path starts at the noise ū0 that produced the endpoint m̄ + c + s̄ ū0, so
    the target m̄ + c + (s̄ - 1) ū0 is a function of the point (no averaging needed)."""
    torch.manual_seed(0)
    t = 0.6
    pairs = _loss("td_cfm_c", num_samples=500).flow_matching_pairs(
        S_, A_, S2_, A_, t=torch.tensor(t)
    )
    u, v = pairs["bootstrap"]
    mean, s = AnalyticField.M + C[0], AnalyticField.S
    noise = (u - t * mean) / (1 - t + t * s)
    torch.testing.assert_close(v, mean + (s - 1) * noise, atol=1e-4, rtol=0)


# ------------------------------------------------------------------------ loss mechanics
def _batch(n=32, terminated=False):
    return TensorDict(
        {
            "observation": torch.randn(n, 2),
            "action": torch.randn(n, 1),
            ("next", "observation"): torch.randn(n, 2),
            ("next", "terminated"): torch.full((n, 1), terminated),
        },
        [n],
    )


@pytest.mark.parametrize("objective", ["td_cfm", "td_cfm_c", "td2_cfm"])
def test_gradients_reach_the_model_only(objective):
    model = FlowMatchingGammaModel(2, 1, hidden_sizes=(16,), num_steps=3)
    loss = _loss(objective, model=model, num_samples=2)
    out = loss(_batch())
    out["loss_gamma_model"].backward()
    params = [p for p in loss.gamma_model_params.values(True, True) if p.requires_grad]
    assert params and all(p.grad is not None and p.grad.abs().sum() > 0 for p in params)
    assert not any(p.requires_grad for p in loss.target_gamma_model_params.values(True, True))
    assert set(out.keys()) >= {"loss_single_step", "loss_bootstrap", "bootstrap_fraction"}
    assert float(out["bootstrap_fraction"]) == pytest.approx(0.9)


def test_terminated_transitions_put_all_weight_on_the_single_step_term():
    torch.manual_seed(0)
    model = FlowMatchingGammaModel(2, 1, hidden_sizes=(16,), num_steps=3)
    loss = _loss("td2_cfm", model=model, num_samples=2)
    torch.manual_seed(1)
    out = loss(_batch(terminated=True))
    assert float(out["bootstrap_fraction"]) == 0.0
    torch.testing.assert_close(out["loss_gamma_model"], out["loss_single_step"])


def test_flow_matching_objective_errors():
    with pytest.raises(ValueError, match="needs a flow-matching γ-model"):
        _loss("td2_cfm", model=FlowGammaModel(2, 1, num_layers=2, hidden_sizes=(8,)))
    model = FlowMatchingGammaModel(2, 1, hidden_sizes=(8,), num_steps=2)
    loss = _loss("td2_cfm", model=model, num_samples=1)
    model.fit_normalization(torch.randn(100, 2) * 3)  # after the loss copied the target
    with pytest.raises(RuntimeError, match="share the normalisation"):
        loss(_batch())
    with pytest.raises(NotImplementedError, match="no tractable density"):
        model.log_prob(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 1))
    with pytest.raises(ValueError, match="objective 'density' needs a γ-model with a density"):
        _loss("density", model=model)
    with pytest.raises(ValueError, match="method must be one of"):
        FlowMatchingGammaModel(2, 1, method="rk4")


def test_sampling_accuracy_improves_with_integration_steps():
    """With the analytic field, samples approach the exact m̄ + s̄ u0 as steps grow (the
    speed/quality knob): Euler error ~1/steps."""
    model = AnalyticField(2, 1, hidden_sizes=(4,), method="euler", validate_args=False)
    obs, act = torch.zeros(1, 2), torch.zeros(1, 1)
    errors = []
    for steps in (2, 8, 32):
        model.num_steps = steps
        torch.manual_seed(0)
        x = model.sample(obs, act, num_samples=2000)
        torch.manual_seed(0)
        u0 = torch.randn(2000, 1, 2)
        errors.append(float((x - (AnalyticField.M + AnalyticField.S * u0)).abs().mean()))
    assert errors[0] > 2 * errors[1] > 4 * errors[2]
