"""`GammaModelValue`: exact on a finite MDP and a linear-Gaussian system, K rewards from one
sampling pass, shapes, keys and errors.

Monte-Carlo tolerances: the module's estimate is a mean over M independent rollouts, so its
standard deviation is sd(X) / √M with X one rollout's term. On the finite MDP sd(X) is exact
(second moments of the rollout's Markov chain on (s, a) pairs); on the linear-Gaussian system it
is estimated from an independent exact sample. Every comparison allows 5 standard deviations
per entry under a fixed seed; each test also checks that a wrong answer (the other reward
convention, a shifted tail value) lies outside that tolerance, so the tolerance can fail.
"""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch.nn import functional as F

from torchrl_gamma import GammaModelModule, GammaModelValue
from torchrl_gamma.functional import rollout_weights, terminal_weight
from torchrl_gamma.validation import FiniteMDP, LinearGaussianSystem

K = 3  # reward columns
Z_TOL = 5.0  # standard deviations allowed per entry
NUM_SAMPLES = 20_000
GAMMA = 0.8


# ----------------------------------------------------------------- finite MDP
@pytest.fixture(scope="module")
def mdp():
    return FiniteMDP.random(5, 3, seed=1)


@pytest.fixture(scope="module")
def rewards(mdp):
    """K departure rewards ``[S, A, K]`` and K arrival rewards ``[S, K]``."""
    g = torch.Generator().manual_seed(7)
    s, a = mdp.num_states, mdp.num_actions
    departure = torch.randn(s, a, K, generator=g, dtype=torch.float64)
    arrival = torch.randn(s, K, generator=g, dtype=torch.float64)
    return {"departure": departure, "arrival": arrival}


def reward_network(table, convention, out_key="reward"):
    table = table.float()
    if convention == "departure":
        fn = lambda obs, act: torch.einsum("...s,...a,sak->...k", obs, act, table)  # noqa: E731
        return TensorDictModule(fn, ["observation", "action"], [out_key])
    return TensorDictModule(lambda obs: obs @ table, ["observation"], [out_key])


def value_network(values):
    """A table ``V [S, K]`` as a value network writing ``state_value [*B, K]``."""
    table = torch.as_tensor(values).float()
    return TensorDictModule(lambda obs: obs @ table, ["observation"], ["state_value"])


def exact_values(mdp, table, gamma, convention):
    """V^π(γ) ``[S, K]`` for each column, from FiniteMDP's own linear solves."""
    cols = []
    for k in range(table.shape[-1]):
        if convention == "departure":
            one = FiniteMDP(mdp.P, table[..., k], mdp.pi)
        else:
            one = FiniteMDP(mdp.P, mdp.R, mdp.pi, arrival_rewards=table[:, k])
        cols.append(one.values(gamma, convention))
    return torch.stack(cols, -1)


def exact_q(mdp, table, gamma, convention):
    """Q^π(γ) ``[S, A, K]`` by the Bellman equation (not through a γ-model)."""
    v = exact_values(mdp, table, gamma, convention)
    if convention == "departure":  # r(s, a) + γ Σ_s' P(s'|s, a) V(s')
        return table + gamma * torch.einsum("sat,tk->sak", mdp.P, v)
    return torch.einsum("sat,tk->sak", mdp.P, table + gamma * v)  # E[r_e(s') + γ V(s')]


