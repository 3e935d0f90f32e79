"""n-step SAC targets (optim.nstep): TorchRL's multi-step windows, γ̃^m bootstraps, terminals
that cut a window, and n = 1 exactly as before."""

import pytest
import torch
from tensordict import TensorDict

from recipes.sac_gmve import train
from tests.test_recipes import config
from torchrl_gamma.envs import make_env
from torchrl_gamma.recipes.builders import build_parts, make_sac
from torchrl_gamma.recipes.config import ConfigError, validate_config
from torchrl_gamma.recipes.nstep import (
    NSTEP_TERMINATED,
    ONE_STEP_NEXT_OBSERVATION,
    ONE_STEP_REWARD,
    make_replay_buffer,
    use_nstep_targets,
    use_one_step_pairs,
)

GAMMA, V = 0.5, 10.0  # value discount, and a constant bootstrap value V(s) = 10


def trajectory(rewards, terminated_at=None, truncated_at=None, start=0):
    """A hand-built Pendulum-shaped trajectory: s_t = (start + t, 0, 0), reward r_t."""
    t = len(rewards)
    obs = torch.zeros(t + 1, 3)
    obs[:, 0] = torch.arange(start, start + t + 1, dtype=torch.float32)
    term, trunc = torch.zeros(t, 1, dtype=torch.bool), torch.zeros(t, 1, dtype=torch.bool)
    if terminated_at is not None:
        term[terminated_at] = True
    if truncated_at is not None:
        trunc[truncated_at] = True
    return TensorDict(
        {
            "observation": obs[:-1],
            "action": torch.zeros(t, 1),
            ("next", "observation"): obs[1:],
            ("next", "reward"): torch.tensor(rewards, dtype=torch.float32)[:, None],
            ("next", "terminated"): term,
            ("next", "truncated"): trunc,
            ("next", "done"): term | trunc,
        },
        [t],
    )


def targets(nstep, data):
    """The recipe's SAC targets y_t for the stored windows, with V(s) = 10 everywhere."""
    env = make_env("pendulum", seed=0)
    sac, _ = make_sac(env, hidden_sizes=[8], alpha_init=1.0, loss_function="l2", gamma=GAMMA,
                      device=torch.device("cpu"))  # fmt: skip
    if nstep > 1:
        use_nstep_targets(sac)
    buffer = make_replay_buffer(100, 4, nstep=nstep, gamma=GAMMA)
    buffer.extend(data)
    buffer.extend(trajectory([0.0] * nstep, start=len(data)))  # the stream goes on: the
    # last windows complete
    stored = buffer[: len(data)]
    y = sac.value_estimator.value_estimate(stored, next_value=torch.full((len(data), 1), V))
    return stored, y.squeeze(-1)


