"""SAC + γ-MVE (Janner et al. 2020, Algorithm 3) on Gymnasium/MuJoCo with TorchRL.

    python recipes/sac_gmve.py                          # Pendulum, defaults
    python recipes/sac_gmve.py env=reacher gmve.reward=learned gmve.horizon=3 seed=2
    python recipes/sac_gmve.py +preset=mve              # MVE baseline (γ = 0, Gaussian model)
    python recipes/sac_gmve.py resume=true              # continue a stopped run
    python -m recipes.sac_gmve                          # the same, as a module (checkout's root)

Algorithm 3, as this file runs it: collect ``collector.frames_per_batch`` steps into the replay
buffer; then, for each gradient step (:func:`update`), train the γ-model by generative TD
(on-policy: a' from the current actor), the reward model if it is learned, SAC's critics on
γ-MVE targets, its actor and α, and move the target critics; evaluate, log, checkpoint.
The pieces (builders, checkpoints, collectors, logs) are in :mod:`torchrl_gamma.recipes`; the
configuration, every field documented, in ``recipes/config/sac_gmve.yaml``. ``recipes/sac.py``
runs this same loop with TD(0) targets (``value_target=td0``): the SAC baseline.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import nullcontext
from pathlib import Path

import hydra
from omegaconf import OmegaConf
from torchrl.data import ReplayBuffer
from tqdm import tqdm

from torchrl_gamma.envs import make_env
from torchrl_gamma.functional import td0_weight_schedule
from torchrl_gamma.recipes.builders import Parts, build_parts
from torchrl_gamma.recipes.checkpoint import (
    CHECKPOINT_VERSION,
    CheckpointError,
    load_checkpoint,
    restore_rng,
    rng_state,
    save_checkpoint,
)
from torchrl_gamma.recipes.cli import report, run_or_exit
from torchrl_gamma.recipes.collectors import evaluate, make_collector
from torchrl_gamma.recipes.compile import compile_parts
from torchrl_gamma.recipes.config import fingerprint as config_fingerprint
from torchrl_gamma.recipes.config import (
    resolve_device,
    seed_everything,
    validate_config,
)
from torchrl_gamma.recipes.logs import make_logger, plot_history
from torchrl_gamma.recipes.nstep import make_replay_buffer
from torchrl_gamma.recipes.oracle import oracle_diagnostic
from torchrl_gamma.recipes.run_lock import RunDirLock

__all__ = ["main", "train", "update"]


def update(parts: Parts, buffer: ReplayBuffer, cfg, *, with_metrics: bool = True) -> dict:
    """One gradient step of Algorithm 3: γ-model (and reward model), then SAC, then targets.

    Returns this step's metrics (losses, α, γ-model diagnostics) as floats, or ``{}`` with
    ``with_metrics=False``: each metric read is a host sync, so the loop asks only for the
    step it logs (the last of each round), as TorchRL's recipes do.
    """
    metrics, est, counters = {}, parts.estimator, parts.counters
    if parts.gamma_trainer is not None:  # generative TD, a' ~ π(s') from the current actor
        out = parts.gamma_trainer.step(buffer.sample(cfg.gamma_model.batch_size))
        counters["gamma_updates"] += 1
        parts.guard.watch_losses("gamma_model", out, update=counters["gamma_updates"])
        if with_metrics:
            metrics.update({f"gamma_model/{k}": float(v) for k, v in out.items()})
    if est is not None:  # TD(0) targets while the γ-model warms up, then γ-MVE targets
        trained = parts.gamma_trainer is not None  # (an oracle γ-model: count SAC updates)
        k = counters["gamma_updates"] if trained else counters["sac_updates"] + 1
        est.td0_weight = td0_weight_schedule(
            k, warmup_updates=cfg.gmve.warmup_updates, switch_on_updates=cfg.gmve.switch_on_updates
        )
    batch = buffer.sample(cfg.replay_buffer.batch_size)
    if parts.reward_loss is not None:
        out = parts.reward_loss(batch)
        parts.reward_optimizer.zero_grad(set_to_none=True)
        out["loss_reward"].backward()
        parts.reward_optimizer.step()
        counters["reward_updates"] += 1
        parts.guard.watch_losses("reward_model", out, update=counters["reward_updates"])
        if with_metrics:
            metrics.update({f"reward_model/{k}": float(v.detach()) for k, v in out.items()})
    expanding = est is not None and est.horizon > 0 and est.td0_weight < 1
    if with_metrics and expanding and parts.oracle_estimator is not None:
        n = cfg.gmve.oracle_diagnostic_samples
        metrics.update(oracle_diagnostic(est, parts.oracle_estimator, batch, num_samples=n))
    with est.recording() if expanding else nullcontext([]) as targets:  # what SAC trained on
        out = parts.sac_loss(batch)  # critics on the (γ-MVE) targets, actor, α
    total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
    parts.sac_optimizer.zero_grad(set_to_none=True)
    total.backward()
    parts.sac_optimizer.step()
    parts.sac_target_updater.step()
    counters["sac_updates"] += 1
    parts.guard.watch_losses("sac", out, update=counters["sac_updates"])
    if with_metrics:
        for key in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"):
            metrics[f"sac/{key}"] = float(out[key].detach())
        if targets and targets[-1].expansion is not None and est.horizon_weighting != "last":
            weights = targets[-1].expansion.weights.flatten(1).mean(1)  # mean per horizon
            metrics.update({f"gmve/weight_h{h}": float(w) for h, w in enumerate(weights)})
    return metrics


def train(cfg, *, stop_after_frames: int | None = None, lock: bool = True) -> dict:
    """Run the recipe described by ``cfg``; returns a summary (paths, counters, returns).

    The run holds ``run_dir``'s lock (:class:`~torchrl_gamma.recipes.run_lock.RunDirLock`):
    a second writer is refused (``lock=False``: the caller holds it). ``stop_after_frames``
    ends the run right after the first checkpoint at or past that many frames, without the
    final one: a killed run (tests use it).
    """
    validate_config(cfg)
    with RunDirLock(cfg.run_dir) if lock else nullcontext():
        return _train(cfg, stop_after_frames)


def _train(cfg, stop_after_frames: int | None) -> dict:
    # ---- set-up: resume point, seeds, env, networks, losses, buffer, collector, logger
    device, run_dir = resolve_device(cfg.device), Path(cfg.run_dir)
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    fingerprint = config_fingerprint(OmegaConf.to_container(cfg, resolve=True))
    if ckpt_path.exists() and not cfg.resume:
        raise CheckpointError(
            f"{ckpt_path} exists: pass resume=true to continue that run, or choose another "
            "run_dir (refusing to overwrite it silently)"
        )
    if cfg.resume and not ckpt_path.exists():
        raise CheckpointError(f"resume=true but there is no checkpoint at {ckpt_path}")
    state = load_checkpoint(ckpt_path, fingerprint=fingerprint) if cfg.resume else None
    seed_everything(cfg.seed)
    env = make_env(cfg.env.name, seed=cfg.seed)
    eval_env = make_env(cfg.env.name, seed=cfg.seed + 10_000)
    parts = build_parts(cfg, env, device)
    buffer = make_replay_buffer(
        cfg.replay_buffer.size, cfg.replay_buffer.batch_size, device=device,
        nstep=cfg.optim.nstep, gamma=cfg.optim.gamma,
    )  # fmt: skip
    frames, history = 0, []
    if state is not None:
        parts.load_state_dict(state)
        buffer.load_state_dict(state["replay_buffer"])
        restore_rng(state["rng"])
        frames, history = state["frames"], state["history"]
    resumed_from, total, c = frames, cfg.collector.total_frames, cfg.collector
    if cfg.compile:
        compile_parts(parts, backend=cfg.compile_backend, sac_loss=cfg.compile_sac_loss)
    name = f"{cfg.name}-{cfg.env.name}-seed{cfg.seed}"
    logger = make_logger(
        cfg.logger.backend, run_dir, name, wandb_mode=cfg.logger.mode,
        wandb_project=cfg.logger.project, config=OmegaConf.to_container(cfg, resolve=True),
        state=state["logger"] if state is not None else None,
    )  # fmt: skip
    collector = make_collector(
        cfg.env.name, cfg.seed, parts.actor, frames_per_batch=c.frames_per_batch,
        total_frames=total - frames, init_random_frames=max(0, c.init_random_frames - frames),
        device=device, num_workers=c.num_workers, backend=c.backend, ray_address=c.ray_address,
    )  # fmt: skip
    normalization_fitted = state is not None
    next_eval = (frames // cfg.logger.eval_every + 1) * cfg.logger.eval_every
    next_ckpt = (frames // cfg.checkpoint.every + 1) * cfg.checkpoint.every
    start, last_metrics, owed, stopped = time.perf_counter(), {}, 0.0, False
    bar = tqdm(total=total, initial=frames, desc=f"{cfg.name} {cfg.env.name}", unit="frame",
               dynamic_ncols=True, disable=os.environ.get("TQDM_DISABLE") == "1")  # fmt: skip

    # ---- the loop: collect, extend the buffer, update, evaluate, log, checkpoint
    for data in collector:
        data = data.reshape(-1)
        buffer.extend(data)
        n = data.numel()
        frames += n
        bar.update(n)
        record = {"frames": frames}
        done = data["next", "done"].squeeze(-1)
        if done.any():
            record["train/episode_return"] = float(data["next", "episode_reward"][done].mean())
        if frames >= c.init_random_frames:
            if parts.gamma_loss is not None and not normalization_fitted:
                parts.gamma_loss.fit_normalization(buffer[: len(buffer)]["observation"])
                normalization_fitted = True
            # one update per frame collected after the random phase (times the UTD ratio)
            owed += (frames - max(frames - n, c.init_random_frames)) * cfg.optim.utd_ratio
            steps = int(math.floor(owed))
            owed -= steps
            with parts.guard:  # a non-finite loss or state stops the run before it is saved
                for i in range(steps):  # the metrics of the last step only: the one logged
                    metrics = update(parts, buffer, cfg, with_metrics=i == steps - 1)
            last_metrics = metrics if steps else last_metrics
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
        shown = ("train/episode_return", "eval/return", "sac/loss_qvalue",
                 "gamma_model/loss_gamma_model")  # fmt: skip
        bar.set_postfix({k.split("/")[-1]: f"{v:.3g}" for k, v in record.items() if k in shown})
        if frames >= next_ckpt or frames >= total:
            save_checkpoint(ckpt_path, {
                "version": CHECKPOINT_VERSION, "fingerprint": fingerprint, "frames": frames,
                **parts.state_dict(), "replay_buffer": buffer.state_dict(),
                "history": history, "logger": logger.state_dict(), "rng": rng_state(),
            })  # fmt: skip
            next_ckpt += cfg.checkpoint.every
            if stop_after_frames is not None and frames >= stop_after_frames:
                stopped = True
                break
    bar.close()
    collector.shutdown()

    # ---- the summary: where everything is
    plot_path = run_dir / "returns.png"
    plot_history(history, plot_path, f"{cfg.name} on {cfg.env.name} (seed {cfg.seed})")
    if cfg.logger.backend == "wandb":
        logger.experiment.finish()
    evals = [h["eval/return"] for h in history if "eval/return" in h]
    return {
        "run_dir": str(run_dir), "checkpoint": str(ckpt_path), "plot": str(plot_path),
        "logs": str(run_dir / "logs"), "frames": frames, "resumed_from_frames": resumed_from,
        "counters": dict(parts.counters), "final_eval_return": evals[-1] if evals else None,
        "stopped_early": stopped, "wall_time_s": time.perf_counter() - start,
        "replay_buffer_size": len(buffer),
    }  # fmt: skip


@hydra.main(config_path="config", config_name="sac_gmve", version_base="1.3")
def main(cfg) -> None:
    report(run_or_exit(train, cfg))


if __name__ == "__main__":
    main()