def rollout_moments(mdp, table, model_gamma, gamma, horizon, values, convention):
    """Exact mean and std of one rollout's estimate of Q(s, a), ``[S, A, K]`` each.

    One rollout's estimate is ``first + X`` with X = Σ_n f_n(z_n) over the Markov chain
    z_n = (s^n, a^n) of the rollout (kernel T[(s, a), (t, b)] = μ(t|s, a) π(b|t)):
    departure f_n = γ̃/(1-γ̃) α_n r(z_n) (+ w_H (V - r)(z_H)), arrival f_n = α_n/(1-γ̃) r_e
    (+ w_H V at n = H). Backward recursion of E[X | z_n] and E[X² | z_n].
    """
    s, a = mdp.num_states, mdp.num_actions
    steps = horizon if gamma > model_gamma else 1
    alpha = rollout_weights(model_gamma, gamma, steps)
    w_h = terminal_weight(model_gamma, gamma, steps)
    occupancy = mdp.state_action_occupancy(model_gamma)  # [S, A, S]
    kernel = torch.einsum("sat,tb->satb", occupancy, mdp.pi).reshape(s * a, s * a)
    v = torch.zeros(s, table.shape[-1], dtype=torch.float64) if values is None else values
    v_pair = v[:, None].expand(s, a, -1).reshape(s * a, -1)
    if convention == "departure":
        c = table.reshape(s * a, -1)
        scale, tail, first = gamma / (1 - gamma), w_h * (v_pair - c), table
    else:
        c = table[:, None].expand(s, a, -1).reshape(s * a, -1)
        scale, tail, first = 1 / (1 - gamma), w_h * v_pair, 0.0
    f = [scale * alpha[n] * c for n in range(steps)]
    f[-1] = f[-1] + tail
    m1, m2 = f[-1], f[-1] ** 2
    for fn in reversed(f[:-1]):
        tm1 = kernel @ m1
        m1, m2 = fn + tm1, fn**2 + 2 * fn * tm1 + kernel @ m2
    mean, second = kernel @ m1, kernel @ m2
    std = (second - mean**2).clamp_min(0).sqrt()
    return first + mean.reshape(s, a, -1), std.reshape(s, a, -1)


def all_pairs(mdp, batch=None):
    s, a = mdp.num_states, mdp.num_actions
    obs = mdp.one_hot(torch.arange(s).repeat_interleave(a))
    act = F.one_hot(torch.arange(a).repeat(s), a).float()
    batch = [s * a] if batch is None else batch
    return TensorDict(
        observation=obs.reshape(*batch, s), action=act.reshape(*batch, a), batch_size=batch
    )


def make_value(mdp, rewards, convention, *, gamma=None, horizon=0, values=None, **kw):
    kw.setdefault("num_samples", NUM_SAMPLES)
    return GammaModelValue(
        mdp.gamma_model(GAMMA),
        mdp.actor(),
        reward_network(rewards[convention], convention),
        model_gamma=GAMMA,
        gamma=gamma,
        horizon=horizon,
        value_network=None if values is None else value_network(values),
        reward_convention=kw.pop("reward_convention", convention),
        **kw,
    )


def q_table(module, mdp):
    out = module(all_pairs(mdp))["state_action_value"]
    return out.double().reshape(mdp.num_states, mdp.num_actions, -1)


CASES = [(None, 0), (0.9, 1), (0.95, 3)]  # (gamma, horizon)
OTHER = {"departure": "arrival", "arrival": "departure"}


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize(("gamma", "horizon"), CASES)
def test_rollout_moments_mean_is_exact_q(mdp, rewards, convention, gamma, horizon):
    # the formulas the module implements, in exact arithmetic: with V = V^π(γ̃) they are Q^π(γ̃)
    gt = GAMMA if gamma is None else gamma
    table = rewards[convention]
    v = exact_values(mdp, table, gt, convention)
    mean, _ = rollout_moments(mdp, table, GAMMA, gt, horizon, v, convention)
    torch.testing.assert_close(mean, exact_q(mdp, table, gt, convention), rtol=0, atol=1e-10)


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize(("gamma", "horizon"), CASES)
def test_exact_on_finite_mdp(mdp, rewards, convention, gamma, horizon):
    gt = GAMMA if gamma is None else gamma
    table = rewards[convention]
    v = None if gamma is None else exact_values(mdp, table, gt, convention)
    kw = {"gamma": gamma, "horizon": horizon, "values": v}
    q = q_table(make_value(mdp, rewards, convention, **kw), mdp)
    exact = exact_q(mdp, table, gt, convention)
    _, std = rollout_moments(mdp, table, GAMMA, gt, horizon, v, convention)
    tol = Z_TOL * std / NUM_SAMPLES**0.5
    assert q.shape == (mdp.num_states, mdp.num_actions, K)
    assert ((q - exact).abs() <= tol).all(), ((q - exact).abs() / tol).max()
    # the same rewards read under the other convention's formula are measurably wrong
    other = make_value(mdp, rewards, convention, reward_convention=OTHER[convention], **kw)
    assert ((q_table(other, mdp) - exact).abs() > tol).any()


