"""GammaMVEEstimator: the spec §4 invariants, SAC integration, gradients and errors."""

import pytest
import torch
from _sac import ACT, OBS, make_sac_loss, reward_module, transitions
from tensordict.nn import TensorDictModule

from torchrl_gamma import FlowGammaModel, GammaModelModule, GammaMVEEstimator
from torchrl_gamma.validation import FiniteMDP


def small_flow():
    return FlowGammaModel(OBS, ACT, num_layers=2, num_bins=4, hidden_sizes=(16,))


def loss_outputs(loss, td, seed=0):
    torch.manual_seed(seed)
    return loss(td.clone())


# ---------------------------------------------------------------- invariant 1
@pytest.mark.parametrize("version", [1, 2])
def test_horizon_zero_is_exactly_sacs_td0(version):
    td = transitions()
    reference = make_sac_loss(version)
    expected = loss_outputs(reference, td)
    loss = make_sac_loss(version)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=0
    )
    loss.make_value_estimator(est)
    got = loss_outputs(loss, td)
    for key in ("loss_qvalue", "loss_actor", "loss_alpha"):
        assert torch.equal(got[key], expected[key]), key
    # and the estimator reproduces TorchRL's TD(0) formula on the value SAC put in the batch
    td2 = td.clone()
    td2["next", "state_value"] = torch.randn(32, 1)
    td2["next", "terminated"][:5] = True
    target = est.value_estimate(td2)
    manual = (
        td2["next", "reward"] + 0.99 * (~td2["next", "terminated"]) * td2["next", "state_value"]
    )
    torch.testing.assert_close(target, manual, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- invariant 3
def _finite_estimator(mdp, model_gamma, gamma, horizon, values, convention, m):
    # horizon_weighting="last": V̂_H alone, the closed form FiniteMDP.expanded_value computes
    return GammaMVEEstimator(
        gamma_model=mdp.gamma_model(model_gamma),
        actor_network=mdp.actor(),
        value_network=mdp.value_module(values),
        reward_network=mdp.reward_module(convention),
        gamma=gamma,
        model_gamma=model_gamma,
        horizon=horizon,
        num_samples=m,
        reward_convention=convention,
        horizon_weighting="last",
    )


def _mc_check(est, mdp, expected, rows=400):
    """Mean of `rows` independent estimates per state vs the exact value.

    Each row's estimate is an independent draw (its own a', rollouts and samples), so the
    mean's standard error is the empirical std / sqrt(rows); we allow 5 standard errors plus
    1e-4 for float32 arithmetic: a false failure has probability < 1e-6 per state.
    """
    states = torch.arange(mdp.num_states).repeat_interleave(rows)
    estimates = est.expand(mdp.one_hot(states)).value.double().reshape(mdp.num_states, rows)
    mean, sem = estimates.mean(1), estimates.std(1) / rows**0.5
    assert ((mean - expected).abs() <= 5 * sem + 1e-4).all(), (mean, expected, sem)
    return sem


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize("horizon", [0, 1, 3, 10])
def test_exact_gamma_model_recovers_true_values(convention, horizon):
    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 3, seed=3)
    gt, g = 0.9, 0.6
    v_true = mdp.values(gt, convention)
    est = _finite_estimator(mdp, g, gt, horizon, v_true, convention, m=4)
    if horizon == 0:  # exactly TD(0) with the value network: r + γ̃ (1 - terminated) V(s')
        from tensordict import TensorDict

        nxt = torch.arange(5)
        reward = torch.randn(5, 1)
        term = torch.tensor([False, True, False, False, True])[:, None]
        td = TensorDict(
            {
                "observation": mdp.one_hot(nxt),
                "action": torch.zeros(5, 3),
                "next": {
                    "observation": mdp.one_hot(nxt),
                    "reward": reward,
                    "done": term,
                    "terminated": term,
                },
            },
            [5],
        )
        expected = reward + gt * (~term) * v_true.float()[nxt, None]
        torch.testing.assert_close(est.value_estimate(td), expected, rtol=0, atol=1e-5)
        return
    _mc_check(est, mdp, v_true)


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize("horizon", [1, 3, 10])
def test_exact_gamma_model_matches_closed_form_for_any_bootstrap(convention, horizon):
    torch.manual_seed(1)
    mdp = FiniteMDP.random(5, 3, seed=4)
    gt, g = 0.95, 0.7
    v_other = torch.randn(5, dtype=torch.float64) * 3
    expected = mdp.expanded_value(g, gt, horizon, v_other, convention)
    assert not torch.allclose(expected, mdp.values(gt, convention), atol=0.1)  # a real check
    est = _finite_estimator(mdp, g, gt, horizon, v_other, convention, m=4)
    sem = _mc_check(est, mdp, expected)
    assert (sem < 0.2).all()  # the check is tight enough to see a wrong weight


