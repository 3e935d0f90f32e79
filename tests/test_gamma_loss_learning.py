"""Learning correctness of GammaModelLoss on a linear-Gaussian system with a known γ-occupancy.

System (``LinearGaussianSystem.default()``): 2-D damped oscillator, 1-D linear-Gaussian policy.
Generative TD with the single-step kernel N(s', σ²I) has as fixed point the true γ-occupancy
with every mixture component smoothed by σ²I; the tests compare against that exact mixture.

Metric for flows: the gap between the true mixture's average log-likelihood of its own exact
samples and the model's, i.e. a Monte-Carlo estimate of KL(μ_true || μ_θ) (64 start pairs ×
200 samples: its standard error, measured, is about 0.01 nats).

What the tolerances must tell apart (computed exactly from the same mixtures in
`test_tolerances_separate_neighbouring_discounts`): a model of the *wrong discount* is
KL(μ_0.5 || μ_0.7) = 0.14 and KL(μ_0.9 || μ_0.8) = 0.18 nats away, and the untrained model
2.6–3.5 nats. Each flow case asserts two things of the trained model: its gap to μ_γ is below
the tolerance, and its gap to the neighbouring discount's occupancy μ_nb, scored on μ_nb's own
exact samples, is above 0.10. An exact model of μ_γ passes both (it scores KL(μ_0.7 || μ_0.5)
= 0.19 and KL(μ_0.8 || μ_0.9) = 0.15 on the second); an exact model of the neighbouring
discount fails the second (it scores 0 there) and, where the tolerance is below the
neighbour's distance, the first as well.

Budgets, from seeded single-thread measurements on this project's 2-core CPU (test seed 0,
seeds 1–3 for the margin; the numbers are in the comments): the smallest number of updates at
which every seed sits inside its tolerance with margin. The training recipe of the flow and
flow-matching cases is τ = 0.1, lr 3e-3, batch 1024 (it was τ = 0.02, lr 1e-3, batch 256 at
2,000–3,000 updates): at γ = 0.9 the slow part is the bootstrap propagating through the Polyak
target (mle after 1,000 updates at lr 3e-3, batch 1024: 0.36 nats at τ = 0.02, 0.10 at
τ = 0.05, 0.067 at τ = 0.1; the old recipe 0.55), and the flows' update cost is mostly
per-operation overhead, so the 4x batch costs about 1.3x per update. The learning checks are
marked slow.
"""

import pytest
import torch

from torchrl_gamma import FlowGammaModel, GammaModelLoss, GammaModelTrainer, GANGammaModel
from torchrl_gamma.validation import LinearGaussianSystem

SIGMA = 0.1


def transitions(system, n):
    return system.transitions(n)


def evaluation_set(system, gamma, seed=1234):
    g = torch.random.fork_rng()
    with g:
        torch.manual_seed(seed)
        s = torch.randn(64, 2)
        a = system.policy(s)
        x = system.sample_occupancy(s, a, gamma, 200, smoothing=SIGMA)
    return s, a, x


def train(
    model,
    objective,
    model_gamma,
    steps,
    *,
    tau,
    lr,
    batch,
    num_samples=1,
    betas=(0.9, 0.999),
    sample_gamma=None,
):
    system = LinearGaussianSystem.default()
    model.fit_normalization(torch.randn(2000, 2) * 1.5)
    loss = GammaModelLoss(
        model,
        actor_network=system.actor(),
        model_gamma=model_gamma,
        objective=objective,
        sigma=SIGMA,
        num_samples=num_samples,
        sample_gamma=sample_gamma,
    )
    trainer = GammaModelTrainer(loss, lr=lr, betas=betas, tau=tau)
    for _ in range(steps):
        trainer.step(transitions(system, batch))
    return system


def small_flow():
    # delta=False: the absolute targets the budgets and tolerances were measured with
    return FlowGammaModel(
        2, 1, num_layers=4, num_bins=8, hidden_sizes=(64, 64), delta=False, validate_args=False
    )


def _exact_kl(system, p, q):
    """KL(μ_p || μ_q) on μ_p's evaluation set (the flow cases' metric, exact model μ_q)."""
    s, a, x = evaluation_set(system, p)
    return float(
        (
            system.occupancy_log_prob(x, s, a, p, SIGMA)
            - system.occupancy_log_prob(x, s, a, q, SIGMA)
        ).mean()
    )


