"""The reward transfer benchmark's parts: rewards, ground-truth values, per-reward critics,
and the script end to end."""

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from benchmarks.transfer import reward_transfer
from benchmarks.transfer.critics import GroupedMLP, fit_q
from benchmarks.transfer.rewards import FEATURES, goal_rewards, goals_for, reward_family
from benchmarks.transfer.values import relative_mse, true_values
from torchrl_gamma.envs import acrobot_shaped_reward
from torchrl_gamma.validation import FiniteMDP


# --------------------------------------------------------------------------------- rewards
def test_acrobot_tip_height_is_the_shaped_reward():
    """The tip's y is −cos θ0 − cos(θ0+θ1) (unit links), the height the env's reward pays."""
    obs = torch.randn(64, 6)
    # (cos θ0, sin θ0, cos θ1, sin θ1): two unit vectors
    obs[:, :4] = torch.nn.functional.normalize(obs[:, :4].view(64, 2, 2), dim=-1).view(64, 4)
    tip = FEATURES["acrobot"].fn(obs)
    assert torch.allclose(tip[:, 1], acrobot_shaped_reward(obs), atol=1e-6)
    assert bool((tip.norm(dim=-1) <= 2 + 1e-6).all())


def test_reacher_feature_is_the_fingertip_mujoco_reports():
    env = gym.make("Reacher-v5")
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    tip = FEATURES["reacher"].fn(torch.as_tensor(obs, dtype=torch.float32))
    mujoco_tip = env.unwrapped.get_body_com("fingertip")[:2]
    np.testing.assert_allclose(tip.numpy(), mujoco_tip, atol=1e-5)


def test_goal_rewards_peak_at_their_goal_and_the_family_puts_the_env_reward_first():
    goals = goals_for("reacher", 4, seed=1)
    obs = torch.zeros(4, 10)
    obs[:, 8:10] = goals  # fingertip − target with the target at 0: the fingertip at goal k
    r = goal_rewards("reacher", obs, goals)
    assert torch.allclose(r.diagonal(), torch.ones(4))
    assert bool((r <= 1).all())
    td = TensorDict(observation=obs, action=torch.zeros(4, 2), batch_size=[4])
    family = reward_family("reacher", 4, seed=1)(td)["reward"]
    expected_own = -obs[:, 8:10].norm(dim=-1)  # the prediction benchmark's Reacher reward
    assert torch.allclose(family[:, 0], expected_own) and torch.allclose(family[:, 1:], r)
    with pytest.raises(ValueError, match="no held-out rewards for env 'mountaincar'"):
        goals_for("mountaincar", 4)


# --------------------------------------------------------------------------- ground truth
def test_true_values_from_exact_gamma_model_samples_match_the_exact_q():
    """Q = r(s, a) + γ/(1−γ) mean r_π(s_e) on exact samples of μ: within 4 of its own
    standard errors of r + γ P V^π, for every (s, a)."""
    mdp, gamma, n = FiniteMDP.random(4, 2, seed=0), 0.8, 4000
    s, a = torch.arange(4).repeat_interleave(2), torch.arange(2).repeat(4)
    obs, act = mdp.one_hot(s), torch.nn.functional.one_hot(a, 2).float()
    samples = mdp.gamma_model(gamma).sample(obs, act, n).transpose(0, 1)  # [B, N, S]
    q, se2 = true_values(mdp.reward_module(), mdp.actor(), obs, act, samples, gamma)
    exact = (mdp.R + gamma * mdp.P @ mdp.values(gamma)).flatten()
    z = (q[:, 0] - exact) / se2[:, 0].sqrt()
    assert bool((z.abs() < 4).all()), z
    assert bool((se2 > 0).all())


def test_relative_mse_is_one_for_the_mean_and_rejects_shapes():
    truth = torch.randn(16, 3, dtype=torch.float64)
    np.testing.assert_allclose(relative_mse(truth.mean(0).expand(16, 3), truth), np.ones(3))
    np.testing.assert_allclose(relative_mse(truth, truth), np.zeros(3))
    with pytest.raises(ValueError, match=r"both be \[starts, rewards\]"):
        relative_mse(truth[:, :2], truth)


# -------------------------------------------------------------------------------- critics
def _mdp_data(mdp, per_pair=1000):
    """Transitions with next states in exact proportion to P (rounded), and that MDP."""
    counts = (mdp.P * per_pair).round().long()
    s, a, s2 = (i.repeat_interleave(counts.flatten()) for i in torch.nonzero(counts >= 0).T)
    n = len(s)
    data = TensorDict(
        observation=mdp.one_hot(s),
        action=torch.nn.functional.one_hot(a, mdp.num_actions).float(),
        next=TensorDict(
            observation=mdp.one_hot(s2), terminated=torch.zeros(n, 1, dtype=torch.bool),
            batch_size=[n],
        ),
        batch_size=[n],
    )  # fmt: skip
    empirical = FiniteMDP(counts.double() / counts.sum(-1, keepdim=True), mdp.R, mdp.pi)
    return data, s, a, empirical


