"""Prediction quality of γ-models against Monte-Carlo ground truth (the paper's Figs. 3, 4, 6).

For a policy trained by the SAC recipe (trained here once and cached, or any recipe checkpoint
via ``--policy-dir``), γ-models are trained by generative TD on that run's replay buffer
(a' ~ π(s'), the fixed final policy) and compared, for K start pairs (s, a) drawn from the
buffer, with exact samples of μ(·|s, a; γ) from the simulator
(:func:`torchrl_gamma.validation.monte_carlo_occupancy`, cached on disk by env, policy, γ).

Metrics per start, averaged over starts in ``summary.csv``:

- ``emd``: exact earth mover's distance (W1, Euclidean cost on observations, optimal assignment)
  between N model samples and N ground-truth samples — the metric of the γ-model literature
  (Temporal Difference Flows reports it the same way). ``energy`` (squared energy distance, an
  unbiased estimator) and ``sw2`` (sliced W2) are reported beside it.
- ``nll``: −mean log μ(s_e | s, a) of the ground-truth samples (models with a density only).
- ``value_mse``: squared error of V(s, a) = (1-γ)^{-1} E_μ[r_π(s_e)] against the same formula on
  ground-truth samples (r_π(x) = r(x, a~π(x)), departure rewards; Q(s, a) = r(s, a) + γ V).
  ``value_rel`` divides it by the variance of the true values over the starts (the scale of V
  grows as (1-γ)^{-1}, so raw MSEs are not comparable across γ; 1 means no better than one
  constant value for every start).

Plots: ``samples_<env>.png`` (model samples over ground truth for 3 starts, per model and γ, in
the two most telling coordinates), ``value_map_pendulum.png`` (Q over (θ, θ̇) from each γ-model
beside Monte-Carlo returns, at the largest γ), ``metrics_vs_gamma.png``.

Any :class:`~torchrl_gamma.GammaModelModule` is compared by the same code: add a
:class:`ModelSpec` to :data:`MODELS` (or call :func:`evaluate_gamma_model` on a trained one), or
``--load name=path.pt`` evaluates a ``torch.save``'d module without training it.

Training budget: ``--steps`` 1,500 updates per model with a target-network rate ``--tau`` 0.05
(ten times the paper's 0.005). Generative TD converges like fitted value iteration: each
1/τ updates apply the Bellman operator about once, contracting the error by γ, so τ = 0.005 needs
~200·ln(10)/ln(1/γ) ≈ 4,400 updates at γ = 0.9 (44,000 at 0.99) for a tenth of the initial
error. Measured on Pendulum at γ = 0.9 and 1,500 updates: τ = 0.005 gave EMD 1.34 / value MSE
572 (flow, mle) and 1.35 / 442 (flow matching); τ = 0.05 gave 0.97 / 61 and 1.00 / 25.

    python benchmarks/prediction.py                  # Pendulum + Acrobot, 4 γ, 3 models
    python benchmarks/prediction.py --envs pendulum --gammas 0.99 --models flow_mle --steps 8000
    python benchmarks/prediction.py --smoke          # tiny (CI)
    python benchmarks/prediction.py --address auto   # one Ray task per model, on a cluster
    python benchmarks/prediction.py --models "" --merge a/metrics.csv --merge b/metrics.csv --out c
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "False")  # target updates are GammaModelTrainer's

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.envs import ExplorationType, set_exploration_type  # noqa: E402

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
from _runner import add_runner_arguments, ray_session, run_tasks  # noqa: E402

from torchrl_gamma import (  # noqa: E402
    DiscountSchedule,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelModule,
    GammaModelTrainer,
    GANGammaModel,
)
from torchrl_gamma.envs import ENVIRONMENTS, make_env, make_gym_env, reward_module_for  # noqa: E402
from torchrl_gamma.functional import (  # noqa: E402
    earth_movers_distance,
    energy_distance,
    sliced_wasserstein,
)
from torchrl_gamma.validation import monte_carlo_occupancy, monte_carlo_value  # noqa: E402


@dataclass(frozen=True)
class ModelSpec:
    """How to build and train one γ-model family for the benchmark."""

    build: Callable[[int, int, tuple], GammaModelModule]  # (obs_dim, act_dim, hidden) -> model
    objective: str
    hidden_sizes: tuple = (128, 128)
    lr: float = 1e-3
    betas: tuple = (0.9, 0.999)
    batch_size: int = 256
    num_samples: int | None = None  # generator samples per pair (GAN objectives)


def _flow(o, a, hidden):
    return FlowGammaModel(o, a, num_layers=4, num_bins=16, hidden_sizes=hidden, delta=True)


def _flow_matching(o, a, hidden):
    return FlowMatchingGammaModel(o, a, hidden_sizes=hidden, num_steps=8, delta=True)


def _gan(o, a, hidden):
    return GANGammaModel(o, a, noise_dim=16, hidden_sizes=hidden, delta=True)


MODELS: dict[str, ModelSpec] = {
    "flow_density": ModelSpec(_flow, "density"),
    "flow_mle": ModelSpec(_flow, "mle"),
    # flow matching (Temporal Difference Flows), the recipe's gamma_model=flow_matching
    "fm_td2": ModelSpec(_flow_matching, "td2_cfm", hidden_sizes=(256, 256), lr=3e-4),
    "fm_td_cfm": ModelSpec(_flow_matching, "td_cfm", hidden_sizes=(256, 256), lr=3e-4),
    "gan": ModelSpec(
        _gan,
        "gan",
        hidden_sizes=(256, 256),
        lr=1e-4,
        betas=(0.5, 0.9),
        batch_size=128,
        num_samples=16,
    ),
}


def _angles(o, i, j):
    return np.arctan2(o[..., j], o[..., i])


# env -> (observation -> two plotting coordinates, their names)
PLOT_COORDS = {
    "pendulum": (lambda o: np.stack([_angles(o, 0, 1), o[..., 2]], -1), ("θ", "dθ/dt")),
    "acrobot": (lambda o: np.stack([_angles(o, 0, 1), _angles(o, 2, 3)], -1), ("θ0", "θ1")),
}


# ------------------------------------------------------------------------------ policy
def policy_config(env: str, frames: int, run_dir: Path, smoke: bool):
    from hydra import compose, initialize_config_dir

    overrides = [
        f"env={env}",
        f"collector.total_frames={frames}",
        "logger.backend=csv",
        f"logger.eval_every={max(frames // 4, 1)}",
        f"run_dir={run_dir}",
    ]
    if smoke:
        overrides += [
            "collector.init_random_frames=100",
            "collector.frames_per_batch=50",
            "replay_buffer.batch_size=32",
            "network.hidden_sizes=[32,32]",
            "logger.eval_episodes=1",
        ]
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
        return compose("sac", overrides=overrides)


def load_policy(env: str, policy_dir: Path, frames: int, smoke: bool):
    """The SAC recipe's actor and replay buffer from ``policy_dir`` (trained there if absent).

    Returns ``(actor, transitions TensorDict, policy id)``; the id hashes the actor's weights
    and keys the ground-truth cache.
    """
    sys.path.insert(0, str(ROOT / "recipes"))
    import common
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    ckpt = policy_dir / "checkpoints" / "last.pt"
    cfg = policy_config(env, frames, policy_dir, smoke)
    if not ckpt.exists():
        print(f"training a SAC policy for {env} ({frames} frames) into {policy_dir}", flush=True)
        os.environ.setdefault("TQDM_DISABLE", "1")
        common.train(cfg)
    state = torch.load(ckpt, weights_only=False)
    saved = state["fingerprint"]
    cfg.network = saved["network"]  # build the networks the checkpoint holds
    parts = common.build_parts(cfg, make_env(env), torch.device("cpu"))
    parts.sac_loss.load_state_dict(state["sac_loss"])
    rb = ReplayBuffer(storage=LazyTensorStorage(saved["replay_buffer"]["size"]))
    rb.load_state_dict(state["replay_buffer"])
    data = rb[: len(rb)]
    digest = hashlib.sha1()
    for p in parts.actor.parameters():
        digest.update(p.detach().numpy().tobytes())
    return parts.actor, data, digest.hexdigest()[:10]


def numpy_policy(actor):
    """Batched numpy policy (stochastic: the policy the γ-models are trained for)."""

    @torch.no_grad()
    def policy(obs):
        td = TensorDict(
            observation=torch.as_tensor(obs, dtype=torch.float32), batch_size=[len(obs)]
        )
        with set_exploration_type(ExplorationType.RANDOM):
            return actor(td)["action"].numpy()

    return policy


@torch.no_grad()
def sample_actions(actor, obs: torch.Tensor) -> torch.Tensor:
    td = TensorDict(observation=obs, batch_size=obs.shape[:-1])
    with set_exploration_type(ExplorationType.RANDOM):
        return actor(td)["action"]


@torch.no_grad()
def reward_pi(reward, actor, obs: torch.Tensor) -> torch.Tensor:
    """r_π(x) = r(x, a), a ~ π(x) (one action per state)."""
    td = TensorDict(observation=obs, action=sample_actions(actor, obs), batch_size=obs.shape[:-1])
    return reward(td)["reward"].reshape(obs.shape[:-1])


# --------------------------------------------------------------------------- ground truth
def _save_atomic(path: Path, array) -> None:
    """``np.save`` through a temporary file: concurrent runs never read a half-written cache."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
    np.save(tmp, array)
    os.replace(tmp, path)