@pytest.mark.parametrize("convention", ["departure", "arrival"])
def test_tail_reads_the_value_network(mdp, rewards, convention):
    # any V: the module is the closed form with that V, w_H (V + 1 - V) = w_H away from Q^π
    gt, horizon = 0.9, 2
    table = rewards[convention]
    v = exact_values(mdp, table, gt, convention) + 1.0
    q = q_table(make_value(mdp, rewards, convention, gamma=gt, horizon=horizon, values=v), mdp)
    mean, std = rollout_moments(mdp, table, GAMMA, gt, horizon, v, convention)
    tol = Z_TOL * std / NUM_SAMPLES**0.5
    assert ((q - mean).abs() <= tol).all(), ((q - mean).abs() / tol).max()
    w_h = float(terminal_weight(GAMMA, gt, horizon))
    torch.testing.assert_close(
        mean - exact_q(mdp, table, gt, convention), torch.full_like(mean, w_h)
    )
    assert (w_h > tol).all()


# ------------------------------------------------------------ linear-Gaussian
LG_GAMMA = 0.7
LG_COEF = torch.tensor([1.0, -0.5], dtype=torch.float64)  # a linear reward c·s


class OccupancySampler(GammaModelModule):
    """Exact samples of the linear-Gaussian system's closed-form γ-occupancy."""

    def __init__(self, system, model_gamma):
        super().__init__(system.observation_dim, system.action_dim)
        self.system, self.model_gamma = system, model_gamma

    def _sample(self, observation, action, num_samples):
        return self.system.sample_occupancy(observation, action, self.model_gamma, num_samples)


def lg_reward(obs, act, convention):
    """K = 2: a quadratic and a linear reward; departure adds action terms."""
    quad, lin = -obs.pow(2).sum(-1), obs @ LG_COEF.to(obs)
    if convention == "departure":
        quad, lin = quad - 0.1 * act.pow(2).sum(-1), lin + 0.5 * act.sum(-1)
    return torch.stack([quad, lin], -1)


def lg_reward_network(convention):
    if convention == "departure":
        return TensorDictModule(
            lambda o, a: lg_reward(o, a, convention), ["observation", "action"], ["reward"]
        )
    return TensorDictModule(lambda o: lg_reward(o, None, convention), ["observation"], ["reward"])


def lg_exact_q(system, obs, act, gamma, convention, steps=400):
    """Q^π as the time sum of E[r_π(s_t)] over the Gaussian marginals s_t ~ N(m_t, C_t)."""
    kg = system.K  # [U, D]
    m = obs @ system.A.T + act @ system.B.T  # m_1 [B, D]
    cov = system.process_cov.clone()  # C_1
    total = torch.zeros(*obs.shape[:-1], 2, dtype=torch.float64)
    for t in range(1, steps + 1):
        quad = -(m.pow(2).sum(-1) + cov.trace())  # E[-|s|²]
        lin = m @ LG_COEF
        if convention == "departure":  # a = K s + σ_π η
            mean_act = m @ kg.T
            act_sq = mean_act.pow(2).sum(-1) + (kg @ cov @ kg.T).trace()
            act_sq = act_sq + system.policy_std**2 * kg.shape[0]
            quad, lin = quad - 0.1 * act_sq, lin + 0.5 * mean_act.sum(-1)
            weight = gamma**t  # Σ_{t≥1} γ^t r_π(s_t)
        else:
            weight = gamma ** (t - 1)  # Σ_{t≥1} γ^{t-1} r_e(s_t)
        total = total + weight * torch.stack([quad, lin], -1)
        m, cov = m @ system.F.T, system.F @ cov @ system.F.T + system.Q
    if convention == "departure":
        total = total + lg_reward(obs, act, convention)
    return total