def test_wrong_convention_is_biased():
    """Departure data read with the arrival formula is off by far more than MC error."""
    torch.manual_seed(2)
    mdp = FiniteMDP.random(5, 3, seed=5)
    gt, g = 0.9, 0.6
    v_true = mdp.values(gt, "departure")
    mdp.arrival_rewards = mdp.policy_rewards.clone()  # same reward table, other reading
    est = _finite_estimator(mdp, g, gt, 3, v_true, "arrival", m=4)
    states = torch.arange(5).repeat_interleave(400)
    mean = est.expand(mdp.one_hot(states)).value.double().reshape(5, 400).mean(1)
    assert (mean - v_true).abs().max() > 0.3


# ---------------------------------------------------------------- invariant 2
def test_single_step_model_gives_h_step_mve():
    """γ = 0 and a deterministic exact model: V̂ = Σ_{k<H} γ̃^k r(s_k, a_k) + γ̃^H V(s_H)."""
    S, A = 6, 2
    nxt = torch.tensor([[1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [0, 1]])
    P = torch.nn.functional.one_hot(nxt, S).double()
    pi = torch.tensor([[1.0, 0.0], [0.0, 1.0]] * 3, dtype=torch.float64)
    R = torch.randn(S, A, dtype=torch.float64)
    mdp = FiniteMDP(P, R, pi)
    V = torch.randn(S, dtype=torch.float64)
    gt, H = 0.9, 4
    est = _finite_estimator(mdp, 0.0, gt, H, V, "departure", m=1)
    got = est.expand(mdp.one_hot(torch.arange(S))).value.double()
    expected = torch.zeros(S, dtype=torch.float64)
    for s0 in range(S):
        s = s0
        for k in range(H):
            a = int(pi[s].argmax())
            expected[s0] += gt**k * R[s, a]
            s = int(nxt[s, a])
        expected[s0] += gt**H * V[s]
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)


# --------------------------------------------------------------- SAC wiring
@pytest.mark.parametrize("version", [1, 2])
def test_sac_gradients_with_gmve_targets(version):
    td = transitions()
    model = small_flow()
    reward = reward_module()
    loss = make_sac_loss(version)
    params_before = {id(p) for p in loss.parameters()}
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=model, reward_network=reward, model_gamma=0.8, horizon=2, num_samples=3
    )
    loss.make_value_estimator(est)
    assert {id(p) for p in loss.parameters()} == params_before  # nothing leaked in
    out = loss(td)
    (
        out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"] + out.get("loss_value", 0)
    ).backward()
    assert all(p.grad is None for p in model.parameters())
    for key, t in loss.target_qvalue_network_params.items(True, True):
        assert t.grad is None and not t.requires_grad, key
    reference = make_sac_loss(version)
    ref_out = reference(td)
    (
        ref_out["loss_qvalue"]
        + ref_out["loss_actor"]
        + ref_out["loss_alpha"]
        + ref_out.get("loss_value", 0)
    ).backward()
    got = {n: p.grad is not None for n, p in loss.named_parameters()}
    ref = {n: p.grad is not None for n, p in reference.named_parameters()}
    assert got == ref and any(got.values())


def test_sac_targets_use_the_gamma_model():
    td = transitions()
    loss = make_sac_loss(2)
    base = loss_outputs(loss, td)["loss_qvalue"]
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=1
    )
    loss.make_value_estimator(est)
    assert not torch.allclose(loss_outputs(loss, td)["loss_qvalue"], base)


def test_terminated_transitions_get_the_reward_only():
    term = torch.zeros(32, 1, dtype=torch.bool)
    term[::2] = True
    td = transitions(terminated=term)
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=2
    )
    target = est.value_estimate(td)
    assert torch.equal(target[::2], td["next", "reward"][::2])
    assert not torch.allclose(target[1::2], td["next", "reward"][1::2])


def test_entropy_bonus_enters_r_pi():
    """With SAC's α raised, the departure estimate changes by the entropy bonus."""
    td = transitions()
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=1
    )
    torch.manual_seed(0)
    a = est.value_estimate(td)
    with torch.no_grad():
        loss.log_alpha.fill_(2.0)
    torch.manual_seed(0)
    b = est.value_estimate(td)
    assert (b - a).abs().mean() > 0.1


def test_estimate_has_no_gradient_by_default():
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=2
    )
    assert not est.value_estimate(transitions()).requires_grad


class Shift(GammaModelModule):
    def sample(self, observation, action, num_samples=None):
        out = observation * 0.5
        return out if num_samples is None else out.expand(num_samples, *out.shape)


def test_sample_only_gamma_model_works():
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss,
        gamma_model=Shift(OBS, ACT),
        reward_network=reward_module(),
        model_gamma=0.5,
        horizon=3,
        num_samples=2,
    )
    assert est.value_estimate(transitions()).shape == (32, 1)


@pytest.mark.parametrize("batch", [(6,), (2, 5)])
def test_any_batch_shape(batch):
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.5, horizon=2
    )
    td = transitions(n=int(torch.tensor(batch).prod())).reshape(*batch)
    assert est.value_estimate(td).shape == (*batch, 1)