def ground_truth(env, actor, policy_id, obs, act, gamma, num_samples, cache: Path, seed=0):
    """Monte-Carlo samples ``[K, N, obs_dim]`` of μ(·|s, a; γ), cached by env/policy/γ/starts."""
    starts = hashlib.sha1(obs.numpy().tobytes() + act.numpy().tobytes()).hexdigest()[:8]
    path = cache / f"{env}_{policy_id}_{starts}_g{gamma}_N{num_samples}_s{seed}.npy"
    if path.exists():
        return np.load(path)
    to_state = ENVIRONMENTS[env].state_from_observation
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    samples = monte_carlo_occupancy(
        lambda: make_gym_env(env),
        numpy_policy(actor),
        to_state(obs.double().numpy()),
        act.numpy(),
        gamma,
        num_samples,
        seed=seed,
    )
    _save_atomic(path, samples)
    print(f"  ground truth {env} γ={gamma}: {time.perf_counter() - t0:.0f} s", flush=True)
    return samples


# ------------------------------------------------------------------------------ training
def train_gamma_model(
    spec: ModelSpec, obs_dim, act_dim, data, actor, gamma, steps, hidden, seed, tau
):
    """Generative TD on ``data`` for ``steps`` updates (γ ramped from 0.5 over the first half,
    target network moved by Polyak averaging at rate ``tau``).

    Returns ``(model, seconds)``.
    """
    torch.manual_seed(seed)
    model = spec.build(obs_dim, act_dim, hidden)
    if hasattr(model, "fit_normalization"):
        model.fit_normalization(data["observation"])
    loss = GammaModelLoss(
        model,
        actor_network=actor,
        gamma=gamma,
        objective=spec.objective,
        num_samples=spec.num_samples,
    )
    loss.target_gamma_model_params.data.update_(loss.gamma_model_params.data)
    start = min(0.5, gamma)
    schedule = DiscountSchedule(
        loss, start=start, end=gamma, burn_in_steps=steps // 4, ramp_steps=steps // 4
    )
    trainer = GammaModelTrainer(loss, lr=spec.lr, betas=spec.betas, tau=tau, schedule=schedule)
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(len(data), (spec.batch_size,), generator=g)
        trainer.step(data[idx])
    return model, time.perf_counter() - t0


