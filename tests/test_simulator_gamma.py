"""Batched torch dynamics equal Gymnasium's step; `SimulatorGammaModel` samples μ(·|s, a; γ)
exactly (γ = 0: the next observation; γ = 0.9: the Monte-Carlo occupancy) under a live actor."""

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule

from torchrl_gamma.envs import ENVIRONMENTS, make_gym_env
from torchrl_gamma.functional import energy_distance
from torchrl_gamma.validation import DYNAMICS, SimulatorGammaModel, monte_carlo_occupancy
from torchrl_gamma.validation.monte_carlo import set_state

ENVS = ["pendulum", "mountaincar", "acrobot"]


def _visited(env_name, n=64, seed=0):
    """Observations and actions of a random-action Gymnasium trajectory, and its next obs."""
    env = make_gym_env(env_name)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = []
    for _ in range(n):
        action = env.action_space.sample() * 1.5  # also outside the box: the step clips
        state = np.array(env.unwrapped.state, dtype=np.float64)
        nxt, *_ = env.step(action)
        rows.append((obs, action, state, nxt))
        obs = nxt
    obs, act, states, nxt = map(np.stack, zip(*rows, strict=True))
    return torch.as_tensor(obs), torch.as_tensor(act, dtype=torch.float32), states, nxt


def _constant_actor(value):
    net = torch.nn.Linear(1, 1)
    torch.nn.init.zeros_(net.weight)
    torch.nn.init.constant_(net.bias, value)
    return TensorDictModule(lambda o: net(o[..., :1] * 0), ["observation"], ["action"]), net


@pytest.mark.parametrize("env_name", ENVS)
def test_batched_step_equals_gymnasium(env_name):
    dyn = DYNAMICS[env_name]
    obs, act, states, nxt = _visited(env_name)
    state = torch.as_tensor(states)  # Gymnasium's state layout (Pendulum's θ is not wrapped)
    round_trip = dyn.observation(dyn.state_from_observation(obs.double()))
    torch.testing.assert_close(round_trip, obs.double(), atol=1e-6, rtol=0)
    new, terminated = dyn.step(state, act.double())
    # Gymnasium returns float32 observations (and MountainCar steps in float32)
    tol = 1e-5 if env_name == "mountaincar" else 1e-6
    torch.testing.assert_close(
        dyn.observation(new), torch.as_tensor(nxt).double(), atol=tol, rtol=1e-6
    )
    assert terminated.dtype == torch.bool and terminated.shape == (len(states),)


@pytest.mark.parametrize("env_name", ENVS)
def test_gamma_zero_is_gymnasium_next_observation(env_name):
    """From the state an observation encodes, one step with the given action."""
    obs, act, _, _ = _visited(env_name, n=32)
    spec = ENVIRONMENTS[env_name]
    env = make_gym_env(env_name)
    env.reset(seed=0)
    expected = []
    for o, a in zip(obs.numpy(), act.numpy(), strict=True):
        set_state(env, spec.state_from_observation(o.astype(np.float64)))
        expected.append(env.step(a)[0])
    actor, _ = _constant_actor(0.0)
    oracle = SimulatorGammaModel(env_name, actor, model_gamma=0.0)
    got = oracle.sample(obs, act)
    assert got.shape == obs.shape and got.dtype == torch.float32
    torch.testing.assert_close(got, torch.as_tensor(np.stack(expected)), atol=1e-5, rtol=0)


def test_mountaincar_goal_is_absorbing():
    actor, _ = _constant_actor(1.0)
    oracle = SimulatorGammaModel("mountaincar", actor, model_gamma=0.99)
    at_goal = torch.tensor([[0.5, 0.05]])  # past the goal, moving right: terminates at once
    samples = oracle.sample(at_goal, torch.ones(1, 1), num_samples=50)
    first, _ = DYNAMICS["mountaincar"].step(at_goal.double(), torch.ones(1, 1).double())
    assert torch.allclose(samples, first.float().expand_as(samples))