def test_n_step_targets_are_the_hand_computed_sums():
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    stored, y = targets(3, trajectory(rewards))
    # y_t = r_t + γ r_{t+1} + γ² r_{t+2} + γ³ V(s_{t+3}); the last windows run into the zeros
    r = rewards + [0.0] * 3
    expected = [r[t] + GAMMA * r[t + 1] + GAMMA**2 * r[t + 2] + GAMMA**3 * V for t in range(6)]
    torch.testing.assert_close(y, torch.tensor(expected))
    assert stored["next", "observation"][:, 0].tolist() == [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert stored["steps_to_next_obs"].tolist() == [3] * 6


def test_a_terminal_inside_the_window_cuts_it_and_stops_the_bootstrap():
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    _, y = targets(3, trajectory(rewards, terminated_at=3))  # s_4 is terminal
    g = GAMMA
    expected = [
        1 + g * 2 + g**2 * 3 + g**3 * V,  # t = 0: s_3 is not terminal
        2 + g * 3 + g**2 * 4,  # t = 1: the window ends at the terminal s_4, no bootstrap
        3 + g * 4,  # t = 2: cut after two steps
        4.0,  # t = 3: the terminal transition itself
        5 + g * 6 + g**2 * 0 + g**3 * V,  # t = 4: a new episode (its stream continues)
        6 + g * 0 + g**2 * 0 + g**3 * V,
    ]
    torch.testing.assert_close(y, torch.tensor(expected))


def test_a_truncation_inside_the_window_cuts_it_and_bootstraps_with_gamma_to_the_m():
    _, y = targets(3, trajectory([1.0, 2.0, 3.0, 4.0], truncated_at=1))  # time limit after t=1
    g = GAMMA
    assert y[:2].tolist() == pytest.approx([1 + g * 2 + g**2 * V, 2 + g * V])


def test_without_the_carried_flag_the_window_would_bootstrap_on_a_terminal_state():
    """What NStepTransform adds to TorchRL's MultiStepTransform (this test fails without it)."""
    stored, _ = targets(3, trajectory([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], terminated_at=3))
    assert stored["next", "terminated"][:4, 0].tolist() == [False, False, False, True]
    assert stored["next", NSTEP_TERMINATED][:4, 0].tolist() == [False, True, True, True]


def test_n_equal_1_is_the_td0_recipe_unchanged():
    _, y = targets(1, trajectory([1.0, 2.0, 3.0]))
    torch.testing.assert_close(y, torch.tensor([1 + GAMMA * V, 2 + GAMMA * V, 3 + GAMMA * V]))
    assert len(make_replay_buffer(10, 2, nstep=1).transform) == 0  # no transform at all
    parts = build_parts(config("sac"), make_env("pendulum", seed=0), torch.device("cpu"))
    assert parts.sac_loss.value_estimator.tensor_keys.terminated == "terminated"


@pytest.mark.parametrize(
    "overrides,match",
    [
        (["optim.nstep=0"], "optim.nstep must be an integer >= 1"),
        (["optim.nstep=3", "collector.num_workers=2"], "one local collector worker"),
    ],
)
def test_impossible_nstep_settings_fail_before_training(overrides, match):
    with pytest.raises(ConfigError, match=match):
        validate_config(config("sac", overrides=overrides))


def test_one_step_pairs_stay_beside_the_windows():
    data = trajectory([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], terminated_at=3)
    stored, _ = targets(3, data)
    torch.testing.assert_close(stored[ONE_STEP_NEXT_OBSERVATION], data["next", "observation"])
    torch.testing.assert_close(stored[ONE_STEP_REWARD], data["next", "reward"])
    assert torch.equal(stored["next", "terminated"], data["next", "terminated"])
    assert stored["next", "observation"][0, 0] == 3.0  # the window's end, for the critics


def test_the_gamma_model_and_reward_losses_see_exactly_the_one_step_pairs():
    """On the stored windows, with :func:`use_one_step_pairs`, both losses equal the same
    losses on the plain one-step transitions (same seed, bit for bit)."""
    from torchrl_gamma import GammaModelLoss, GaussianGammaModel, RewardModel, RewardModelLoss

    data = trajectory([1.0, -2.0, 3.0, 0.5, 5.0, 6.0], terminated_at=3)
    stored, _ = targets(3, data)
    env = make_env("pendulum", seed=0)
    _, actor = make_sac(env, hidden_sizes=[8], alpha_init=1.0, loss_function="l2", gamma=GAMMA,
                        device=torch.device("cpu"))  # fmt: skip
    torch.manual_seed(0)
    gamma_loss = GammaModelLoss(GaussianGammaModel(3, 1, hidden_sizes=(8,)), actor_network=actor,
                                model_gamma=0.9)  # fmt: skip
    reward_loss = RewardModelLoss(RewardModel(3, 1, hidden_sizes=(8,)))
    torch.manual_seed(1)
    plain = gamma_loss(data)["loss_gamma_model"], reward_loss(data)["loss_reward"]
    use_one_step_pairs(gamma_loss, reward_loss)
    torch.manual_seed(1)
    windows = gamma_loss(stored)["loss_gamma_model"], reward_loss(stored)["loss_reward"]
    assert torch.equal(plain[0], windows[0]) and torch.equal(plain[1], windows[1])
    torch.manual_seed(1)
    assert not torch.equal(GammaModelLoss(gamma_loss.gamma_model, actor_network=actor,
                                          model_gamma=0.9)(stored)["loss_gamma_model"],
                           plain[0])  # fmt: skip  # (the windows' own next states differ)


def test_n_step_gamma_mve_target_is_its_closed_form_on_a_finite_mdp():
    r"""y_t = Σ_{k<m} γ̃^k r_{t+k} + γ̃^m (1 − d) V̂(s_{t+m}), with V̂ the exact γ-model's
    expansion (FiniteMDP.expanded_value), averaged over 400 independent estimates per window
    (5 standard errors); the window ending at the terminal state stops the expansion."""
    from tests.test_gmve_estimator import _finite_estimator
    from torchrl_gamma.validation import FiniteMDP

    torch.manual_seed(0)
    mdp = FiniteMDP.random(5, 3, seed=4)
    g, gt, horizon, n = 0.7, 0.9, 3, 3
    v_other = torch.randn(5, dtype=torch.float64) * 3
    expanded = mdp.expanded_value(g, gt, horizon, v_other, "departure")
    states = torch.tensor([0, 3, 1, 4, 2, 2, 0, 1, 3, 4])
    rewards = torch.tensor([1.0, -2.0, 0.5, 3.0, 1.5, -1.0, 2.0, 0.0, 1.0])
    t = len(rewards)
    term = torch.zeros(t, 1, dtype=torch.bool)
    term[4] = True  # s_5 is terminal; a new episode starts at t = 5
    data = TensorDict({
        "observation": mdp.one_hot(states[:-1]), "action": torch.zeros(t, 3),
        ("next", "observation"): mdp.one_hot(states[1:]), ("next", "reward"): rewards[:, None],
        ("next", "terminated"): term, ("next", "truncated"): torch.zeros_like(term),
        ("next", "done"): term.clone(),
    }, [t])  # fmt: skip
    buffer = make_replay_buffer(100, 4, nstep=n, gamma=gt)
    buffer.extend(data)
    stored = buffer[: len(buffer)]
    est = _finite_estimator(mdp, g, gt, horizon, v_other, "departure", m=4)
    est.set_keys(terminated=NSTEP_TERMINATED)
    rows = 400
    y = est.value_estimate(stored.expand(rows, *stored.shape).reshape(-1)).reshape(rows, -1)
    mean, sem = y.double().mean(0), y.double().std(0) / rows**0.5
    expected = []
    for i in range(len(stored)):
        m, total, end = 0, 0.0, None
        for k in range(n):  # the window: up to n rewards, cut after a done transition
            total += gt**k * float(rewards[i + k])
            m = k + 1
            if term[i + k]:
                end = "terminal"
                break
        bootstrap = 0.0 if end else gt**m * float(expanded[states[i + m]])
        expected.append(total + bootstrap)
    expected = torch.tensor(expected, dtype=torch.float64)
    assert ((mean - expected).abs() <= 5 * sem + 1e-4).all(), (mean, expected, sem)
    assert sem[4] == 0 and sem[2] == 0  # windows ending at the terminal: no expansion at all


def test_n_step_gamma_mve_builds_its_models_on_one_step_pairs():
    parts = build_parts(config("sac_gmve", overrides=["optim.nstep=3", "gmve.reward=learned"]),
                        make_env("pendulum", seed=0), torch.device("cpu"))  # fmt: skip
    assert parts.gamma_loss.tensor_keys.next_observation == ONE_STEP_NEXT_OBSERVATION
    assert parts.reward_loss.tensor_keys.reward == ONE_STEP_REWARD
    assert parts.sac_loss.value_estimator.tensor_keys.terminated == NSTEP_TERMINATED
    one = build_parts(config("sac_gmve", overrides=["gmve.reward=learned"]),
                      make_env("pendulum", seed=0), torch.device("cpu"))  # fmt: skip
    assert one.gamma_loss.tensor_keys.next_observation == ("next", "observation")
    assert one.reward_loss.tensor_keys.reward == ("next", "reward")


def test_the_gamma_mve_recipe_trains_on_n_step_targets(tmp_path):
    summary = train(config("sac_gmve", overrides=["optim.nstep=3"], run_dir=tmp_path))
    assert summary["counters"]["sac_updates"] > 0


def test_the_exact_gamma_model_expands_at_the_end_of_n_step_windows(tmp_path):
    """gamma_model=simulator with optim.nstep=3 (the combination's ceiling): nothing but SAC
    trains, and the critics read the windows' ends."""
    cfg = config("sac_gmve", overrides=["optim.nstep=3", "gamma_model=simulator"], run_dir=tmp_path)
    summary = train(cfg)
    assert summary["counters"]["sac_updates"] == 200 and summary["counters"]["gamma_updates"] == 0
    parts = build_parts(cfg, make_env("pendulum", seed=0), torch.device("cpu"))
    assert parts.gamma_loss is None
    assert parts.sac_loss.value_estimator.tensor_keys.terminated == NSTEP_TERMINATED


def test_the_sac_recipe_trains_on_n_step_targets(tmp_path):
    summary = train(config("sac", overrides=["optim.nstep=3"], run_dir=tmp_path))
    assert summary["counters"]["sac_updates"] == 200
    assert summary["replay_buffer_size"] >= 300 - 3  # the last n windows wait for more steps