# ---------------------------------------------------------------------------- evaluation
@torch.no_grad()
def evaluate_gamma_model(model, obs, act, truth, reward, actor, gamma, seed=0):
    """Metrics of ``model`` against ground-truth samples ``truth [K, N, D]``; one dict per start.

    Also returns the model's samples ``[K, N, D]`` (for plots).
    """
    torch.manual_seed(seed)  # the same r_π actions on the ground truth for every model
    truth = torch.as_tensor(truth, dtype=torch.float32)
    n = truth.shape[1]
    r_true = reward_pi(reward, actor, truth)  # [K, N]
    v_true = r_true.mean(1) / (1 - gamma)
    samples = model.sample(obs, act, num_samples=n).transpose(0, 1)  # [K, N, D]
    v_model = reward_pi(reward, actor, samples).mean(1) / (1 - gamma)
    nll = None
    if model.has_log_prob:
        nll = -model.log_prob(truth.transpose(0, 1), obs, act).mean(0)  # [K]
    g = torch.Generator().manual_seed(seed)
    rows = []
    for k in range(len(obs)):
        x, y = samples[k].double(), truth[k].double()
        rows.append(
            dict(
                start=k,
                emd=float(earth_movers_distance(x, y)),
                energy=float(energy_distance(x, y)),
                sw2=float(sliced_wasserstein(x, y, 128, generator=g)),
                nll=float(nll[k]) if nll is not None else float("nan"),
                value_model=float(v_model[k]),
                value_mc=float(v_true[k]),
                value_se=float(r_true[k].std() / (1 - gamma) / n**0.5),
            )
        )
    return rows, samples.numpy()