def test_tolerances_separate_neighbouring_discounts():
    """The distances the flow cases' thresholds are put against, both directions."""
    system = LinearGaussianSystem.default()
    kl = {
        (p, q): _exact_kl(system, p, q) for p, q in [(0.5, 0.7), (0.7, 0.5), (0.9, 0.8), (0.8, 0.9)]
    }
    # measured: 0.139, 0.189, 0.181, 0.147
    expected = {(0.5, 0.7): 0.14, (0.7, 0.5): 0.19, (0.9, 0.8): 0.18, (0.8, 0.9): 0.15}
    assert kl == pytest.approx(expected, abs=0.01)
    # an exact model of γ clears the floor of the second assertion; each tolerance is below what
    # an exact model of the neighbouring discount scores, except density-0.5's, whose exclusion
    # of μ_0.7 rests on the second assertion alone (see FLOW_CASES)
    for case in FLOW_CASES:
        _, gamma, neighbour, _, _, tol = case.values
        assert kl[neighbour, gamma] > WRONG_DISCOUNT_FLOOR
        if case.id != "density-0.5":
            assert kl[gamma, neighbour] > tol


def test_linear_gaussian_occupancy_matches_simulation():
    """The closed-form mixture is the law of s_Δ, Δ ~ Geom(1-γ), simulated step by step."""
    torch.manual_seed(0)
    system = LinearGaussianSystem.default()
    gamma, n = 0.8, 20_000
    s0 = torch.tensor([[1.0, -0.5]]).double().expand(n, 2)
    a0 = torch.tensor([[0.3]]).double().expand(n, 1)
    delay = torch.distributions.Geometric(probs=torch.tensor(1 - gamma)).sample((n,)).long() + 1
    state, out = system.step(s0, a0), torch.empty(n, 2, dtype=torch.float64)
    for t in range(1, int(delay.max()) + 1):
        hit = delay == t
        out[hit] = state[hit]
        state = system.step(state, system.policy(state.float()).double())
    exact = system.sample_occupancy(s0[:1].float(), a0[:1].float(), gamma, n)[:, 0].double()
    # means and covariances agree within Monte-Carlo error (std of the mean ~ 0.005 here)
    torch.testing.assert_close(out.mean(0), exact.mean(0), atol=0.03, rtol=0)
    torch.testing.assert_close(out.T.cov(), exact.T.cov(), atol=0.03, rtol=0)
    # and the density integrates the simulated samples to the same likelihood
    lp_sim = system.occupancy_log_prob(out[:, None].float(), s0[:1].float(), a0[:1].float(), gamma)
    lp_exact = system.occupancy_log_prob(
        exact[:, None].float(), s0[:1].float(), a0[:1].float(), gamma
    )
    assert float(lp_sim.mean()) == pytest.approx(float(lp_exact.mean()), abs=0.05)


# The floor for KL(μ_nb || μ_θ), the trained flow scored on the neighbouring discount's exact
# samples: an exact model of γ scores KL(μ_0.7 || μ_0.5) = 0.19 / KL(μ_0.8 || μ_0.9) = 0.15
# there, an exact model of the neighbouring discount 0.
WRONG_DISCOUNT_FLOOR = 0.10

# (objective, γ, neighbouring γ, updates, sample_gamma, tolerance in nats). Measured KL(μ_γ || μ_θ)
# at the budget on the test seed (seeds 1, 2, 3), then KL(μ_nb || μ_θ) of the same model, and
# what fewer updates give:
FLOW_CASES = [
    # 0.060 (0.072, 0.080, 0.043) < 0.10 < 0.14; against μ_0.7 0.27 (0.28, 0.31, 0.27);
    # 100 updates: 0.17, 250: 0.086 (too close to the tolerance on every seed). The same flow
    # trained at γ = 0.7 instead scores 0.22 and, against μ_0.7, 0.071: it fails both
    pytest.param("mle", 0.5, 0.7, 500, None, 0.10, id="mle-0.5"),
    # 0.114 (0.108, 0.125, 0.114); against μ_0.7 0.47 (0.48, 0.49, 0.48); 500 updates: 0.144.
    # The density regression levels off near μ_0.7's 0.14 (0.119 after 2,000 updates of the
    # old recipe; 0.09–0.14 after 750 with sample_gamma 0.7–0.99, a 128x128 16-bin flow, lr
    # 1e-3 or a 10x lower lr for the last 250), so no budget puts it clearly below 0.14: the
    # tolerance 0.15 is above it, and an exact γ = 0.7 model is excluded by the second
    # assertion alone (it scores 0 there).
    pytest.param("density", 0.5, 0.7, 750, None, 0.15, id="density-0.5"),
    # 0.073 (0.085, 0.092, 0.087) < 0.12 < 0.18; against μ_0.8 0.23 (0.23, 0.22, 0.21);
    # 500 updates: 0.12 (0.14, 0.17, 0.15)
    pytest.param("mle", 0.9, 0.8, 750, None, 0.12, id="mle-0.9"),
    # sample_gamma 0.99: 0.106 (0.104, 0.114, 0.101) < 0.15 < 0.18; against μ_0.8 0.26 (0.26,
    # 0.26, 0.26); 250 updates: 0.38, 500: 0.12 (0.12, 0.14, 0.13). With the default
    # sample_gamma = γ the model levels off nearer the wrong discount: 0.20–0.24 to μ_0.9 but
    # 0.12–0.15 to μ_0.8 (τ 0.02–0.1, lr 1e-3–3e-3, batch 256–1024, up to 3,000 updates; the
    # old recipe: 0.22 and 0.15 after 3,000), so it would fail both assertions here.
    pytest.param("density", 0.9, 0.8, 750, 0.99, 0.15, id="density-0.9"),
]