def test_grouped_critics_train_exactly_like_separate_ones():
    """K critics in one GroupedMLP, one Adam: critic 0 ends where it ends trained alone."""
    mdp = FiniteMDP.random(3, 2, seed=0)
    data, s, a, _ = _mdp_data(mdp, per_pair=50)
    rewards = torch.stack([mdp.R[s, a], torch.randn(len(s), dtype=torch.float64)], -1).float()
    together, alone = GroupedMLP(2, 5, (16,)), GroupedMLP(1, 5, (16,))
    with torch.no_grad():
        for p, q in zip(together.parameters(), alone.parameters(), strict=True):
            q.copy_(p[:1])
    for critic, columns in ((together, rewards), (alone, rewards[:, :1])):
        torch.manual_seed(0)  # the same next actions a' ~ π(s') for both
        fit_q(critic, mdp.actor(), data, columns, 0.9, milestones=[30], batch_size=32, seed=1)
    for p, q in zip(together.parameters(), alone.parameters(), strict=True):
        torch.testing.assert_close(p[:1], q, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(together.weights[0][0], together.weights[0][1])


@pytest.mark.parametrize("fit_gamma,close", [(0.5, True), (0.4, False), (0.6, False)])
def test_fitted_q_evaluation_reaches_the_exact_values(fit_gamma, close):
    """Two rewards at γ = 0.5 on a 4-state MDP (values up to 1.4): RMSE to the exact Q of
    the data's MDP after 1,000 updates was 0.017-0.023 over seeds 0-3 (SGD noise at lr 3e-3);
    fitting γ = 0.4 or 0.6 instead gave 0.050-0.088. Tolerance 0.035 lies between."""
    mdp = FiniteMDP.random(4, 2, seed=0)
    data, s, a, mdp = _mdp_data(mdp)
    r2 = torch.randn(4, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    mdp2 = FiniteMDP(mdp.P, r2, mdp.pi)
    rewards = torch.stack([mdp.R[s, a], r2[s, a]], -1).float()
    pairs_s, pairs_a = torch.arange(4).repeat_interleave(2), torch.arange(2).repeat(4)
    x = torch.cat([mdp.one_hot(pairs_s), torch.nn.functional.one_hot(pairs_a, 2).float()], -1)
    exact = torch.stack([(m.R + 0.5 * m.P @ m.values(0.5)).flatten() for m in (mdp, mdp2)], -1)
    scores, elapsed = fit_q(
        GroupedMLP(2, 6, (64,)), mdp.actor(), data, rewards, fit_gamma, milestones=[1000],
        evaluate=lambda c: (c(x).double() - exact).pow(2).mean().sqrt().item(),
        lr=3e-3, tau=0.05, seed=0,
    )  # fmt: skip
    assert (scores[1000] < 0.035) == close, scores
    assert elapsed[1000] > 0


def test_fit_q_refuses_rewards_of_another_length():
    mdp = FiniteMDP.random(3, 2, seed=0)
    data, *_ = _mdp_data(mdp, per_pair=10)
    with pytest.raises(ValueError, match=r"rewards must be \[N transitions, K\]"):
        fit_q(GroupedMLP(1, 5), mdp.actor(), data, torch.zeros(3, 1), 0.9, milestones=[1])


def test_critic_chunks_join_only_when_complete_and_alike(tmp_path):
    from benchmarks.transfer.cells import critic_chunks, critics_path, read_critics

    assert critic_chunks(17, 6) == [range(0, 6), range(6, 12), range(12, 17)]
    assert critic_chunks(17, 0) == [range(0, 17)]
    with pytest.raises(ValueError, match="integer >= 0"):
        critic_chunks(17, -1)
    part = dict(eval_s=0.1, seconds_per_update=0.01, budgets={"1": 10}, wall_s={"1": 0.1})
    first = critics_path(tmp_path, "pendulum", 0.9, "separate", range(0, 2), 3)
    first.parent.mkdir(parents=True)
    first.write_text(json.dumps(dict(part, columns=[0, 2], rel_mse={"1": [0.1, 0.2]})))
    assert read_critics(tmp_path, "pendulum", 0.9, "separate", 3, 2) is None  # one to come
    last = critics_path(tmp_path, "pendulum", 0.9, "separate", range(2, 3), 3)
    last.write_text(json.dumps(dict(part, columns=[2, 3], rel_mse={"1": [0.3]})))
    merged = read_critics(tmp_path, "pendulum", 0.9, "separate", 3, 2)
    assert merged["rel_mse"] == {"1": [0.1, 0.2, 0.3]} and merged["columns"] == [0, 3]
    last.write_text(json.dumps(dict(part, budgets={"1": 11}, columns=[2, 3], rel_mse={"1": [0.3]})))
    with pytest.raises(ValueError, match="do not join"):
        read_critics(tmp_path, "pendulum", 0.9, "separate", 3, 2)


# --------------------------------------------------------------------------- the script
@pytest.mark.slow
def test_reward_transfer_smoke_writes_the_table_and_resumes(tmp_path, one_ray_instance):
    out = tmp_path / "out"
    reward_transfer.main(["--smoke", "--out", str(out)])
    rows = list(csv.DictReader(open(out / "table.csv")))
    columns = ["env", "gamma", "method", "rewards", "median_rel_mse", "iqr_lo", "iqr_hi"]
    assert set(columns + ["train_s", "eval_s"]) <= set(rows[0])
    methods = [r["method"] for r in rows]
    assert methods == [
        "gamma_model_fm", "gamma_model_flow", "critic_equal_total", "critic_equal_each",
        "critic_multihead",
    ]  # fmt: skip
    assert all(r["rewards"] == "3" and r["env"] == "pendulum" for r in rows)
    by = {r["method"]: r for r in rows}
    # equal total: the γ-model's time T shared by the 1 + 3 critics (updates ⌊T / 4t⌋); equal
    # each: all of it (⌊T / t⌋), each capped at the smoke protocol's 50 updates; both charged
    # the 4 critics' updates at the measured t seconds each
    total, each = by["critic_equal_total"], by["critic_equal_each"]
    unit = json.loads((out / "cells" / "pendulum_g0.5_critic_unit.json").read_text())
    budget = float(by["gamma_model_fm"]["train_s"])
    assert int(total["updates"]) == min(50, int(budget / (4 * unit["separate"])))
    assert int(each["updates"]) == min(50, int(budget / unit["separate"])) > 0
    ratio = float(each["train_s"]) / float(total["train_s"])
    assert ratio == pytest.approx(int(each["updates"]) / int(total["updates"]))
    assert float(total["train_s"]) <= float(by["gamma_model_fm"]["train_s"])  # the budget
    per_reward = list(csv.DictReader(open(out / "per_reward.csv")))
    assert len(per_reward) == 5 * 4 and per_reward[0]["reward"] == "env"
    # a γ-model's relative MSE holds its level's share: Σ(Q̂ − Q)² / Σ(Q − Q̄)² ≥ (mean Q̂ −
    # mean Q)² / Var Q, equal when the estimate is the truth shifted
    models = [r for r in per_reward if r["method"].startswith("gamma_model")]
    for r in models:
        level = (float(r["estimate_mean"]) - float(r["true_mean"])) ** 2 / float(r["true_std"]) ** 2
        assert float(r["rel_mse"]) >= level * (1 - 1e-9)
    vs_k = list(csv.DictReader(open(out / "vs_k.csv")))
    assert {(r["method"], r["k"]) for r in vs_k} >= {("critic", "1"), ("critic", "4")}
    assert (out / "error_vs_k.png").stat().st_size > 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["protocol"] == "smoke" and meta["config"]["num_goals"] == 3
    # the per-reward critics trained in two tasks of two (the smoke protocol's chunk), with the
    # same budgets from one measured unit; merged in column order
    chunks = sorted(p.name for p in (out / "cells").glob("*critics_separate*"))
    assert chunks == ["pendulum_g0.5_critics_separate_r0-2.json",
                      "pendulum_g0.5_critics_separate_r2-4.json"]  # fmt: skip
    model = next((out / "models").glob("*.pt"))
    stamp = model.stat().st_mtime_ns
    reward_transfer.main(["--smoke", "--out", str(out)])  # resumable: nothing trains again
    assert model.stat().st_mtime_ns == stamp
    assert list(csv.DictReader(open(out / "table.csv"))) == rows
    # on another machine the model files (checkpoints, never committed) are gone: a γ-model
    # whose evaluation was not written trains again to the same model, its record kept
    records = {p.name: p.read_text() for p in (out / "models").glob("*.json")}
    for path in [*(out / "models").glob("*.pt"), *(out / "cells").glob("*_g0.5_f*.json")]:
        path.unlink()
    reward_transfer.main(["--smoke", "--out", str(out)])
    assert {p.name: p.read_text() for p in (out / "models").glob("*.json")} == records
    untimed = [{k: v for k, v in r.items() if k not in ("eval_s", "eval_one_s")} for r in rows]
    again = list(csv.DictReader(open(out / "table.csv")))
    assert [{k: r[k] for k in u} for r, u in zip(again, untimed, strict=True)] == untimed


def test_composition_needs_its_discount_among_the_cells():
    from types import SimpleNamespace

    args = SimpleNamespace(compose_from=None, compose_tail=0.01)
    assert reward_transfer.composition_targets(args, [0.95, 0.99]) == []
    args.compose_from = 0.95
    assert reward_transfer.composition_targets(args, [0.95, 0.99]) == [0.99]
    for gammas in ([0.99], [0.9, 0.95]):
        with pytest.raises(SystemExit, match="must be one of --gammas"):
            reward_transfer.composition_targets(args, gammas)
    args.compose_tail = 1.5
    with pytest.raises(SystemExit, match="--compose-tail must lie in"):
        reward_transfer.composition_targets(args, [0.95, 0.99])


@pytest.mark.slow
def test_reward_transfer_scores_composed_extra_and_support_variants(tmp_path, one_ray_instance):
    """One smoke run at γ = 0.5 and 0.7: the γ = 0.5 models composed to 0.7 (charged their own
    training, H from the tail bound); --extra-models adds a method; --also-support scores the
    named methods' models (and their composed ones) again on the data's support;
    --compose-methods and --support-methods name which."""
    from torchrl_gamma.functional import horizon_for_tail

    out = tmp_path / "out"
    argv = ["--smoke", "--gammas", "0.5,0.7", "--compose-from", "0.5", "--no-multihead",
            "--also-support", "--extra-models", "gamma_model_fm_again=fm_td2",
            "--compose-methods", "gamma_model_fm,gamma_model_flow,gamma_model_fm_again",
            "--support-methods", "gamma_model_fm_again"]  # fmt: skip
    reward_transfer.main([*argv, "--out", str(out)])
    rows = {(r["gamma"], r["method"]): r for r in csv.DictReader(open(out / "table.csv"))}
    for method in ("gamma_model_fm", "gamma_model_flow", "gamma_model_fm_again"):
        composed = rows[("0.7", f"{method}_composed")]
        source = rows[("0.5", method)]
        assert composed["train_s"] == source["train_s"]  # charged the γ = 0.5 model's training
        assert int(float(composed["horizon"])) == horizon_for_tail(0.5, 0.7, 0.01)
        assert float(composed["tail_weight"]) <= 0.01
        assert composed["model"].endswith("@from0.5") and float(composed["median_rel_mse"]) >= 0
    assert ("0.5", "gamma_model_fm_composed") not in rows  # nothing composes to its own γ
    for method in ("gamma_model_fm_again", "gamma_model_fm_again_composed"):
        plain, support = rows[("0.7", method)], rows[("0.7", f"{method}_support")]
        assert support["train_s"] == plain["train_s"]  # the same model, scored on the support
        assert support["model"] == plain["model"] + "+support"
    methods = {m for g, m in rows if g == "0.7"}
    assert not {"gamma_model_fm_support", "gamma_model_flow_composed_support"} & methods
    with pytest.raises(SystemExit, match="unknown methods"):
        reward_transfer.main([*argv[:-2], "--support-methods", "nope", "--out", str(out)])
    with pytest.raises(SystemExit, match="method=label pairs"):
        reward_transfer.main(["--smoke", "--extra-models", "gamma_model_fm=fm_td2",
                              "--out", str(out)])  # fmt: skip


def test_reward_transfer_takes_the_prediction_runs_models(tmp_path, one_ray_instance):
    """--models-from: the prediction run's saved models and training records, not retrained."""
    from benchmarks.prediction import quality

    pred = tmp_path / "pred"
    quality.main(["--smoke", "--gammas", "0.5", "--models", "fm_td2,flow_mle", "--save-models",
                  "--out", str(pred), "--workers", "1"])  # fmt: skip
    out = tmp_path / "out"
    reward_transfer.main(["--smoke", "--no-multihead", "--models-from", str(pred),
                          "--fm-model", "fm_td2", "--out", str(out)])  # fmt: skip
    metrics = list(csv.DictReader(open(pred / "metrics.csv")))
    for label in ("fm_td2", "flow_mle"):
        record = json.loads((out / "models" / f"pendulum_g0.5_{label}.json").read_text())
        row = next(r for r in metrics if r["model"] == label)
        assert record["train_s"] == float(row["train_seconds"])
        assert record["trained_in"] == str(pred)
        same = (out / "models" / f"pendulum_g0.5_{label}.pt").read_bytes()
        assert same == (pred / "models" / f"pendulum_g0.5_{label}.pt").read_bytes()