def value_map(env, model_list, actor, reward, gamma, grid, model_samples, rollouts, cache):
    """Q(s, a) on a (θ, dθ/dt) grid for Pendulum: Monte-Carlo returns and each γ-model's
    r(s, a) + γ (1-γ)^{-1} E_μ[r_π]. One action a ~ π(s) per grid point, shared by all."""
    th, thd = np.meshgrid(np.linspace(-np.pi, np.pi, grid), np.linspace(-8, 8, grid))
    states = np.stack([th.ravel(), thd.ravel()], -1)
    obs = torch.tensor(
        np.stack([np.cos(states[:, 0]), np.sin(states[:, 0]), states[:, 1]], -1),
        dtype=torch.float32,
    )
    torch.manual_seed(1)
    act = sample_actions(actor, obs)
    path = (
        cache
        / f"valuemap_{env}_{hashlib.sha1(act.numpy().tobytes()).hexdigest()[:8]}_g{gamma}_{grid}_{rollouts}.npy"
    )
    if path.exists():
        q_mc = np.load(path)
    else:
        reps = np.repeat(np.arange(len(states)), rollouts)
        q, _ = monte_carlo_value(
            lambda: make_gym_env(env),
            numpy_policy(actor),
            states[reps],
            act.numpy()[reps],
            gamma,
            1,
        )
        q_mc = q.reshape(len(states), rollouts).mean(1)
        _save_atomic(path, q_mc)
    maps = {"Monte Carlo": q_mc.reshape(grid, grid)}
    with torch.no_grad():
        r0 = reward(TensorDict(observation=obs, action=act, batch_size=[len(obs)]))["reward"]
        for name, model in model_list:
            x = model.sample(obs, act, num_samples=model_samples)  # [S, G², D]
            v = reward_pi(reward, actor, x).mean(0) / (1 - gamma)
            maps[name] = (r0.reshape(-1) + gamma * v).numpy().reshape(grid, grid)
    return th, thd, maps


