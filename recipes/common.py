"""Shared pieces of the SAC and SAC + γ-MVE recipes: builders, the update step, checkpoints.

Both recipes run :func:`train`; they differ only in ``cfg.value_target`` (``td0`` or ``gmve``),
so that comparisons differ only in the value target. Everything is TorchRL: ``Collector`` /
``MultiSyncCollector``, ``ReplayBuffer``, ``SACLoss``, ``SoftUpdate``, ``get_logger``.
"""

from __future__ import annotations

import math
import os
import random
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from ray_runtime import import_ray, ray_init_kwargs  # recipes/: on sys.path with common
from run_lock import RunDirLock
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, ValueEstimators
from torchrl.record.loggers import get_logger
from torchrl.weight_update import SharedMemWeightSyncScheme
from tqdm import tqdm

from torchrl_gamma import (
    ClampedGammaModel,
    DiscountSchedule,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelTrainer,
    GammaMVEEstimator,
    GANGammaModel,
    GaussianGammaModel,
    RewardModel,
    RewardModelLoss,
)
from torchrl_gamma.envs import ENVIRONMENTS, WorkerEnv, make_env, reward_module_for
from torchrl_gamma.functional.horizon_weights import SAMPLED_WEIGHTINGS, check_horizon_weighting
from torchrl_gamma.objectives.updates import ForeachSoftUpdate, make_adam
from torchrl_gamma.validation import DYNAMICS, SimulatorGammaModel

CHECKPOINT_VERSION = 1
# Config sections whose change makes a checkpoint unusable (network shapes, what is trained).
FINGERPRINT_KEYS = ("env", "value_target", "network", "gamma_model", "gmve", "replay_buffer")


GAMMA_MODEL_TYPES = ("flow", "gan", "gaussian", "flow_matching", "simulator")