@pytest.mark.parametrize("convention", ["departure", "arrival"])
def test_exact_on_linear_gaussian(convention):
    system = LinearGaussianSystem.default()
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(4, 2, generator=g, dtype=torch.float64)
    act = 0.5 * torch.randn(4, 1, generator=g, dtype=torch.float64)
    exact = lg_exact_q(system, obs, act, LG_GAMMA, convention)

    def estimate(formula):
        module = GammaModelValue(
            OccupancySampler(system, LG_GAMMA),
            system.actor(),
            lg_reward_network(convention),
            model_gamma=LG_GAMMA,
            num_samples=NUM_SAMPLES,
            reward_convention=formula,
        )
        return module.action_value(obs.float(), act.float()).double()

    # sd of one sample's term, from an independent exact sample of the occupancy (its own
    # relative error, about 1/√(2 · 20,000) = 0.5%, is negligible against the 5σ margin)
    x = system.sample_occupancy(obs, act, LG_GAMMA, NUM_SAMPLES)  # [N, B, D]
    a_e = x @ system.K.T + system.policy_std * torch.randn(*x.shape[:-1], 1, dtype=x.dtype)
    scale = LG_GAMMA / (1 - LG_GAMMA) if convention == "departure" else 1 / (1 - LG_GAMMA)
    tol = Z_TOL * scale * lg_reward(x, a_e, convention).std(0) / NUM_SAMPLES**0.5
    q = estimate(convention)
    assert q.shape == (4, 2)
    assert ((q - exact).abs() <= tol).all(), ((q - exact).abs() / tol).max()
    assert ((estimate(OTHER[convention]) - exact).abs() > tol).any()


# -------------------------------------------------------- one sampling pass
class Counting(GammaModelModule):
    """Delegates to a γ-model and counts its ``sample`` calls."""

    def __init__(self, inner):
        super().__init__(inner.observation_dim, inner.action_dim)
        self.inner, self.calls = inner, 0

    def sample(self, observation, action, num_samples=None):
        self.calls += 1
        return self.inner.sample(observation, action, num_samples)


@pytest.mark.parametrize("convention", ["departure", "arrival"])
@pytest.mark.parametrize("k", [1, 16])
@pytest.mark.parametrize(("gamma", "horizon"), [(None, 0), (0.9, 3)])
def test_one_sampling_pass_for_any_number_of_rewards(mdp, convention, k, gamma, horizon):
    shape = (
        (mdp.num_states, mdp.num_actions, k) if convention == "departure" else (mdp.num_states, k)
    )
    table = torch.randn(*shape).float()
    reward_calls = []

    def count(*args):
        reward_calls.append(args[0].shape)
        return reward_network(table, convention).module(*args)

    in_keys = ["observation", "action"] if convention == "departure" else ["observation"]
    model = Counting(mdp.gamma_model(GAMMA))
    module = GammaModelValue(
        model,
        mdp.actor(),
        TensorDictModule(count, in_keys, ["reward"]),
        model_gamma=GAMMA,
        gamma=gamma,
        horizon=horizon,
        value_network=value_network(torch.zeros(mdp.num_states, k)),
        num_samples=8,
        reward_convention=convention,
    )
    out = module(all_pairs(mdp))["state_action_value"]
    assert out.shape == (15, k)
    assert model.calls == max(horizon, 1)  # one γ-model call per rollout step, whatever K
    # the reward network runs once on all M x B x H samples (+ once on the B start pairs)
    assert reward_calls[0][:-1] == (8, 15, max(horizon, 1))
    assert len(reward_calls) == (2 if convention == "departure" else 1)


