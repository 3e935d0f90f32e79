"""Recipes end to end on tiny budgets: updates happen, logs and checkpoints are written,
resume continues exactly, bad configs and checkpoints fail loudly."""

import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.data import LazyTensorStorage, ReplayBuffer

from recipes.sac_gmve import train, update
from torchrl_gamma.envs import make_env
from torchrl_gamma.recipes.builders import build_parts
from torchrl_gamma.recipes.checkpoint import CheckpointError
from torchrl_gamma.recipes.collectors import evaluate, make_collector
from torchrl_gamma.recipes.config import ConfigError, validate_config

ROOT = Path(__file__).resolve().parents[1]
os.environ["TQDM_DISABLE"] = "1"

# "++": set, or add where a γ-model group lacks the key (gamma_model=simulator trains nothing)
TINY = [
    "collector.total_frames=300",
    "collector.init_random_frames=100",
    "collector.frames_per_batch=50",
    "replay_buffer.batch_size=32",
    "network.hidden_sizes=[32,32]",
    "++gamma_model.hidden_sizes=[16]",
    "++gamma_model.batch_size=32",
    "++gamma_model.burn_in_steps=20",
    "++gamma_model.ramp_steps=20",
    "logger.backend=csv",
    "logger.eval_every=150",
    "logger.eval_episodes=1",
    "checkpoint.every=150",
]


FLOW_TINY = ["++gamma_model.num_layers=2", "gmve.warmup_updates=50"]


def config(name="sac_gmve", overrides=(), run_dir=None, flow=True):
    extra = FLOW_TINY if flow else ["gmve.warmup_updates=50"]
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose(name, overrides=[*TINY, *extra, *overrides])
    if run_dir is not None:
        cfg.run_dir = str(run_dir)
    return cfg


def test_sac_gmve_smoke(tmp_path):
    summary = train(config(run_dir=tmp_path))
    c = summary["counters"]
    # 300 frames, updates start after 100 random frames at UTD 1: 200 of each update
    assert c["gamma_updates"] == c["sac_updates"] == 200 and c["reward_updates"] == 0
    assert summary["frames"] == 300 and summary["replay_buffer_size"] == 300
    assert Path(summary["checkpoint"]).is_file() and Path(summary["plot"]).is_file()
    csvs = list(Path(summary["logs"]).rglob("*.csv"))
    names = {f"{p.parent.name}/{p.stem}" for p in csvs}
    expected = {
        "sac/loss_qvalue",
        "sac/alpha",
        "gamma_model/loss_gamma_model",
        "gamma_model/log_prob_target_samples",
        "eval/return",
        "eval/terminated",
        "train/episode_return",
        "time/fps",
    }
    assert expected <= names, names
    assert summary["final_eval_return"] is not None
    # the γ-model and its target were normalised from the random-phase data, identically
    gl = torch.load(summary["checkpoint"], weights_only=False)["gamma_loss"]
    locs = {k: v for k, v in gl.items() if k.endswith("param.obs_loc")}
    assert len(locs) == 2 and all(v.abs().sum() > 0 for v in locs.values()), locs.keys()
    a, b = locs.values()
    assert torch.equal(a, b)


def test_simulator_preset_expands_with_the_oracle_and_trains_no_gamma_model(tmp_path):
    """gamma_model=simulator: exact samples under the live actor, γ-MVE targets after the
    warm-up counted in SAC updates, nothing trained but SAC."""
    from torchrl_gamma.validation import SimulatorGammaModel

    cfg = config(overrides=["gamma_model=simulator"], run_dir=tmp_path)
    summary = train(cfg)
    assert summary["counters"]["gamma_updates"] == 0
    assert summary["counters"]["sac_updates"] == 200
    state = torch.load(summary["checkpoint"], weights_only=False)
    assert "gamma_loss" not in state
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    est = parts.sac_loss.value_estimator
    assert isinstance(est.gamma_model, SimulatorGammaModel)
    assert est.gamma_model.actor is parts.actor and parts.gamma_trainer is None
    optimised = {id(p) for g in parts.sac_optimizer.param_groups for p in g["params"]}
    assert optimised == {id(p) for p in parts.sac_loss.parameters()}  # SAC's only
    buffer = ReplayBuffer(storage=LazyTensorStorage(500), batch_size=32)
    buffer.extend(env.rollout(100, break_when_any_done=False).reshape(-1))
    for n in range(1, 53):  # warm-up 50 SAC updates on TD(0), then γ-MVE targets
        update(parts, buffer, cfg, with_metrics=False)
        assert (est.horizon, est.td0_weight) == (1, 0.0 if n > 50 else 1.0), n