# -------------------------------------------------------------------- errors
def _kwargs(**over):
    mdp = FiniteMDP.random(4, 2)
    base = dict(
        gamma_model=mdp.gamma_model(0.5),
        actor_network=mdp.actor(),
        value_network=mdp.value_module(torch.zeros(4)),
        reward_network=mdp.reward_module(),
        gamma=0.9,
        model_gamma=0.5,
        horizon=1,
    )
    base.update(over)
    return base


@pytest.mark.parametrize(
    "over,match",
    [
        (
            {"model_gamma": 0.95},
            r"gamma \(the value discount γ̃=0.9\) must be >= model_gamma \(the γ-model's "
            r"discount γ=0.95\)",
        ),
        ({"horizon": -1}, r"horizon must be >= 0, got -1"),
        ({"num_samples": 0}, r"num_samples must be >= 1, got 0"),
        ({"reward_convention": "both"}, r"reward_convention must be one of .*got 'both'"),
        ({"gamma": 1.0}, r"gamma \(the value discount γ̃\) must be < 1, got 1.0"),
        (
            {"reward_network": TensorDictModule(lambda x: x, ["obs"], ["reward"])},
            r"reward_network reads \['obs'\], but the estimator only provides",
        ),
        (
            {"value_network": TensorDictModule(lambda x: x, [("next", "observation")], ["v"])},
            r"value_network reads",
        ),
        ({"actor_network": torch.nn.Linear(3, 1)}, r"actor_network must be a TensorDict module"),
        ({"value_network": None}, r"horizon > 0 needs a value_network"),
        ({"gamma_model": torch.nn.Linear(3, 3)}, r"gamma_model must be a GammaModelModule"),
    ],
)
def test_bad_configuration_raises(over, match):
    with pytest.raises(ValueError, match=match):
        GammaMVEEstimator(**_kwargs(**over))


def test_entropy_without_log_prob_raises():
    mdp = FiniteMDP.random(4, 2)
    actor = TensorDictModule(lambda o: o[..., :2], ["observation"], ["action"])
    est = GammaMVEEstimator(**_kwargs(actor_network=actor, entropy_coef=0.1))
    with pytest.raises(ValueError, match="entropy_coef is non-zero but the actor did not write"):
        est.expand(mdp.one_hot(torch.arange(4)))


def test_estimator_keys():
    est = GammaMVEEstimator(**_kwargs())
    assert est.tensor_keys.observation == "observation"
    assert est.tensor_keys.action == "action"
    assert est.tensor_keys.value == "state_value"
    assert est.tensor_keys.reward == "reward"
    with pytest.raises(ValueError, match="reads"):
        est.set_keys(observation="pixels")  # networks read "observation"


# ---------------------------------------------------------- TD(0) / γ-MVE mixture (issue 13)
def _sac_with_estimator(td0_weight=0.0):
    loss = make_sac_loss(2)
    est = GammaMVEEstimator.from_sac_loss(
        loss, gamma_model=small_flow(), reward_network=reward_module(), model_gamma=0.8, horizon=2
    )
    est.td0_weight = td0_weight
    return loss, est


def test_td0_weight_zero_is_the_plain_estimator_bit_for_bit():
    td = transitions()
    td["next", "state_value"] = torch.randn(32, 1)
    plain, mixed = _sac_with_estimator(), _sac_with_estimator(td0_weight=0.0)
    mixed[1].gamma_model.load_state_dict(plain[1].gamma_model.state_dict())
    torch.manual_seed(3)
    a = plain[1].value_estimate(td.clone())
    torch.manual_seed(3)
    b = mixed[1].value_estimate(td.clone())
    assert torch.equal(a, b)


def test_td0_weight_mixes_the_two_targets_convexly():
    td = transitions()
    td["next", "state_value"] = torch.randn(32, 1)
    loss, est = _sac_with_estimator()
    torch.manual_seed(3)
    gmve = est.value_estimate(td.clone())
    est.horizon = 0
    td0 = est.value_estimate(td.clone())
    est.horizon = 2
    est.td0_weight = 1.0  # all weight on TD(0): exactly TD(0), no γ-model sample drawn
    state = torch.get_rng_state()
    assert torch.equal(est.value_estimate(td.clone()), td0)
    assert torch.equal(torch.get_rng_state(), state)
    est.td0_weight = 0.25
    torch.manual_seed(3)
    torch.testing.assert_close(est.value_estimate(td.clone()), 0.25 * td0 + 0.75 * gmve)
    assert not torch.allclose(gmve, td0)  # the test can tell the candidates apart


@pytest.mark.parametrize("bad", [-0.1, 1.5, "0.5", True, None])
def test_bad_td0_weight_raises(bad):
    _, est = _sac_with_estimator()
    with pytest.raises(ValueError, match=r"td0_weight must be a number in \[0, 1\]"):
        est.td0_weight = bad