def test_columns_share_one_set_of_samples(mdp, rewards):
    # same seed: column j of a K = 3 evaluation is the single-reward evaluation of column j
    table = rewards["departure"]
    torch.manual_seed(1)
    q_all = make_value(mdp, rewards, "departure", num_samples=64)(all_pairs(mdp))
    for j in range(K):
        torch.manual_seed(1)
        one = GammaModelValue(
            mdp.gamma_model(GAMMA),
            mdp.actor(),
            reward_network(table[..., j : j + 1], "departure"),
            model_gamma=GAMMA,
            num_samples=64,
        )
        q_one = one(all_pairs(mdp))["state_action_value"]
        torch.testing.assert_close(q_one[:, 0], q_all["state_action_value"][:, j])


# ------------------------------------------------------------ shapes and keys
@pytest.mark.parametrize("convention", ["departure", "arrival"])
def test_extra_batch_dims_match_the_flat_batch(mdp, rewards, convention):
    module = make_value(
        mdp,
        rewards,
        convention,
        gamma=0.9,
        horizon=2,
        values=torch.zeros(5, K),
        num_samples=16,
    )
    torch.manual_seed(2)
    flat = module(all_pairs(mdp))["state_action_value"]
    torch.manual_seed(2)
    nested = module(all_pairs(mdp, batch=[3, 5]))["state_action_value"]
    assert nested.shape == (3, 5, K)
    torch.testing.assert_close(nested.reshape(15, K), flat)
    single = module.action_value(mdp.one_hot(torch.tensor(0)), torch.tensor([1.0, 0.0, 0.0]))
    assert single.shape == (K,)


def test_equal_gammas_draw_one_step_whatever_the_horizon(mdp, rewards):
    def never(obs):
        raise AssertionError("the value network has weight w_H = 0 here")

    model = Counting(mdp.gamma_model(GAMMA))
    table = rewards["departure"]
    module = GammaModelValue(
        model,
        mdp.actor(),
        reward_network(table, "departure"),
        model_gamma=GAMMA,
        gamma=GAMMA,
        horizon=3,
        value_network=TensorDictModule(never, ["observation"], ["state_value"]),
        num_samples=16,
    )
    torch.manual_seed(3)
    q = module(all_pairs(mdp))["state_action_value"]
    torch.manual_seed(3)
    q0 = make_value(mdp, rewards, "departure", num_samples=16)(all_pairs(mdp))
    torch.testing.assert_close(q, q0["state_action_value"])
    assert model.calls == 1


def test_networks_are_held_by_reference(mdp):
    reward = TensorDictModule(torch.nn.Linear(5, 2), ["observation"], ["reward"])
    module = GammaModelValue(mdp.gamma_model(GAMMA), mdp.actor(), reward, model_gamma=GAMMA)
    assert list(module.parameters()) == [] and len(list(reward.parameters())) == 2
    assert module.reward_network is reward


def test_default_keys_and_set_keys(mdp, rewards):
    keys = GammaModelValue._AcceptedKeys()
    assert (keys.observation, keys.action, keys.reward, keys.value, keys.state_action_value) == (
        "observation",
        "action",
        "reward",
        "state_value",
        "state_action_value",
    )
    table = rewards["arrival"]
    module = GammaModelValue(
        mdp.gamma_model(GAMMA),
        mdp.actor(),
        reward_network(table, "arrival", out_key=("task", "rewards")),
        model_gamma=GAMMA,
        num_samples=4,
        reward_convention="arrival",
    )
    assert module.in_keys == ["observation", "action"]
    assert module.out_keys == ["state_action_value"]
    assert module.set_keys(reward=("task", "rewards"), state_action_value="q") is module
    assert module.out_keys == ["q"]
    assert module(all_pairs(mdp))["q"].shape == (15, K)
    with pytest.raises(ValueError, match=r"unknown key names \['rewards'\]; accepted"):
        module.set_keys(rewards="r")