def test_switch_on_ramps_the_td0_weight_down_after_the_warmup():
    from torchrl_gamma.envs import make_env

    cfg = config(
        overrides=["gamma_model=simulator", "gmve.warmup_updates=3", "gmve.switch_on_updates=4"]
    )
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    buffer = ReplayBuffer(storage=LazyTensorStorage(500), batch_size=32)
    buffer.extend(env.rollout(100, break_when_any_done=False).reshape(-1))
    est, seen = parts.sac_loss.value_estimator, []
    for _ in range(9):
        update(parts, buffer, cfg, with_metrics=False)
        seen.append((est.horizon, est.td0_weight))
    assert seen == [(1, 1.0)] * 3 + [(1, 0.75), (1, 0.5), (1, 0.25), (1, 0.0), (1, 0.0), (1, 0.0)]


@pytest.mark.parametrize("weighting", ["inverse_variance", "shrinkage"])
def test_sampled_weightings_train_and_log_their_weights(weighting, tmp_path):
    """gmve.horizon_weighting=inverse_variance (STEVE's weights over horizons 0..H) and
    shrinkage (TD(0) + β × the expansion's correction): trained, weights logged."""
    cfg = config(
        overrides=[f"gmve.horizon_weighting={weighting}", "gmve.num_samples=2"],
        run_dir=tmp_path,
    )
    summary = train(cfg)
    assert summary["counters"]["sac_updates"] == 200
    logs = Path(summary["logs"])
    w0 = [float(line.split(",")[1]) for line in next(logs.rglob("gmve/weight_h0.csv")).open()]
    w1 = [float(line.split(",")[1]) for line in next(logs.rglob("gmve/weight_h1.csv")).open()]
    assert w0 and len(w0) == len(w1)  # logged after the 50-update warm-up only
    assert all(0 <= a <= 1 and abs(a + b - 1) < 1e-5 for a, b in zip(w0, w1, strict=True))


def test_fixed_horizon_weights_from_the_command_line_reach_the_estimator():
    """gmve.horizon_weighting=[1.0,0.0] (hydra's list) becomes the estimator's fixed weights."""
    from torchrl_gamma.envs import make_env

    cfg = config(overrides=["gmve.horizon_weighting=[1.0,0.0]", "gmve.num_samples=4"])
    validate_config(cfg)
    parts = build_parts(cfg, make_env("pendulum", seed=0), torch.device("cpu"))
    est = parts.sac_loss.value_estimator
    assert est.horizon_weighting == (1.0, 0.0) and est.num_samples == 4


def test_oracle_diagnostic_is_logged_and_leaves_training_unchanged(tmp_path):
    runs = {}
    for flag in ("false", "true"):
        cfg = config(overrides=[f"gmve.oracle_diagnostic={flag}"], run_dir=tmp_path / flag)
        runs[flag] = train(cfg)
    logs = {p.stem for p in Path(runs["true"]["logs"]).rglob("*.csv")}
    assert {"target_bias", "target_rmse", "target_noise_rmse", "td0_bias_vs_oracle"} <= logs, logs
    assert not any(p.stem == "target_bias" for p in Path(runs["false"]["logs"]).rglob("*.csv"))
    assert runs["true"]["final_eval_return"] == runs["false"]["final_eval_return"]


def test_sac_baseline_smoke_has_no_gamma_model(tmp_path):
    summary = train(config("sac", run_dir=tmp_path))
    assert summary["counters"]["gamma_updates"] == 0
    assert summary["counters"]["sac_updates"] == 200


def test_learned_reward_and_two_workers(tmp_path):
    summary = train(
        config(overrides=["gmve.reward=learned", "collector.num_workers=2"], run_dir=tmp_path)
    )
    assert summary["counters"]["reward_updates"] == 200
    assert summary["frames"] == 300


def test_mve_preset(tmp_path):
    cfg = config(overrides=["+preset=mve"], run_dir=tmp_path, flow=False)
    assert cfg.gmve.model_gamma == 0.0 and cfg.gamma_model.type == "gaussian"
    summary = train(cfg)
    assert summary["counters"]["gamma_updates"] == 200