# ---------------------------------------------------------------------------------- cells
def cell_inputs(env, gamma, args) -> dict:
    """What every model of one (env, γ) cell is evaluated on: the policy and its buffer, the
    start pairs and their Monte-Carlo ground truth (computed here once, then cached), and —
    for Pendulum at the largest γ — the value map's Monte-Carlo returns (cached too)."""
    torch.set_num_threads(1)
    actor, data, policy_id = load_policy(env, policy_dir(args, env), args.policy_frames, args.smoke)
    g = torch.Generator().manual_seed(args.seed)
    idx = torch.randperm(len(data), generator=g)[: args.starts]
    obs, act = data["observation"][idx], data["action"][idx]
    truth = ground_truth(env, actor, policy_id, obs, act, gamma, args.samples, Path(args.cache))
    return dict(actor=actor, data=data, obs=obs, act=act, truth=truth)


def has_value_map(env, gamma, args) -> bool:
    return env == "pendulum" and gamma == max(args.gamma_list)


def prepare_cell(env, gamma, args) -> None:
    """A Ray task: the cell's ground truth (and value-map returns) into the cache, before its
    model tasks read them — so that they are simulated once, not once per model."""
    inputs = cell_inputs(env, gamma, args)
    if has_value_map(env, gamma, args):
        reward = reward_module_for(env)
        value_map(env, [], inputs["actor"], reward, gamma, *_map_args(args))


def _map_args(args):
    return args.grid, args.map_samples, args.map_rollouts, Path(args.cache)


def run_model(env, gamma, name, args, loaded) -> dict:
    """A Ray task: train (or load) one γ-model at one (env, γ) and evaluate it on the cell's
    cached ground truth; returns its per-start rows, samples and value map (Pendulum)."""
    inputs = cell_inputs(env, gamma, args)
    actor, data, obs, act = (inputs[k] for k in ("actor", "data", "obs", "act"))
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    reward = reward_module_for(env)
    if name in loaded:
        model, seconds, steps = torch.load(loaded[name], weights_only=False), 0.0, 0
    else:
        spec = MODELS[name]
        hidden = (16,) if args.smoke else spec.hidden_sizes
        model, seconds = train_gamma_model(
            spec, obs_dim, act_dim, data, actor, gamma, args.steps, hidden, args.seed, args.tau
        )
        steps = args.steps
    model.eval()
    per_start, samples = evaluate_gamma_model(
        model, obs, act, inputs["truth"], reward, actor, gamma, seed=args.seed
    )
    for r in per_start:
        r.update(env=env, gamma=gamma, model=name, train_steps=steps, train_seconds=seconds)
    emd = np.mean([r["emd"] for r in per_start])
    mse = np.mean([(r["value_model"] - r["value_mc"]) ** 2 for r in per_start])
    print(
        f"  {env:9s} γ={gamma:<5} {name:13s} EMD {emd:7.3f}  value MSE {mse:10.3f}  "
        f"train {seconds:5.0f} s",
        flush=True,
    )
    out = dict(rows=per_start, samples=samples, truth=inputs["truth"][:3], obs=obs[:3].numpy())
    if has_value_map(env, gamma, args):
        out["value_map"] = value_map(env, [(name, model)], actor, reward, gamma, *_map_args(args))
    return out


def merge_cells(jobs, results: dict, models) -> dict:
    """Per (env, γ): the models' rows, samples and value maps together, in ``models`` order."""
    cells = {}
    for job in jobs:
        parts = [results[(*job, name)] for name in models]
        cell = dict(
            rows=[r for p in parts for r in p["rows"]],
            samples={name: p["samples"] for name, p in zip(models, parts, strict=True)},
            truth=parts[0]["truth"],
            obs=parts[0]["obs"],
        )
        if "value_map" in parts[0]:
            th, thd, maps = parts[0]["value_map"]
            for p in parts[1:]:
                maps.update(p["value_map"][2])
            cell["value_map"] = (th, thd, maps)
        cells[job] = cell
    return cells


def policy_dir(args, env) -> Path:
    return Path(args.policy_dir.format(env=env))