class ConfigError(ValueError):
    """An impossible configuration, caught before training starts."""


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (corrupt, or from another configuration)."""


# ----------------------------------------------------------------------------- config
# the critic's regression loss (TorchRL's SACLoss ``loss_function``): l2 is the paper's
# ½(Q - y)², whose minimiser is the mean of the target; smooth_l1 (Huber, δ = 1; TorchRL's
# default) has a gradient of ±1 once |Q - y| > 1 and so regresses towards the target's median
CRITIC_LOSSES = ("l2", "smooth_l1", "l1")


def validate_config(cfg: DictConfig) -> None:
    """Fail fast, with the fix, on settings that cannot work."""
    if cfg.env.name not in ENVIRONMENTS:
        raise ConfigError(
            f"unknown env {cfg.env.name!r}; available: {sorted(ENVIRONMENTS)} (e.g. env=pendulum)"
        )
    if cfg.value_target not in ("gmve", "td0"):
        raise ConfigError(f"value_target must be 'gmve' or 'td0', got {cfg.value_target!r}")
    if cfg.device not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda but no CUDA device is available; use device=auto or cpu")
    c = cfg.collector
    if not 0 <= c.init_random_frames < c.total_frames:
        raise ConfigError(
            f"collector.init_random_frames ({c.init_random_frames}) must be >= 0 and below "
            f"collector.total_frames ({c.total_frames}), or no update would ever run"
        )
    if c.frames_per_batch < 1 or c.num_workers < 1:
        raise ConfigError("collector.frames_per_batch and collector.num_workers must be >= 1")
    if c.backend not in ("local", "ray"):
        raise ConfigError(f"collector.backend must be 'local' or 'ray', got {c.backend!r}")
    if c.frames_per_batch % c.num_workers:
        raise ConfigError(
            f"collector.frames_per_batch ({c.frames_per_batch}) must be a multiple of "
            f"collector.num_workers ({c.num_workers})"
        )
    if cfg.optim.utd_ratio <= 0:
        raise ConfigError(f"optim.utd_ratio must be > 0, got {cfg.optim.utd_ratio}")
    if cfg.optim.loss_function not in CRITIC_LOSSES:
        raise ConfigError(
            f"optim.loss_function must be one of {list(CRITIC_LOSSES)}, got "
            f"{cfg.optim.loss_function!r} (l2: the paper's ½(Q - y)²)"
        )
    if cfg.value_target == "gmve":
        g, gt = cfg.gmve.model_gamma, cfg.optim.gamma
        if not 0 <= g <= gt < 1:
            raise ConfigError(
                f"need 0 <= gmve.model_gamma <= optim.gamma < 1, got model_gamma={g}, gamma={gt}: "
                "a γ-model rollout can only be re-weighted to a longer horizon"
            )
        if cfg.gamma_model.burn_in_gamma > g:
            raise ConfigError(
                f"gamma_model.burn_in_gamma ({cfg.gamma_model.burn_in_gamma}) must be <= "
                f"gmve.model_gamma ({g}); set gamma_model.burn_in_gamma={g}"
            )
        if cfg.gmve.reward not in ("analytic", "learned"):
            raise ConfigError(f"gmve.reward must be analytic or learned, got {cfg.gmve.reward!r}")
        if cfg.gmve.reward == "analytic" and ENVIRONMENTS[cfg.env.name].analytic_reward is None:
            raise ConfigError(
                f"env {cfg.env.name!r} has no analytic reward module; use gmve.reward=learned"
            )
        if cfg.gmve.reward_convention == "arrival" and cfg.gmve.reward == "analytic":
            raise ConfigError(
                "the environments' analytic rewards are departure-convention (r(s_t, a_t)); "
                "gmve.reward_convention=arrival would read them wrongly"
            )
        if cfg.gamma_model.type not in GAMMA_MODEL_TYPES:
            raise ConfigError(
                f"gamma_model.type must be one of {GAMMA_MODEL_TYPES} (config group "
                f"gamma_model=...), got {cfg.gamma_model.type!r}"
            )
        if not (isinstance(cfg.gmve.switch_on_updates, int) and cfg.gmve.switch_on_updates >= 0):
            raise ConfigError(
                f"gmve.switch_on_updates must be an integer >= 0 (0: switch to γ-MVE targets at "
                f"once), got {cfg.gmve.switch_on_updates!r}"
            )
        try:
            weighting = check_horizon_weighting(_horizon_weighting(cfg), cfg.gmve.horizon)
        except ValueError as err:
            raise ConfigError(
                f"gmve.horizon_weighting: {err} (e.g. gmve.horizon_weighting=mean, or "
                "gmve.horizon_weighting=[0.5,0.5] at gmve.horizon=1)"
            ) from None
        if weighting in SAMPLED_WEIGHTINGS and cfg.gmve.num_samples < 2:
            raise ConfigError(
                f"gmve.horizon_weighting={weighting} estimates variances from the γ-model's "
                f"rollouts: set gmve.num_samples >= 2 (got {cfg.gmve.num_samples})"
            )
        oracle_users = {
            "gmve.oracle_diagnostic": cfg.gmve.oracle_diagnostic,
            "gamma_model=simulator": cfg.gamma_model.type == "simulator",
        }
        for setting, used in oracle_users.items():
            if used and cfg.env.name not in DYNAMICS:
                raise ConfigError(
                    f"{setting} needs a batched simulator of the env; env "
                    f"{cfg.env.name!r} has none (available: {sorted(DYNAMICS)})"
                )


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def fingerprint(cfg: DictConfig) -> dict:
    return {
        k: OmegaConf.to_container(cfg[k], resolve=True)
        if isinstance(cfg[k], DictConfig)
        else cfg[k]
        for k in FINGERPRINT_KEYS
    }


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds legacy-RNG users (some envs)
    torch.manual_seed(seed)


# --------------------------------------------------------------------------- builders
def make_sac(env, cfg: DictConfig, device) -> tuple[SACLoss, ProbabilisticActor]:
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_spec = env.action_spec
    act_dim = act_spec.shape[-1]
    hidden = list(cfg.network.hidden_sizes)
    actor_net = torch.nn.Sequential(
        MLP(
            in_features=obs_dim,
            out_features=2 * act_dim,
            num_cells=hidden,
            activation_class=torch.nn.ReLU,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=act_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low, "high": act_spec.space.high},
        return_log_prob=False,
    ).to(device)
    qvalue = ValueOperator(
        MLP(
            in_features=obs_dim + act_dim,
            out_features=1,
            num_cells=hidden,
            activation_class=torch.nn.ReLU,
        ),
        in_keys=["observation", "action"],
    ).to(device)
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        action_spec=act_spec,
        alpha_init=cfg.optim.alpha_init,
        loss_function=cfg.optim.loss_function,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.optim.gamma)
    return loss.to(device), actor


def make_gamma_model(cfg: DictConfig, obs_dim: int, act_dim: int):
    g = cfg.gamma_model
    common = dict(delta=g.delta, validate_args=False)
    if g.type == "flow":
        return FlowGammaModel(
            obs_dim,
            act_dim,
            num_layers=g.num_layers,
            num_bins=g.num_bins,
            hidden_sizes=tuple(g.hidden_sizes),
            **common,
        )
    if g.type == "flow_matching":
        return FlowMatchingGammaModel(
            obs_dim,
            act_dim,
            hidden_sizes=tuple(g.hidden_sizes),
            num_steps=g.num_steps,
            method=g.method,
            **common,
        )
    if g.type == "gan":
        return GANGammaModel(
            obs_dim, act_dim, noise_dim=g.noise_dim, hidden_sizes=tuple(g.hidden_sizes), **common
        )
    return GaussianGammaModel(obs_dim, act_dim, hidden_sizes=tuple(g.hidden_sizes), **common)


def expansion_model(cfg: DictConfig, env, model):
    """The γ-model the value expansion samples from: ``model`` itself, or (with
    ``gmve.clamp_to_observation_spec``) a :class:`ClampedGammaModel` view of it that projects
    samples into the env's observation box and its (cos, sin) pairs onto the unit circle.
    Training always sees the unclamped model (a clamp has no density)."""
    if not cfg.gmve.clamp_to_observation_spec:
        return model
    space = env.observation_spec["observation"].space
    return ClampedGammaModel(
        model,
        low=torch.as_tensor(space.low, dtype=torch.float32),
        high=torch.as_tensor(space.high, dtype=torch.float32),
        angle_pairs=ENVIRONMENTS[cfg.env.name].angle_pairs,
    ).to(next(model.parameters()).device)


@dataclass
class Parts:
    """Everything the update step touches (and the checkpoint holds)."""

    sac_loss: SACLoss
    actor: ProbabilisticActor
    sac_optimizer: torch.optim.Optimizer
    sac_target_updater: ForeachSoftUpdate
    gamma_loss: GammaModelLoss | None = None
    gamma_trainer: GammaModelTrainer | None = None
    reward_loss: RewardModelLoss | None = None
    reward_optimizer: torch.optim.Optimizer | None = None
    gmve_horizon: int = 0  # the configured H; TD(0) targets (td0_weight = 1) during warm-up
    # gmve.oracle_diagnostic: the same estimator on an exact (simulated) γ-model
    oracle_estimator: GammaMVEEstimator | None = None
    counters: dict = field(
        default_factory=lambda: {"sac_updates": 0, "gamma_updates": 0, "reward_updates": 0}
    )


def build_parts(cfg: DictConfig, env, device) -> Parts:
    sac_loss, actor = make_sac(env, cfg, device)
    optimizer = make_adam(sac_loss.parameters(), lr=cfg.optim.lr)
    parts = Parts(sac_loss, actor, optimizer, ForeachSoftUpdate(sac_loss, tau=cfg.optim.tau))
    if cfg.value_target == "td0":
        return parts
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    g = cfg.gamma_model
    if g.type == "simulator":  # the oracle: exact samples under the live actor, no training
        oracle = SimulatorGammaModel(cfg.env.name, actor, cfg.gmve.model_gamma)
        _attach_estimator(cfg, parts, oracle, reward_module_for(cfg.env.name))
        return parts
    model = make_gamma_model(cfg, obs_dim, act_dim).to(device)
    parts.gamma_loss = GammaModelLoss(
        model,
        actor_network=actor,
        gamma=cfg.gmve.model_gamma,
        objective=g.objective,
        sigma=g.sigma,
        num_samples=g.num_samples,
    ).to(device)
    schedule = DiscountSchedule(
        parts.gamma_loss,
        start=g.burn_in_gamma,
        end=cfg.gmve.model_gamma,
        burn_in_steps=g.burn_in_steps,
        ramp_steps=g.ramp_steps,
    )
    betas = (0.5, 0.9) if g.type == "gan" else (0.9, 0.999)
    parts.gamma_trainer = GammaModelTrainer(
        parts.gamma_loss, lr=g.lr, betas=betas, tau=g.tau, schedule=schedule
    )
    if cfg.gmve.reward == "learned":
        reward = RewardModel(obs_dim, act_dim, hidden_sizes=tuple(cfg.network.hidden_sizes))
        reward = reward.to(device)
        parts.reward_loss = RewardModelLoss(reward)
        parts.reward_optimizer = make_adam(parts.reward_loss.parameters(), lr=cfg.gmve.reward_lr)
    else:
        reward = reward_module_for(cfg.env.name)
    _attach_estimator(cfg, parts, expansion_model(cfg, env, model), reward)
    if cfg.gmve.oracle_diagnostic:
        parts.oracle_estimator = _make_estimator(
            cfg, parts, SimulatorGammaModel(cfg.env.name, actor, cfg.gmve.model_gamma), reward
        )
    return parts


def _attach_estimator(cfg: DictConfig, parts: Parts, gamma_model, reward) -> None:
    parts.sac_loss.make_value_estimator(_make_estimator(cfg, parts, gamma_model, reward))
    parts.gmve_horizon = cfg.gmve.horizon


def _horizon_weighting(cfg: DictConfig):
    """``gmve.horizon_weighting`` as the estimator takes it (a list from the command line's
    ``[w0,w1]`` becomes a plain list of numbers)."""
    weighting = cfg.gmve.horizon_weighting
    return list(weighting) if OmegaConf.is_list(weighting) else weighting


def _make_estimator(cfg: DictConfig, parts: Parts, gamma_model, reward) -> GammaMVEEstimator:
    return GammaMVEEstimator.from_sac_loss(
        parts.sac_loss,
        gamma_model=gamma_model,
        reward_network=reward,
        model_gamma=cfg.gmve.model_gamma,
        horizon=cfg.gmve.horizon,
        num_samples=cfg.gmve.num_samples,
        reward_convention=cfg.gmve.reward_convention,
        gamma=cfg.optim.gamma,
        horizon_weighting=_horizon_weighting(cfg),
    )


def compile_parts(parts: Parts, backend: str = "inductor", sac_loss: bool = False) -> None:
    """``compile=true``: ``torch.compile`` what pays off, in place (see docs/results/speed.md).

    * the γ-model's pure-tensor kernels (:meth:`GammaModelModule.compile_kernels`: the flow's
      coupling stack, the flow-matching field, ...), one graph each, no graph break: they are
      elementwise-heavy (spline arithmetic), where fusion pays most;
    * the γ-MVE estimator's ``candidate_samples`` (rollout, rewards, bootstrap values, the
      Theorem 2 candidates): dynamo splits it into a few graphs around TensorDict plumbing
      (it reads γ̃ with ``float()``, a break), all reused from the first γ-MVE update on;
    * with ``sac_loss=True`` (``compile_sac_loss=true``) also the SAC loss's forward, as
      TorchRL's recipes compile it. Off by default: on this project's CPU machine it made the
      SAC forward *slower* (per frame, side by side: 11.2 against 9.0 ms in the SAC recipe,
      11.2 against 10.0 ms in the γ-MVE one; an exploratory run of recipe_speed.py), and no GPU
      was available to measure it where TorchRL reports gains. The γ-MVE estimator stays out
      of that graph (``GammaMVEEstimator.value_estimate`` is ``torch.compiler.disable``-d,
      non-recursively: the γ-model kernels it calls still run compiled), so the TD(0) warm-up
      and the switch to γ-MVE targets do not recompile the loss (the horizon combiner runs
      eagerly: a few elementwise operations).

    Random draws inside compiled code use the eager generators
    (``torch._inductor.config.fallback_random``), so a seeded compiled run samples the same
    numbers as an eager one and its losses agree to float rounding (tested).
    """
    import torch._inductor.config as inductor_config

    inductor_config.fallback_random = True
    if parts.gamma_loss is not None:
        parts.gamma_loss.gamma_model.compile_kernels(backend=backend)
        est = parts.sac_loss.value_estimator
        est.candidate_samples = torch.compile(est.candidate_samples, backend=backend)
    if sac_loss:
        parts.sac_loss.forward = torch.compile(parts.sac_loss.forward, backend=backend)


# ------------------------------------------------------------------------ update step
def update(
    parts: Parts, replay_buffer: ReplayBuffer, cfg: DictConfig, *, with_metrics: bool = True
) -> dict[str, float]:
    """One gradient step of Algorithm 3: γ-model (and reward model), then SAC, then targets.

    Returns the metrics of this step (losses, α, γ-model diagnostics) as floats, or ``{}``
    with ``with_metrics=False``: reading them costs a host sync per metric, so the train loop
    asks only for the step it logs (the last of each round), as TorchRL's recipes do.
    """
    metrics: dict[str, float] = {}
    est = parts.sac_loss.value_estimator
    if parts.gamma_trainer is not None:
        batch = replay_buffer.sample(cfg.gamma_model.batch_size)
        out = parts.gamma_trainer.step(batch)  # on-policy: a' from the current actor
        if with_metrics:
            metrics.update({f"gamma_model/{k}": float(v) for k, v in out.items()})
        parts.counters["gamma_updates"] += 1
    if parts.gmve_horizon > 0:  # γ-MVE targets once the γ-model had its warm-up
        # (counted in γ-model updates, this one included; an oracle counts SAC updates)
        done = parts.counters["gamma_updates" if parts.gamma_trainer else "sac_updates"]
        since = done + (parts.gamma_trainer is None) - cfg.gmve.warmup_updates  # 1: first
        ramp = cfg.gmve.switch_on_updates  # ramp TD(0) out, not a step
        est.td0_weight = 1.0 if since <= 0 else max(0.0, 1.0 - since / ramp) if ramp else 0.0
    batch = replay_buffer.sample(cfg.replay_buffer.batch_size)
    if parts.reward_loss is not None:
        out = parts.reward_loss(batch)
        parts.reward_optimizer.zero_grad(set_to_none=True)
        out["loss_reward"].backward()
        parts.reward_optimizer.step()
        if with_metrics:
            metrics.update({f"reward_model/{k}": float(v.detach()) for k, v in out.items()})
        parts.counters["reward_updates"] += 1
    gmve = isinstance(est, GammaMVEEstimator) and est.horizon > 0 and est.td0_weight < 1
    if with_metrics and parts.oracle_estimator is not None and gmve:
        metrics.update(oracle_diagnostic(parts, batch, cfg.gmve.oracle_diagnostic_samples))
    with est.recording() if gmve else nullcontext([]) as targets:  # what the loss trained on
        out = parts.sac_loss(batch)
    total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
    parts.sac_optimizer.zero_grad(set_to_none=True)
    total.backward()
    parts.sac_optimizer.step()
    parts.sac_target_updater.step()
    parts.counters["sac_updates"] += 1
    if with_metrics:
        for key in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"):
            metrics[f"sac/{key}"] = float(out[key].detach())
        if targets and est.horizon_weighting != "last":  # the mean weight per candidate
            weights = targets[-1].expansion.weights.flatten(1).mean(1)
            metrics.update({f"gmve/weight_h{h}": float(w) for h, w in enumerate(weights)})
    return metrics


@torch.no_grad()
def oracle_diagnostic(parts: Parts, batch, num_samples: int = 32) -> dict[str, float]:
    """The learned γ-MVE target against the oracle's (exact γ-model), on the same batch.

    ``y = r + γ̃ (1 - d) V̂(s')`` from the learned γ-model and from
    :class:`~torchrl_gamma.validation.SimulatorGammaModel` (same H, reward and critics), both
    with ``num_samples`` rollouts per target so that their difference is mostly the model's
    error, not sampling noise; ``target_noise_rmse`` is the rmse between two independent
    learned estimates (the noise floor of ``target_rmse``), ``target_noise_rmse_m`` the same
    at the run's own M (the noise SAC's critics actually see). Runs under a forked RNG: the
    run's own random stream, and so its training, is the same with the diagnostic on or off;
    the estimators are only called (``GammaMVEEstimator.target``), never changed.
    """
    est, oracle = parts.sac_loss.value_estimator, parts.oracle_estimator

    def target(e, samples=None, h=est.horizon):  # the γ-MVE target itself, also in a ramp
        out = e.target(batch.clone(False), horizon=h, num_samples=samples, td0_weight=0.0)
        return out.value_target.squeeze(-1)

    with torch.random.fork_rng(devices=[]):
        learned, again = target(est, num_samples), target(est, num_samples)
        exact = target(oracle, num_samples)
        at_m = target(est) - target(est)
        td0 = target(est, h=0)
    err = learned - exact
    return {
        "gmve_diag/target_bias": float(err.mean()),
        "gmve_diag/target_rmse": float(err.pow(2).mean().sqrt()),
        "gmve_diag/target_noise_rmse": float((learned - again).pow(2).mean().sqrt()),
        "gmve_diag/target_noise_rmse_m": float(at_m.pow(2).mean().sqrt()),
        "gmve_diag/target_std_oracle": float(exact.std()),
        "gmve_diag/td0_bias_vs_oracle": float((td0 - exact).mean()),
        "gmve_diag/td0_rmse_vs_oracle": float((td0 - exact).pow(2).mean().sqrt()),
    }


# ------------------------------------------------------------------------ checkpoints
def save_checkpoint(path: Path, state: dict) -> None:
    """Atomic: write a temporary file, then rename over the old checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, cfg: DictConfig) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means the file is unusable
        raise CheckpointError(
            f"checkpoint {path} is corrupt or unreadable ({type(err).__name__}: {err}); delete it "
            "to start afresh, or set run_dir to another folder"
        ) from err
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} is not a torchrl-gamma recipe checkpoint "
            f"(version {CHECKPOINT_VERSION})"
        )
    saved, now = state["fingerprint"], fingerprint(cfg)
    if saved != now:
        diff = sorted(k for k in now if saved.get(k) != now[k])
        raise CheckpointError(
            f"checkpoint {path} was written with a different configuration in {diff}: "
            f"saved {[saved.get(k) for k in diff]}, now {[now[k] for k in diff]}; resume with the "
            "original settings or use another run_dir"
        )
    return state