def test_gamma_09_matches_monte_carlo_occupancy():
    """Energy distance to the Gymnasium Monte-Carlo samples, against the γ = 0.8 occupancy
    (a nearby law the test must tell apart) from the same starts."""
    torch.manual_seed(0)
    policy_net = torch.nn.Sequential(
        torch.nn.Linear(3, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1)
    )

    def actor_fn(o):
        return 2 * torch.tanh(policy_net(o)) + 0.3 * torch.randn(*o.shape[:-1], 1)

    actor = TensorDictModule(actor_fn, ["observation"], ["action"])
    obs, act, _, _ = _visited("pendulum", n=4, seed=3)
    spec = ENVIRONMENTS["pendulum"]
    states = spec.state_from_observation(obs.double().numpy())

    def policy(o):
        with torch.no_grad():
            return actor_fn(torch.as_tensor(o, dtype=torch.float32)).numpy()

    kw = dict(num_samples=400, seed=0)
    truth = monte_carlo_occupancy(
        lambda: make_gym_env("pendulum"), policy, states, act.numpy(), 0.9, **kw
    )
    near = monte_carlo_occupancy(
        lambda: make_gym_env("pendulum"), policy, states, act.numpy(), 0.8, **kw
    )
    oracle = SimulatorGammaModel("pendulum", actor, model_gamma=0.9)
    assert oracle.model_gamma == 0.9
    oracle = oracle.sample(obs, act, num_samples=400)
    for k in range(len(obs)):
        ours = float(energy_distance(oracle[:, k].double(), torch.as_tensor(truth[k])))
        other = float(energy_distance(torch.as_tensor(near[k]), torch.as_tensor(truth[k])))
        assert ours < 0.02 and ours < other / 3, (k, ours, other)


def test_follows_the_actor_as_it_changes():
    actor, net = _constant_actor(2.0)
    oracle = SimulatorGammaModel("pendulum", actor, model_gamma=0.8)
    obs = torch.tensor([[0.0, 1.0, 0.0]]).expand(200, 3)  # horizontal, at rest
    act = torch.zeros(200, 1)
    torch.manual_seed(0)
    pushed = oracle.sample(obs, act)
    with torch.no_grad():
        net.bias.fill_(-2.0)  # train the actor in place: the oracle must follow
    torch.manual_seed(0)
    pulled = oracle.sample(obs, act)
    fresh, _ = _constant_actor(-2.0)
    torch.manual_seed(0)
    reference = SimulatorGammaModel("pendulum", fresh, model_gamma=0.8).sample(obs, act)
    assert torch.equal(pulled, reference)
    assert pushed[:, 2].mean() > pulled[:, 2].mean() + 0.5  # opposite torques, opposite spins


def test_delays_are_geometric():
    actor, _ = _constant_actor(0.0)
    d = SimulatorGammaModel("pendulum", actor, model_gamma=0.8).delays(200_000).double()
    assert d.min() == 1
    assert float(d.mean()) == pytest.approx(1 / (1 - 0.8), rel=0.01)
    assert float((d == 1).double().mean()) == pytest.approx(0.2, abs=0.005)


def test_bad_input_raises():
    actor, _ = _constant_actor(0.0)
    with pytest.raises(ValueError, match="no batched simulator for env 'reacher'"):
        SimulatorGammaModel("reacher", actor, model_gamma=0.5)
    with pytest.raises(ValueError, match=r"model_gamma .* must lie in \[0, 1\), got 1.0"):
        SimulatorGammaModel("pendulum", actor, model_gamma=1.0)
    oracle = SimulatorGammaModel("pendulum", actor, model_gamma=0.5)
    with pytest.raises(ValueError, match=r"observation must have shape \[\*batch, 3\]"):
        oracle.sample(torch.zeros(4, 6), torch.zeros(4, 1))  # an Acrobot observation