def test_flow_matching_gamma_model_preset(tmp_path):
    """gamma_model=flow_matching: TD²-CFM training and γ-MVE targets from the ODE sampler."""
    from torchrl_gamma import FlowMatchingGammaModel

    cfg = config(
        overrides=["gamma_model=flow_matching", "gamma_model.num_steps=2"],
        run_dir=tmp_path,
        flow=False,
    )
    assert cfg.gamma_model.objective == "td2_cfm"
    summary = train(cfg)
    assert summary["counters"]["gamma_updates"] == summary["counters"]["sac_updates"] == 200
    state = torch.load(summary["checkpoint"], weights_only=False)
    assert any("net" in k for k in state["gamma_loss"])
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    assert isinstance(parts.gamma_loss.gamma_model, FlowMatchingGammaModel)
    assert parts.sac_loss.value_estimator.gamma_model.inner is parts.gamma_loss.gamma_model


def test_wandb_offline_logger(tmp_path):
    summary = train(config(overrides=["logger.backend=wandb"], run_dir=tmp_path))
    assert list(Path(tmp_path).rglob("offline-run-*")), "wandb wrote no offline run"
    assert summary["frames"] == 300


def test_resume_continues_without_lost_or_repeated_frames(tmp_path):
    cfg = config(run_dir=tmp_path)
    first = train(cfg, stop_after_frames=150)  # "killed" right after the checkpoint
    assert first["stopped_early"] and first["frames"] == 150
    state = torch.load(first["checkpoint"], weights_only=False)
    assert state["frames"] == 150 and state["counters"]["sac_updates"] == 50
    # parameters restore exactly
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    rb = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=32)
    parts.load_state_dict(state)
    rb.load_state_dict(state["replay_buffer"])
    for key, value in parts.sac_loss.state_dict().items():
        assert torch.equal(value, state["sac_loss"][key]), key
    assert len(rb) == 150
    cfg.resume = True
    second = train(cfg)
    assert second["frames"] == 300 and second["replay_buffer_size"] == 300
    assert second["counters"]["sac_updates"] == 200  # 50 before the kill + 150 after
    history = torch.load(second["checkpoint"], weights_only=False)["history"]
    frames = [h["frames"] for h in history]
    assert frames == sorted(set(frames)) and frames[-1] == 300  # no frame counted twice


def test_corrupt_and_mismatched_checkpoints_raise(tmp_path):
    cfg = config(run_dir=tmp_path)
    train(cfg, stop_after_frames=150)
    with pytest.raises(CheckpointError, match="exists: pass resume=true"):
        train(cfg)
    other = config(overrides=["network.hidden_sizes=[64,64]"], run_dir=tmp_path)
    other.resume = True
    with pytest.raises(CheckpointError, match=r"different configuration in \['network'\]"):
        train(other)
    ckpt = Path(tmp_path) / "checkpoints" / "last.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    cfg.resume = True
    with pytest.raises(CheckpointError, match="corrupt or unreadable"):
        train(cfg)


def test_resume_without_checkpoint_raises(tmp_path):
    cfg = config(run_dir=tmp_path)
    cfg.resume = True
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        train(cfg)