@pytest.mark.slow
@pytest.mark.parametrize("objective,gamma,neighbour,steps,sample_gamma,tol", FLOW_CASES)
def test_flow_learns_the_gamma_occupancy(objective, gamma, neighbour, steps, sample_gamma, tol):
    torch.manual_seed(0)
    model = small_flow()
    system = LinearGaussianSystem.default()
    s, a, x = evaluation_set(system, gamma)
    true_ll = system.occupancy_log_prob(x, s, a, gamma, SIGMA).mean()
    s_nb, a_nb, x_nb = evaluation_set(system, neighbour)
    true_ll_nb = system.occupancy_log_prob(x_nb, s_nb, a_nb, neighbour, SIGMA).mean()
    with torch.no_grad():
        model.fit_normalization(torch.randn(2000, 2) * 1.5)
        gap_before = float(true_ll - model.log_prob(x, s, a).mean())
    train(model, objective, gamma, steps, tau=0.1, lr=3e-3, batch=1024, sample_gamma=sample_gamma)
    with torch.no_grad():
        gap = float(true_ll - model.log_prob(x, s, a).mean())
        gap_nb = float(true_ll_nb - model.log_prob(x_nb, s_nb, a_nb).mean())
    assert gap_before > 2.0  # the untrained model is far off (measured 2.6–3.5) ...
    assert gap < tol, f"KL(true || model) = {gap:.3f} nats (before training {gap_before:.3f})"
    # ... and the trained one is not a model of the neighbouring discount
    assert gap_nb > WRONG_DISCOUNT_FLOOR, f"KL(μ_{neighbour} || model) = {gap_nb:.3f} nats"


# (objective, updates); measured at that budget on the test seed (seeds 1, 2, 3): mean error,
# per-dim spread ratio, mean error against μ_0.7
GAN_CASES = [
    # 0.084 (0.112, 0.104, 0.083); 1.02–1.09 (0.74–0.93, 1.05–1.25, 0.70–0.90); 0.16 (0.19,
    # 0.21, 0.19). 750 updates: spread 2.0–2.6x on two of the seeds
    pytest.param("gan", 1000, id="gan"),
    # 0.052 (0.040, 0.065, 0.067); 0.90–0.96 (0.76–0.86, 0.96–1.10, 0.84–0.85); 0.16 (0.16,
    # 0.16, 0.19). 1,000 updates: spread 1.8–1.9x (1.75x, 3.0x on seeds 1 and 2)
    pytest.param("lsgan", 1500, id="lsgan"),
]