# ------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"model_gamma": 1.0}, r"model_gamma .* must lie in \[0, 1\), got 1.0"),
        ({"model_gamma": -0.1}, r"must lie in \[0, 1\), got -0.1"),
        (
            {"gamma": 0.5},
            r"gamma \(the value discount γ̃=0.5\) must be >= model_gamma \(the γ-model's "
            r"discount γ=0.8\)",
        ),
        ({"gamma": 1.0, "horizon": 1}, r"gamma \(the value discount γ̃\) must be < 1, got 1.0"),
        ({"gamma": 0.9}, r"horizon=0 does not draw: pass horizon >= 1"),
        ({"horizon": -1}, r"horizon must be >= 0, got -1"),
        ({"horizon": 1.0}, r"horizon must be an integer, got 1.0; pass int\(horizon\)"),
        ({"num_samples": 0}, r"num_samples must be >= 1, got 0"),
        ({"reward_convention": "forward"}, r"must be one of \('departure', 'arrival'\), got 'fo"),
        ({"gamma_model": "mu"}, r"gamma_model must be a GammaModelModule, got str"),
        ({"actor_network": torch.nn.Identity()}, r"actor_network must be a TensorDict module"),
        ({"reward_network": print}, r"reward_network must be a TensorDict module, got builtin"),
    ],
)
def test_constructor_errors(mdp, rewards, kwargs, match):
    args = {
        "gamma_model": mdp.gamma_model(GAMMA),
        "actor_network": mdp.actor(),
        "reward_network": reward_network(rewards["departure"], "departure"),
        "model_gamma": GAMMA,
        **kwargs,
    }
    with pytest.raises(ValueError, match=match):
        GammaModelValue(
            args.pop("gamma_model"), args.pop("actor_network"), args.pop("reward_network"), **args
        )


def _zeros(out_key, k=None):
    """A network writing zeros ``[*B, k]`` (``[*B]`` when ``k`` is None) under ``out_key``."""
    shape = (lambda o: o.shape[:-1]) if k is None else (lambda o: (*o.shape[:-1], k))
    return TensorDictModule(lambda obs: torch.zeros(shape(obs)), ["observation"], [out_key])


@pytest.mark.parametrize(
    ("reward", "value", "match"),
    [
        (_zeros("rew", 2), None, r"reward_network did not write 'reward'; it wrote \[.*'rew'"),
        (
            _zeros("reward"),
            None,
            r"reward_network must write 'reward' of shape \[\*T, K\] = \[4, 15, 1, K\] on a batch "
            r"T = \[4, 15, 1\] \(one column per reward\), got \[4, 15, 1\]",
        ),
        (_zeros("reward", 2), _zeros("v", 2), r"value_network did not write 'state_value'"),
        (
            _zeros("reward", 2),
            _zeros("state_value", 1),
            r"value_network must write 'state_value' of shape \[\*T, K\] = \[4, 15, 1, 2\] on a "
            r"batch T = \[4, 15, 1\] \(one column per reward, as many as the reward network "
            r"wrote\), got \[4, 15, 1, 1\]",
        ),
    ],
    ids=["reward-key", "reward-shape", "value-key", "value-columns"],
)
def test_network_output_errors(mdp, reward, value, match):
    module = GammaModelValue(
        mdp.gamma_model(GAMMA),
        mdp.actor(),
        reward,
        model_gamma=GAMMA,
        gamma=0.9 if value is not None else None,
        horizon=1 if value is not None else 0,
        value_network=value,
        num_samples=4,
        reward_convention="arrival",
    )
    with pytest.raises(ValueError, match=match):
        module(all_pairs(mdp))