@pytest.mark.parametrize(
    "overrides,match",
    [
        (["gmve.model_gamma=0.995"], r"gmve.model_gamma, optim.gamma: .* must be >= model_gamma"),
        (["env=reacher"], r"env 'reacher' has no analytic reward module; use gmve.reward=learned"),
        (["env.name=cartpole"], r"unknown env 'cartpole'"),
        (
            ["collector.init_random_frames=300"],
            r"init_random_frames \(300\) must be >= 0 and below",
        ),
        (
            ["gamma_model.burn_in_model_gamma=0.9"],
            r"burn_in_model_gamma: start \(the burn-in discount γ_0=0.9\) must be <= end",
        ),
        (["gmve.reward_convention=arrival"], r"analytic rewards are departure-convention"),
        (["collector.num_workers=3"], r"must be a multiple of collector.num_workers"),
        (["value_target=mc"], r"value_target must be 'gmve' or 'td0'"),
        (["gmve.switch_on_updates=-1"], r"gmve.switch_on_updates must be >= 0, got -1"),
        (
            ["gmve.horizon_weighting=steve"],
            r"gmve.horizon_weighting: horizon_weighting must be one of",
        ),
        (["gmve.horizon_weighting=[0.5,0.6]"], r"gmve.horizon_weighting: .* must sum to 1"),
        (["gmve.horizon_weighting=[1.0]"], r"horizon \+ 1 = 2, got 1"),
        (
            ["gmve.horizon_weighting=inverse_variance", "gmve.num_samples=1"],
            r"needs num_samples >= 2, got 1 .*\(e.g. gmve.num_samples=4\)",
        ),
        (
            ["gmve.horizon_weighting=shrinkage", "gmve.num_samples=1"],
            r"horizon_weighting='shrinkage' estimates variances .* >= 2, got 1",
        ),
        (["optim.loss_function=huber"], r"optim.loss_function must be one of \['l2', "),
        (
            ["env=reacher", "gmve.reward=learned", "gamma_model=simulator"],
            r"gamma_model=simulator needs a batched simulator of the env; env 'reacher'",
        ),
        (
            ["env=reacher", "gmve.reward=learned", "gmve.oracle_diagnostic=true"],
            r"gmve.oracle_diagnostic needs a batched simulator of the env; env 'reacher'",
        ),
    ],
)
def test_config_validation(overrides, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        validate_config(config(overrides=overrides, run_dir=tmp_path))


@pytest.mark.parametrize("loss_function", ["l2", "smooth_l1"])
def test_critic_loss_function(loss_function):
    """optim.loss_function reaches SACLoss: with l2 the critic loss is the paper's ½(Q - y)²
    (summed over the two critics, mean over the batch) and its gradient grows with the target
    error; with smooth_l1 (Huber, δ = 1) the gradient is the same for targets 10× further
    away once every |Q - y| > 1, the sign-only regression that fits a noisy target's median."""
    from torchrl_gamma.envs import make_env

    torch.manual_seed(0)
    cfg = config(name="sac", overrides=[f"optim.loss_function={loss_function}"], flow=False)
    env = make_env("pendulum", seed=0)
    loss = build_parts(cfg, env, torch.device("cpu")).sac_loss
    batch = env.rollout(32, break_when_any_done=False)
    bias = loss.qvalue_network_params["module", "4", "bias"]  # the critics' output bias
    grads, values = [], []
    for scale in (1.0, 10.0):
        b = batch.clone()
        b["next", "reward"] = b["next", "reward"] * scale - 5.0  # every |Q - y| > 1
        torch.manual_seed(1)  # the same a' ~ π(s') for both
        out = loss(b)
        grads.append(torch.autograd.grad(out["loss_qvalue"], bias)[0])
        values.append(out["loss_qvalue"].detach())
    if loss_function == "l2":
        assert grads[1].abs().min() > 5 * grads[0].abs().max()
    else:  # ±1 per sample and critic: the target's size is invisible to the critic
        torch.testing.assert_close(grads[0], grads[1])
    assert values[1] > values[0]


@pytest.mark.parametrize("clamp", [True, False])
def test_value_expansion_samples_respect_the_observation_space(clamp):
    """With gmve.clamp_to_observation_spec the estimator samples through a ClampedGammaModel
    view of the *trained* model (same parameters); without it, the model itself."""
    from torchrl_gamma import ClampedGammaModel
    from torchrl_gamma.envs import make_env

    cfg = config(overrides=[f"gmve.clamp_to_observation_spec={str(clamp).lower()}"])
    env = make_env("pendulum", seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    used = parts.sac_loss.value_estimator.gamma_model
    trained = parts.gamma_loss.gamma_model
    if not clamp:
        assert used is trained
        return
    assert isinstance(used, ClampedGammaModel) and used.inner is trained
    # far outside the box: samples come back on the unit circle and within |θ̇| <= 8
    obs = torch.tensor([[3.0, -4.0, 30.0]]).expand(500, 3)
    x = used.sample(obs, torch.zeros(500, 1)).detach()
    torch.testing.assert_close(x[:, 0] ** 2 + x[:, 1] ** 2, torch.ones(500))
    assert float(x[:, 2].abs().max()) <= 8.0


def test_evaluation_reports_the_fraction_of_episodes_that_reach_the_goal():
    """MountainCar terminates at the goal: pushing with the velocity (bang-bang) gets there,
    doing nothing never does (999 steps of r = x ≈ -0.5)."""
    from tensordict.nn import TensorDictModule

    env = make_env("mountaincar", seed=0)
    pump = TensorDictModule(
        lambda o: torch.sign(o[..., 1:2]) + (o[..., 1:2] == 0), ["observation"], ["action"]
    )
    idle = TensorDictModule(lambda o: torch.zeros_like(o[..., :1]), ["observation"], ["action"])
    ret, goal = evaluate(env, pump, episodes=2)
    assert goal == 1.0 and ret > -200
    ret, goal = evaluate(env, idle, episodes=1)
    assert goal == 0.0 and ret < -400


class _ConstantAction(torch.nn.Module):
    """A policy whose action is its one parameter: what a worker acts with shows its weights."""

    def __init__(self):
        super().__init__()
        self.value = torch.nn.Parameter(torch.full((1,), 0.5))

    def forward(self, observation):
        return self.value.expand(*observation.shape[:-1], 1)


def test_multi_process_workers_act_with_the_weights_of_the_last_update_policy_weights():
    """collector.num_workers=2: a weight change reaches the workers at update_policy_weights_()
    and not before (atomic weight sync), so a batch is acted by one version of the policy."""
    from tensordict.nn import TensorDictModule

    cfg = config(overrides=["collector.num_workers=2", "collector.frames_per_batch=20"])
    actor = TensorDictModule(_ConstantAction(), ["observation"], ["action"])
    c = cfg.collector
    collector = make_collector(
        "pendulum",
        0,
        actor,
        frames_per_batch=c.frames_per_batch,
        total_frames=-1,
        init_random_frames=0,
        device=torch.device("cpu"),
        num_workers=c.num_workers,
    )
    try:
        batches = iter(collector)
        assert torch.all(next(batches)["action"] == 0.5)
        with torch.no_grad():
            actor.module.value.fill_(-0.5)  # an optimiser step, not yet sent
        for _ in range(2):  # the workers may have started the next batch already
            assert torch.all(next(batches)["action"] == 0.5)
        collector.update_policy_weights_()
        next(batches)  # at most one batch begun before the update
        assert torch.all(next(batches)["action"] == -0.5)
    finally:
        collector.shutdown()


def _non_finite_entries(state) -> int:
    """Non-finite entries in every floating tensor of a checkpoint (nested dicts, lists), but
    its replay buffer: env data, whose storage past the filled rows is uninitialised memory."""
    if torch.is_tensor(state):
        return int((~torch.isfinite(state)).sum()) if state.is_floating_point() else 0
    if isinstance(state, dict):
        return sum(_non_finite_entries(v) for k, v in state.items() if k != "replay_buffer")
    if isinstance(state, list | tuple):
        return sum(_non_finite_entries(v) for v in state)
    if hasattr(state, "items"):  # TensorDict
        return sum(_non_finite_entries(v) for _, v in state.items(True, True))
    return 0


@pytest.mark.parametrize(
    "name,override,quantity",
    [("sac", "optim.lr=1e6", "sac"), ("sac_gmve", "gamma_model.lr=1e6", "gamma_model")],
)
def test_a_diverging_run_stops_and_its_checkpoint_stays_finite(name, override, quantity, tmp_path):
    """A learning rate of 1e6 drives the losses (or the optimiser's moments) to NaN/inf: the run
    stops at that round, names the update and the quantity, and never writes that state."""
    from torchrl_gamma.recipes.guard import NonFiniteError

    cfg = config(name, overrides=[override, "checkpoint.every=50"], run_dir=tmp_path)
    with pytest.raises(NonFiniteError, match=rf"{quantity} .*(nan|inf|not finite).*lr=1"):
        train(cfg)
    state = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)
    assert state["frames"] >= 100  # the random phase's checkpoints were written ...
    assert _non_finite_entries(state) == 0  # ... and nothing non-finite after them
    if name == "sac":  # fixed, the run resumes from that sound state and finishes
        cfg.optim.lr, cfg.resume = 3e-4, True
        summary = train(cfg)
        assert summary["frames"] == 300 and summary["resumed_from_frames"] == state["frames"]
        final = torch.load(summary["checkpoint"], weights_only=False)
        assert _non_finite_entries(final) == 0


def test_a_users_mistake_is_one_line_and_exit_status_2(tmp_path):
    """From the command line: the message, no traceback, no hydra tail."""
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "sac.py"), f"run_dir={run_dir}", "resume=true"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "TQDM_DISABLE": "1"},
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: checkpoint"), proc.stderr
    assert "Traceback" not in proc.stderr and "HYDRA_FULL_ERROR" not in proc.stderr


def test_a_bug_still_shows_its_traceback():
    from torchrl_gamma.recipes.cli import run_or_exit

    def bug():
        raise KeyError("a genuine bug")

    with pytest.raises(KeyError, match="a genuine bug"):
        run_or_exit(bug)