@pytest.mark.slow
@pytest.mark.parametrize("objective,steps", GAN_CASES)
def test_gan_moves_moments_to_the_truth(objective, steps):
    """Mean and spread of GAN samples against the exact occupancy at γ = 0.5.

    Tolerances: mean error (absolute, averaged over start pairs and dims) below 0.2, where the
    untrained model is 0.63 off and an independent exact sample set 0.022; per-dim spread
    within [0.35, 1.5]x the truth, where a collapsed generator is ~0.1x and an under-trained
    one overshoots (2–3x after 500–1,000 updates). GANs are mode-seeking and under-disperse
    once trained (0.6–0.85x after 1,500–2,000 updates). These moments alone do not tell
    γ = 0.5 from 0.7 (exact μ_0.7: mean error 0.15, spread 1.25–1.44x, both inside), so the
    samples' means must also be nearer μ_0.5's than μ_0.7's (exact μ_0.7 scores 0.15 against
    0.02 there); measured margins in GAN_CASES. The same generator trained at γ = 0.7 instead
    (gan, 1,000 updates) fails all three: mean error 0.21, against μ_0.7 0.11, spread
    1.5–2.0x. The flow tests above are the tight ones.

    Budgets: 16 target samples per transition instead of 64 (which ran 3,000 updates) cost
    about a third as much per update for a similar trajectory (seed 0, mean error: gan at
    1,000 updates 0.084 against 0.053 with 64; lsgan at 1,500 0.052 against 0.045).
    """
    torch.manual_seed(0)
    # delta=False: the absolute targets the budgets and tolerances were measured with
    model = GANGammaModel(2, 1, hidden_sizes=(64, 64), delta=False, validate_args=False)
    system = LinearGaussianSystem.default()
    s, a, x = evaluation_set(system, 0.5)
    _, _, x_nb = evaluation_set(system, 0.7)  # the same start pairs
    with torch.no_grad():
        model.fit_normalization(torch.randn(2000, 2) * 1.5)
        before = (model.sample(s, a, num_samples=200).mean(0) - x.mean(0)).abs().mean()
    train(
        model, objective, 0.5, steps, tau=0.05, lr=1e-4, batch=64, num_samples=16, betas=(0.5, 0.9)
    )
    with torch.no_grad():
        y = model.sample(s, a, num_samples=200)
    mean_err = float((y.mean(0) - x.mean(0)).abs().mean())
    mean_err_nb = float((y.mean(0) - x_nb.mean(0)).abs().mean())
    ratio = y.std(0).mean(0) / x.std(0).mean(0)
    assert float(before) > 0.3
    assert mean_err < 0.2, f"mean error {mean_err:.3f} (before {float(before):.3f})"
    assert ((ratio > 0.35) & (ratio < 1.5)).all(), f"spread ratio {ratio.tolist()}"
    assert mean_err < mean_err_nb, f"mean error {mean_err:.3f}, against μ_0.7 {mean_err_nb:.3f}"


def _mean_energy_distance(x, y):
    """Squared energy distance between [N, K, D] sample sets, averaged over the K starts."""
    from torchrl_gamma.functional import energy_distance

    k = x.shape[1]
    return sum(float(energy_distance(x[:, i].double(), y[:, i].double())) for i in range(k)) / k


@pytest.mark.slow
def test_flow_matching_td2_cfm_learns_the_occupancy_at_gamma_0_9():
    """TD²-CFM on the linear-Gaussian system, γ = 0.9, 750 updates (FlowMatchingGammaModel,
    64x64 SiLU field, 4 midpoint steps, lr 3e-3, τ = 0.1, batch 1024).

    Metric: squared energy distance to exact occupancy samples (16 starts x 400), averaged over
    starts. What it must tell apart: the true γ = 0.8 occupancy is 0.084 away, untrained ~1.3,
    and two independent exact sample sets 2e-5. Tolerance 0.05. Measured (seeded): 0.034 after
    750 updates (seeds 1, 2, 3: 0.035, 0.038, 0.040); 250 updates: 0.12, 500: 0.048
    (0.047–0.048 on the other seeds, too close). The old recipe (lr 1e-3, τ = 0.02, batch 256)
    needed 3,000 updates for 0.037 (1,500: 0.077). The same model is 0.077 (0.080, 0.076,
    0.096) from the γ = 0.8 truth, asserted above 0.04: an exact γ = 0.9 model scores 0.084
    there, an exact γ = 0.8 one 0. The same field trained at γ = 0.8 instead scores 0.118 and
    0.017: it fails both.
    """
    from torchrl_gamma import FlowMatchingGammaModel

    torch.manual_seed(0)
    system = LinearGaussianSystem.default()
    s = torch.randn(16, 2)
    a = system.policy(s)
    truth = system.sample_occupancy(s, a, 0.9, 400, smoothing=SIGMA)
    truth_nb = system.sample_occupancy(s, a, 0.8, 400, smoothing=SIGMA)
    assert _mean_energy_distance(truth, truth_nb) > 0.07
    torch.manual_seed(0)
    model = FlowMatchingGammaModel(2, 1, hidden_sizes=(64, 64), num_steps=4, validate_args=False)
    train(model, "td2_cfm", 0.9, 750, tau=0.1, lr=3e-3, batch=1024)
    with torch.no_grad():
        x = model.sample(s, a, num_samples=400)
    distance = _mean_energy_distance(x, truth)
    distance_nb = _mean_energy_distance(x, truth_nb)
    assert distance < 0.05, f"energy distance to the γ = 0.9 truth {distance:.4f}"
    assert distance_nb > 0.04, f"energy distance to the γ = 0.8 truth {distance_nb:.4f}"