def checkpoint_state(cfg, parts: Parts, replay_buffer, frames: int, history: list, logger_state):
    state = {
        "version": CHECKPOINT_VERSION,
        "fingerprint": fingerprint(cfg),
        "frames": frames,
        "counters": dict(parts.counters),
        "sac_loss": parts.sac_loss.state_dict(),
        "sac_optimizer": parts.sac_optimizer.state_dict(),
        "replay_buffer": replay_buffer.state_dict(),
        "history": history,
        "logger": logger_state,
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),  # noqa: NPY002
            "python": random.getstate(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
        },
    }
    if parts.gamma_loss is not None:
        state["gamma_loss"] = parts.gamma_loss.state_dict()
        state["gamma_trainer"] = parts.gamma_trainer.state_dict()
    if parts.reward_loss is not None:
        state["reward_loss"] = parts.reward_loss.state_dict()
        state["reward_optimizer"] = parts.reward_optimizer.state_dict()
    return state


def restore(parts: Parts, replay_buffer, state: dict) -> None:
    parts.sac_loss.load_state_dict(state["sac_loss"])
    parts.sac_optimizer.load_state_dict(state["sac_optimizer"])
    replay_buffer.load_state_dict(state["replay_buffer"])
    parts.counters.update(state["counters"])
    if parts.gamma_loss is not None:
        parts.gamma_loss.load_state_dict(state["gamma_loss"])
        parts.gamma_trainer.load_state_dict(state["gamma_trainer"])
    if parts.reward_loss is not None:
        parts.reward_loss.load_state_dict(state["reward_loss"])
        parts.reward_optimizer.load_state_dict(state["reward_optimizer"])
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])  # noqa: NPY002
    random.setstate(rng["python"])
    if rng["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(rng["cuda"])


# --------------------------------------------------------------------------- helpers
def make_collector(cfg, make_env_fn, actor, total_frames, init_random_frames, device):
    c = cfg.collector
    kwargs = dict(
        frames_per_batch=c.frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        device=device,
    )
    workers = [WorkerEnv(cfg.env.name, cfg.seed, i) for i in range(c.num_workers)]
    if c.backend == "ray":
        import_ray()
        from torchrl.collectors.distributed import RayCollector

        # frames_per_batch is split evenly over the remote collectors; the policy's weights
        # reach them through update_policy_weights_() (train() calls it after every round)
        collector = RayCollector(
            workers,
            actor,
            sync=True,
            collector_kwargs={"auto_register_policy_transforms": True},
            remote_configs={"num_cpus": 1, "memory": None},
            ray_init_config=ray_init_kwargs(c.ray_address, c.num_workers),
            **kwargs,
        )
        collector.update_policy_weights_()
        return collector
    if c.num_workers > 1:
        return MultiSyncCollector(
            workers, actor, weight_sync_schemes=weight_sync_schemes(), **kwargs
        )
    return Collector(make_env_fn(), actor, auto_register_policy_transforms=True, **kwargs)


def weight_sync_schemes() -> dict:
    """How the multi-process collector's workers get the policy's weights: atomically.

    Each worker keeps a private copy of the policy and takes new weights only when the loop
    calls ``collector.update_policy_weights_()`` (after every round of updates), between two of
    its policy calls, so that a collected batch is acted by one version of the policy. TorchRL's
    default until 0.16 (``atomic=False``) binds the workers to the trainer's own parameters, so
    that an optimiser step lands while a worker acts; 0.16 makes ``atomic=True`` the default.
    """
    return {"policy": SharedMemWeightSyncScheme(atomic=True)}


@torch.no_grad()
def evaluate(env, actor, episodes: int) -> tuple[float, float]:
    """Mean return of deterministic episodes (mode of the policy), and the fraction of them
    that ended by termination rather than the time limit (MountainCar: reaching the goal)."""
    returns, terminated = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            td = env.rollout(10_000, actor, break_when_any_done=True)
            returns.append(float(td["next", "reward"].sum()))
            terminated.append(bool(td["next", "terminated"][-1].all()))
    return float(np.mean(returns)), float(np.mean(terminated))


def make_logger(cfg, run_dir: Path, state=None):
    """TorchRL logger: wandb (offline by default: nothing leaves the machine), csv, tensorboard.

    On resume, csv/tensorboard loggers continue from their saved state; an offline wandb run
    cannot be resumed (that needs the server), so a new offline run starts, its steps still
    counted in environment frames.
    """
    backend = cfg.logger.backend
    kwargs = {}
    name = f"{cfg.name}-{cfg.env.name}-seed{cfg.seed}"
    if backend == "wandb":
        os.environ.setdefault("WANDB_SILENT", "true")
        kwargs["wandb_kwargs"] = {
            "mode": cfg.logger.mode,
            "project": cfg.logger.project,
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
        if state is not None and cfg.logger.mode == "offline":
            state, name = None, name + "-resumed"
    elif backend not in ("csv", "tensorboard"):
        raise ConfigError(f"logger.backend must be wandb, csv or tensorboard, got {backend!r}")
    return get_logger(
        backend, logger_name=str(run_dir / "logs"), experiment_name=name, state_dict=state, **kwargs
    )


def plot_history(history: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    train = [
        (h["frames"], h["train/episode_return"]) for h in history if "train/episode_return" in h
    ]
    evals = [(h["frames"], h["eval/return"]) for h in history if "eval/return" in h]
    if train:
        ax.plot(*zip(*train, strict=True), ".", alpha=0.4, label="train episodes")
    if evals:
        ax.plot(*zip(*evals, strict=True), "o-", label="deterministic evaluation")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------- training
def train(cfg: DictConfig, *, stop_after_frames: int | None = None, lock: bool = True) -> dict:
    """Run the recipe described by ``cfg``; returns a summary (paths, counters, returns).

    The run holds ``run_dir``'s lock (:class:`run_lock.RunDirLock`) from start to end: a second
    writer to the same directory is refused with :class:`run_lock.RunLockedError`
    (``lock=False``: the caller holds it, e.g. a sweep task that writes there after the run).
    ``stop_after_frames`` ends the run right after the first checkpoint at or past that many
    frames, without the final checkpoint — it simulates a killed run (tests use it).
    """
    validate_config(cfg)
    if not lock:
        return _train(cfg, stop_after_frames)
    with RunDirLock(cfg.run_dir):
        return _train(cfg, stop_after_frames)


def _train(cfg: DictConfig, stop_after_frames: int | None) -> dict:
    device = resolve_device(cfg.device)
    run_dir = Path(cfg.run_dir)
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    state = None
    if cfg.resume:
        if not ckpt_path.exists():
            raise CheckpointError(f"resume=true but there is no checkpoint at {ckpt_path}")
        state = load_checkpoint(ckpt_path, cfg)
    elif ckpt_path.exists():
        raise CheckpointError(
            f"{ckpt_path} exists: pass resume=true to continue that run, or choose another "
            "run_dir (refusing to overwrite it silently)"
        )
    seed_everything(cfg.seed)

    def make_env_fn():
        return make_env(cfg.env.name, seed=cfg.seed, device="cpu")

    env, eval_env = make_env_fn(), make_env(cfg.env.name, seed=cfg.seed + 10_000)
    parts = build_parts(cfg, env, device)
    replay_buffer = ReplayBuffer(
        storage=LazyTensorStorage(cfg.replay_buffer.size, device=device),
        batch_size=cfg.replay_buffer.batch_size,
    )
    history: list[dict] = []
    frames = 0
    if state is not None:
        restore(parts, replay_buffer, state)
        frames, history = state["frames"], state["history"]
    resumed_from = frames
    if cfg.compile:
        compile_parts(parts, backend=cfg.compile_backend, sac_loss=cfg.compile_sac_loss)
    logger = make_logger(cfg, run_dir, state["logger"] if state is not None else None)
    total = cfg.collector.total_frames
    collector = make_collector(
        cfg,
        make_env_fn,
        parts.actor,
        total - frames,
        max(0, cfg.collector.init_random_frames - frames),
        device,
    )
    updates_per_frame = cfg.optim.utd_ratio
    normalization_fitted = state is not None
    next_eval = (frames // cfg.logger.eval_every + 1) * cfg.logger.eval_every
    next_ckpt = (frames // cfg.checkpoint.every + 1) * cfg.checkpoint.every
    start, last_metrics, owed = time.perf_counter(), {}, 0.0
    stopped = False
    bar = tqdm(
        total=total,
        initial=frames,
        desc=f"{cfg.name} {cfg.env.name}",
        unit="frame",
        dynamic_ncols=True,
        disable=os.environ.get("TQDM_DISABLE") == "1",
    )
    for data in collector:
        data = data.reshape(-1)
        replay_buffer.extend(data)
        n = data.numel()
        frames += n
        bar.update(n)
        record = {"frames": frames}
        done = data["next", "done"].squeeze(-1)
        if done.any():
            record["train/episode_return"] = float(data["next", "episode_reward"][done].mean())
        if frames >= cfg.collector.init_random_frames:
            if parts.gamma_loss is not None and not normalization_fitted:
                parts.gamma_loss.gamma_model.fit_normalization(
                    replay_buffer[: len(replay_buffer)]["observation"]
                )
                # the target copy starts from the same normalisation (in place: SoftUpdate
                # holds these tensors)
                parts.gamma_loss.target_gamma_model_params.data.update_(
                    parts.gamma_loss.gamma_model_params.data
                )
                normalization_fitted = True
            # one update per frame collected after the random phase (times the UTD ratio)
            owed += (frames - max(frames - n, cfg.collector.init_random_frames)) * updates_per_frame
            steps = int(math.floor(owed))
            owed -= steps
            for i in range(steps):  # metrics of the last step only: the one logged
                metrics = update(parts, replay_buffer, cfg, with_metrics=i == steps - 1)
            if steps:
                last_metrics = metrics
            collector.update_policy_weights_()
            record.update(last_metrics)
        if frames >= next_eval:
            record["eval/return"], record["eval/terminated"] = evaluate(
                eval_env, parts.actor, cfg.logger.eval_episodes
            )
            next_eval += cfg.logger.eval_every
        record["time/fps"] = frames / max(time.perf_counter() - start, 1e-9)
        record.update({f"counters/{k}": v for k, v in parts.counters.items()})
        history.append(record)
        for key, value in record.items():
            if key != "frames":
                logger.log_scalar(key, value, step=frames)
        bar.set_postfix(
            {
                k.split("/")[-1]: f"{v:.3g}"
                for k, v in record.items()
                if k
                in (
                    "train/episode_return",
                    "eval/return",
                    "sac/loss_qvalue",
                    "gamma_model/loss_gamma_model",
                )
            }
        )
        if frames >= next_ckpt or frames >= total:
            save_checkpoint(
                ckpt_path,
                checkpoint_state(cfg, parts, replay_buffer, frames, history, logger.state_dict()),
            )
            next_ckpt += cfg.checkpoint.every
            if stop_after_frames is not None and frames >= stop_after_frames:
                stopped = True
                break
    bar.close()
    collector.shutdown()
    plot_path = run_dir / "returns.png"
    plot_history(history, plot_path, f"{cfg.name} on {cfg.env.name} (seed {cfg.seed})")
    evals = [h["eval/return"] for h in history if "eval/return" in h]
    summary = {
        "run_dir": str(run_dir),
        "checkpoint": str(ckpt_path),
        "plot": str(plot_path),
        "logs": str(run_dir / "logs"),
        "frames": frames,
        "resumed_from_frames": resumed_from,
        "counters": dict(parts.counters),
        "final_eval_return": evals[-1] if evals else None,
        "stopped_early": stopped,
        "wall_time_s": time.perf_counter() - start,
        "replay_buffer_size": len(replay_buffer),
    }
    if hasattr(logger, "experiment") and cfg.logger.backend == "wandb":
        logger.experiment.finish()
    return summary


def report(summary: dict) -> None:
    print(
        f"\nDone: {summary['frames']} frames in {summary['wall_time_s']:.0f} s, "
        f"final deterministic return {summary['final_eval_return']}\n"
        f"  updates:    {summary['counters']}\n"
        f"  logs:       {summary['logs']}\n"
        f"  plot:       {summary['plot']}\n"
        f"  checkpoint: {summary['checkpoint']}"
    )
