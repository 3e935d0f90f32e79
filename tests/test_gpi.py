"""Generalised policy improvement over γ-models: exact on finite MDPs, a TorchRL actor."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch.nn import functional as F
from torchrl.collectors import Collector

from benchmarks.speed.gpi import actors
from torchrl_gamma import GaussianGammaModel, GPIPolicy, PendulumReward
from torchrl_gamma.envs import make_env
from torchrl_gamma.validation import FiniteMDP

S, A, G = 6, 3, 0.5
M = 20_000  # rollouts per candidate: a Q's sd ≤ γ/(1-γ) · max|r| / √M ≈ 0.02 here


def mdps(n, seed=3):
    """N policies on one MDP (its transitions and rewards), each a FiniteMDP of its own."""
    base = FiniteMDP.random(S, A, seed=seed)
    g = torch.Generator().manual_seed(seed + 100)
    out = []
    for _ in range(n):
        e = -torch.rand(S, A, generator=g, dtype=torch.float64).log()
        out.append(FiniteMDP(base.P, base.R, e / e.sum(-1, keepdim=True), base.arrival_rewards))
    return out


def every_action(observation):
    eye = torch.eye(A)
    return eye[:, None, :].expand(A, *observation.shape[:-1], A)


def exact_q(mdp):
    return mdp.R + G * mdp.P @ mdp.values(G)  # [S, A]


def gpi_over(models, **kw):
    pairs = [(m.actor(), m.gamma_model(G)) for m in models]
    return GPIPolicy(pairs, models[0].reward_module(), model_gamma=G, num_samples=M, **kw)


def act_everywhere(gpi):
    td = TensorDict(observation=F.one_hot(torch.arange(S), S).float(), batch_size=[S])
    return gpi(td)["action"].argmax(-1)


def values_of(actions, like):
    """V at γ of the deterministic policy taking ``actions [S]`` in ``like``'s MDP."""
    policy = F.one_hot(actions, A).double()
    return FiniteMDP(like.P, like.R, policy, like.arrival_rewards).values(G)


def test_gpi_acts_by_the_exact_max_over_policies_and_improves_on_each():
    torch.manual_seed(0)
    models = mdps(3)
    q = torch.stack([exact_q(m) for m in models]).amax(0)  # max_i Q_i [S, A]
    top2 = q.topk(2, dim=-1).values
    assert float((top2[:, 0] - top2[:, 1]).min()) > 0.1  # every state's choice is clear (> 5 sd)
    actions = act_everywhere(gpi_over(models, candidates=every_action))
    assert torch.equal(actions, q.argmax(-1))
    v_gpi = values_of(actions, models[0])
    for m in models:  # the GPI theorem: at least every policy's value, in every state
        assert bool((v_gpi >= m.values(G) - 1e-12).all())


def test_one_policy_and_its_reward_give_its_greedy_improvement():
    torch.manual_seed(0)
    (model,) = mdps(1, seed=5)
    q = exact_q(model)
    top2 = q.topk(2, dim=-1).values
    assert float((top2[:, 0] - top2[:, 1]).min()) > 0.1
    actions = act_everywhere(gpi_over([model], candidates=every_action))
    assert torch.equal(actions, q.argmax(-1))
    assert bool((values_of(actions, model) >= model.values(G) - 1e-12).all())


def test_the_reward_can_be_changed_at_run_time():
    torch.manual_seed(0)
    models = mdps(2)
    gpi = gpi_over(models, candidates=every_action)
    flipped = FiniteMDP(models[0].P, -models[0].R, models[0].pi, models[0].arrival_rewards)
    gpi.reward_network = flipped.reward_module()
    q = torch.stack([-exact_q(m) for m in models]).amax(0)  # Q of -r under each policy
    assert torch.equal(act_everywhere(gpi), q.argmax(-1))