# ----------------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_samples(env, cells, models, gammas, path):
    plt = _plt()
    coords, names = PLOT_COORDS[env]
    fig, axes = plt.subplots(
        len(models), len(gammas), figsize=(3 * len(gammas), 2.8 * len(models)), squeeze=False
    )
    colors = ["tab:blue", "tab:orange", "tab:green"]
    for j, gamma in enumerate(gammas):
        cell = cells[(env, gamma)]
        for i, name in enumerate(models):
            ax = axes[i][j]
            for k in range(len(cell["truth"])):
                t, m = coords(cell["truth"][k]), coords(cell["samples"][name][k])
                ax.scatter(*t.T, s=3, c="lightgrey", label="ground truth" if k == 0 else None)
                ax.scatter(*m.T, s=3, c=colors[k % 3], alpha=0.4)
                ax.scatter(
                    *coords(cell["obs"][k]).T, marker="*", s=120, c=colors[k % 3], edgecolors="k"
                )
            ax.set_title(f"{name}, γ={gamma}", fontsize=9)
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{env}: γ-model samples (colour), Monte Carlo (grey), ★ start", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_value_map(th, thd, maps, gamma, path):
    plt = _plt()
    fig, axes = plt.subplots(
        1, len(maps), figsize=(3.2 * len(maps) + 1, 3.4), squeeze=False, layout="constrained"
    )
    truth = maps["Monte Carlo"]  # one colour scale, the true one: model errors saturate
    for ax, (name, m) in zip(axes[0], maps.items(), strict=True):
        im = ax.pcolormesh(th, thd, m, vmin=truth.min(), vmax=truth.max(), shading="auto")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("θ")
    axes[0][0].set_ylabel("dθ/dt")
    fig.colorbar(im, ax=axes[0].tolist())
    fig.suptitle(f"Pendulum Q(s, a~π(s)), γ = {gamma} (colour scale of the Monte-Carlo map)")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_metrics(summary, envs, models, path):
    plt = _plt()
    metrics = [
        ("emd", "EMD"),
        ("nll", "NLL"),
        ("value_mse", "value MSE"),
        ("value_rel", "value MSE / Var(V) over starts"),
    ]
    fig, axes = plt.subplots(len(envs), len(metrics), figsize=(14, 3 * len(envs)), squeeze=False)
    for i, env in enumerate(envs):
        for j, (key, label) in enumerate(metrics):
            ax = axes[i][j]
            for name in models:
                pts = sorted(
                    (s["gamma"], s[key]) for s in summary if s["env"] == env and s["model"] == name
                )
                if pts and np.isfinite([p[1] for p in pts]).any():
                    ax.plot(*zip(*pts, strict=True), "o-", label=name)
            ax.set_xlabel("γ")
            ax.set_title(f"{env}: {label}", fontsize=9)
            if key.startswith("value"):
                ax.set_yscale("log")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def merge_rows(rows, path: Path, ours: set) -> list[dict]:
    """``rows`` plus the rows of ``path`` (another run's metrics.csv) for models not in ``ours``.

    Every cell of the other run joins (also (env, γ) cells this run lacks); where both runs hold
    a start, their Monte-Carlo values must agree (same policy, starts and ground truth), and at
    least one start must be shared when both runs have rows — otherwise nothing proves the two
    runs measured the same thing.
    """
    with open(path) as f:
        other = list(csv.DictReader(f))
    truth = {(r["env"], r["gamma"], r["start"]): r["value_mc"] for r in rows}
    merged, checked = list(rows), 0
    for r in other:
        key = (r["env"], float(r["gamma"]), int(r["start"]))
        if r["model"] in ours:
            continue
        if key in truth:
            # same ground truth -> same value up to the r_π action draws of older runs (~1e-4)
            if abs(float(r["value_mc"]) - truth[key]) > 1e-3 * max(1.0, abs(truth[key])):
                raise SystemExit(
                    f"--merge {path}: start {key} has Monte-Carlo value {r['value_mc']} there "
                    f"and {truth[key]} here: another policy or other starts, cannot compare"
                )
            checked += 1
        merged.append(
            {k: (v if k in ("env", "model") else float(v)) for k, v in r.items()}
            | {"gamma": key[1], "start": key[2], "train_steps": int(float(r["train_steps"]))}
        )
    if rows and len(merged) > len(rows) and not checked:
        raise SystemExit(
            f"--merge {path}: no (env, γ, start) in common with the rows so far, so nothing "
            "shows they share a policy and ground truth; merge runs that share at least one γ"
        )
    return merged


def _ratio(a, b) -> float:
    return float(a / b) if b > 0 else float("nan")


def summarise(rows):
    out = []
    keys = sorted({(r["env"], r["gamma"], r["model"]) for r in rows})
    for env, gamma, name in keys:
        rs = [r for r in rows if (r["env"], r["gamma"], r["model"]) == (env, gamma, name)]
        value_mse = float(np.mean([(r["value_model"] - r["value_mc"]) ** 2 for r in rs]))
        out.append(
            dict(
                env=env,
                gamma=gamma,
                model=name,
                starts=len(rs),
                emd=float(np.mean([r["emd"] for r in rs])),
                energy=float(np.mean([r["energy"] for r in rs])),
                sw2=float(np.mean([r["sw2"] for r in rs])),
                nll=float(np.mean([r["nll"] for r in rs])),
                value_mse=value_mse,
                value_mc_se2=float(np.mean([r["value_se"] ** 2 for r in rs])),
                # value MSE / variance of the true values over starts: 1 = no better than
                # predicting every start's value by their mean
                value_rel=_ratio(value_mse, np.var([r["value_mc"] for r in rs])),
                train_steps=rs[0]["train_steps"],
                train_seconds=rs[0]["train_seconds"],
            )
        )
    return out


def summary_markdown(summary) -> str:
    """The summary as a markdown table (README-ready), one row per env and γ, models side by
    side: EMD / value MSE (in parentheses: relative to the variance of the true values over
    starts, 1 = no better than one constant value)."""
    models = list(dict.fromkeys(r["model"] for r in summary))
    cells = {(r["env"], r["gamma"], r["model"]): r for r in summary}
    lines = [
        "| env | γ | " + " | ".join(f"{m} EMD / value MSE (rel.)" for m in models) + " |",
        "|---|---|" + "---|" * len(models),
    ]
    for env, gamma in dict.fromkeys((r["env"], r["gamma"]) for r in summary):
        row = []
        for m in models:
            r = cells.get((env, gamma, m))
            row.append(
                f"{r['emd']:.3f} / {r['value_mse']:.3g} ({r['value_rel']:.2g})" if r else "–"
            )
        lines.append(f"| {env} | {gamma} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pendulum,acrobot")
    parser.add_argument("--gammas", default="0.5,0.9,0.95,0.99")
    parser.add_argument("--models", default="flow_density,flow_mle,gan")
    parser.add_argument("--load", action="append", default=[], help="name=path.pt (no training)")
    parser.add_argument("--steps", type=int, default=1500, help="γ-model updates per model")
    parser.add_argument(
        "--tau",
        type=float,
        default=0.05,
        help="target network Polyak rate (the paper's 0.005 needs far more than --steps updates "
        "for the TD fixed point to propagate at γ ≥ 0.9)",
    )
    parser.add_argument("--starts", type=int, default=8, help="start pairs (s, a)")
    parser.add_argument("--samples", type=int, default=512, help="samples per start")
    parser.add_argument("--grid", type=int, default=15, help="value map grid per axis")
    parser.add_argument("--map-samples", type=int, default=128)
    parser.add_argument("--map-rollouts", type=int, default=8)
    parser.add_argument("--policy-frames", type=int, default=6000)
    parser.add_argument("--policy-dir", default=str(ROOT / "benchmarks/cache/policies/{env}"))
    parser.add_argument("--cache", default=str(ROOT / "benchmarks/cache/ground_truth"))
    parser.add_argument("--out", default=str(ROOT / "results" / "prediction"))
    parser.add_argument(
        "--merge",
        action="append",
        default=[],
        help="metrics.csv of an earlier run on the same policy and starts (repeatable): its "
        "models join the summary and metric plots (checked: same Monte-Carlo values per start); "
        "with --models '' the runs are only merged",
    )
    add_runner_arguments(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:
        args.envs, args.gammas = "pendulum", "0.5,0.9"
        if args.models == parser.get_default("models"):
            args.models = "flow_mle,gan"
        args.steps, args.starts, args.samples, args.policy_frames = 10, 2, 32, 300
        args.grid, args.map_samples, args.map_rollouts = 3, 8, 2
        args.policy_dir = str(Path(args.out) / "policies" / "{env}")  # never the real cache
        args.cache = str(Path(args.out) / "ground_truth")
    envs = args.envs.split(",")
    args.gamma_list = [float(g) for g in args.gammas.split(",")]
    loaded = dict(item.split("=", 1) for item in args.load)
    models = [m for m in args.models.split(",") if m] + list(loaded)
    for name in models:
        if name not in MODELS and name not in loaded:
            raise SystemExit(f"unknown model {name!r}; choose from {sorted(MODELS)} or --load")
    for env in envs:
        if env not in PLOT_COORDS:
            raise SystemExit(f"env {env!r} not supported here; choose from {sorted(PLOT_COORDS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [(env, gamma) for env in envs for gamma in args.gamma_list] if models else []
    for env in dict.fromkeys(env for env, _ in jobs):  # each policy once, before the workers
        load_policy(env, policy_dir(args, env), args.policy_frames, args.smoke)
    # Ray tasks: first each (env, γ) cell's ground truth into the cache (--cache, shared by
    # every node), then one task per (env, γ, model); results come back through Ray
    with ray_session(workers=args.workers, address=args.address):
        for _ in run_tasks(prepare_cell, [(*job, args) for job in jobs]):
            pass
        tasks = [(*job, name, args, loaded) for job in jobs for name in models]
        results = {task[:3]: out for task, out in run_tasks(run_model, tasks)}
    cells = merge_cells(jobs, results, models)
    rows = [r for c in cells.values() for r in c["rows"]]
    here = list(models)  # the models with samples (plots of samples show these)
    for path in args.merge:
        rows = merge_rows(rows, Path(path), set(models) | {r["model"] for r in rows})
    models = list(dict.fromkeys([*models, *(r["model"] for r in rows)]))
    if not rows:
        raise SystemExit("no models: give --models, --load or --merge")
    summary = summarise(rows)
    _write_csv(out / "metrics.csv", rows)
    _write_csv(out / "summary.csv", summary)
    (out / "summary.md").write_text(summary_markdown(summary))
    for env in envs if here else []:
        plot_samples(env, cells, here, args.gamma_list, out / f"samples_{env}.png")
    plot_metrics(summary, envs, models, out / "metrics_vs_gamma.png")
    for cell in cells.values():
        if "value_map" in cell:
            plot_value_map(*cell["value_map"], max(args.gamma_list), out / "value_map_pendulum.png")
    print(
        f"\n{'env':9s} {'γ':>5s} {'model':13s} {'EMD':>8s} {'NLL':>8s} {'value MSE':>11s} "
        f"{'MC se²':>9s} {'train s':>8s}"
    )
    for s in summary:
        print(
            f"{s['env']:9s} {s['gamma']:5} {s['model']:13s} {s['emd']:8.3f} {s['nll']:8.2f} "
            f"{s['value_mse']:11.3f} {s['value_mc_se2']:9.3f} {s['train_seconds']:8.0f}"
        )
    print(f"\nwrote {out} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