def test_sampled_candidates_cover_the_policies_actions():
    torch.manual_seed(0)
    models = mdps(2)
    gpi = gpi_over(models, num_candidates=3)
    obs = F.one_hot(torch.arange(S), S).float()
    cands = gpi.candidate_actions(obs)
    assert cands.shape == (2 * (3 + 1), S, A)  # C samples and the mode of each policy
    assert bool((cands.sum(-1) == 1).all())  # one-hot actions of the policies


# ------------------------------------------------------------- as a TorchRL actor
def pendulum_gpi(n=2):
    pairs = [(actor, GaussianGammaModel(3, 1, hidden_sizes=(8,))) for actor in actors(n, [16])]
    return make_env("pendulum", seed=0), GPIPolicy(
        pairs, PendulumReward(), model_gamma=0.9, num_samples=4
    )


def test_gpi_drives_env_rollout_and_a_collector():
    env, gpi = pendulum_gpi()
    rollout = env.rollout(5, policy=gpi)
    assert rollout.batch_size == (5,)
    actions = rollout["action"]
    assert actions.shape == (5, 1) and bool((actions.abs() <= 2).all())
    collector = Collector(
        env, gpi, frames_per_batch=4, total_frames=8, auto_register_policy_transforms=True
    )
    frames = sum(batch.numel() for batch in collector)
    collector.shutdown()
    assert frames == 8


def test_batched_states_get_their_own_actions():
    _, gpi = pendulum_gpi()
    obs = torch.randn(8, 3)
    action = gpi(TensorDict(observation=obs, batch_size=[8]))["action"]
    assert action.shape == (8, 1)
    one = gpi(TensorDict(observation=obs[0], batch_size=[]))["action"]  # an unbatched env
    assert one.shape == (1,)


def test_errors():
    models = mdps(2)
    reward = models[0].reward_module()
    with pytest.raises(ValueError, match="at least one"):
        GPIPolicy([], reward, model_gamma=G)
    with pytest.raises(ValueError, match=r"pair"):
        GPIPolicy([models[0].actor()], reward, model_gamma=G)
    other = FiniteMDP.random(S + 1, A, seed=0)
    with pytest.raises(ValueError, match="must share their"):
        GPIPolicy(
            [(models[0].actor(), models[0].gamma_model(G)), (other.actor(), other.gamma_model(G))],
            reward,
            model_gamma=G,
        )
    (actor,) = actors(1, [8])
    with pytest.raises(ValueError, match=r"acts in \[1\] but its γ-model takes actions of size 2"):
        GPIPolicy([(actor, GaussianGammaModel(3, 2, hidden_sizes=(8,)))], reward, model_gamma=G)
    two = TensorDictModule(lambda o, a: torch.cat([o[..., :1], o[..., 1:2]], -1),
                           ["observation", "action"], ["reward"])  # fmt: skip
    gpi = GPIPolicy([(m.actor(), m.gamma_model(G)) for m in models], two, model_gamma=G)
    td = TensorDict(observation=F.one_hot(torch.arange(S), S).float(), batch_size=[S])
    with pytest.raises(ValueError, match=r"one reward: .* \[\*B, 1\], got 2 columns"):
        gpi(td)
    flat = TensorDictModule(lambda o, a: o.sum(-1), ["observation", "action"], ["reward"])
    gpi = GPIPolicy([(m.actor(), m.gamma_model(G)) for m in models], flat, model_gamma=G)
    with pytest.raises(ValueError, match=r"reward_network must write 'reward' of shape"):
        gpi(td)
    bad = GPIPolicy(
        [(models[0].actor(), models[0].gamma_model(G))],
        reward,
        model_gamma=G,
        candidates=lambda o: torch.zeros(2, A),
    )
    with pytest.raises(ValueError, match="candidate actions must be"):
        bad(td)
    with pytest.raises(KeyError, match="GPIPolicy reads 'observation'"):
        bad(TensorDict(state=td["observation"], batch_size=[S]))
    with pytest.raises(ValueError, match=r"observation must be \[\*B, 6\]"):
        bad(TensorDict(observation=torch.zeros(S, 2), batch_size=[S]))
