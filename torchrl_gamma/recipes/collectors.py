"""The recipes' collectors: one in-process worker, several env processes, or Ray actors."""

from __future__ import annotations

import numpy as np
import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_gamma.envs import WorkerEnv, make_env
from torchrl_gamma.recipes.ray_runtime import import_ray, ray_init_kwargs

__all__ = ["evaluate", "make_collector", "weight_sync_schemes"]


def make_collector(
    env_name: str,
    seed: int,
    actor,
    *,
    frames_per_batch: int,
    total_frames: int,
    init_random_frames: int,
    device: torch.device,
    num_workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
):
    """TorchRL's collector for the recipe: ``Collector`` (one worker, in this process),
    ``MultiSyncCollector`` (``num_workers`` env processes, each with its own env and torch
    seeds, :class:`~torchrl_gamma.envs.WorkerEnv`) or ``RayCollector`` (``backend="ray"``:
    ``num_workers`` remote collectors, one CPU each, joining ``ray_address`` if given).

    In every case the workers act with the policy weights of the last
    ``collector.update_policy_weights_()`` call, which the loop makes after every round of
    updates (:func:`weight_sync_schemes`).
    """
    kwargs = dict(
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        device=device,
    )
    workers = [WorkerEnv(env_name, seed, i) for i in range(num_workers)]
    if backend == "ray":
        import_ray()
        from torchrl.collectors.distributed import RayCollector

        # frames_per_batch is split evenly over the remote collectors
        collector = RayCollector(
            workers,
            actor,
            sync=True,
            collector_kwargs={"auto_register_policy_transforms": True},
            remote_configs={"num_cpus": 1, "memory": None},
            ray_init_config=ray_init_kwargs(ray_address, num_workers),
            **kwargs,
        )
        collector.update_policy_weights_()
        return collector
    if num_workers > 1:
        return MultiSyncCollector(
            workers, actor, weight_sync_schemes=weight_sync_schemes(), **kwargs
        )
    env = make_env(env_name, seed=seed, device="cpu")
    return Collector(env, actor, auto_register_policy_transforms=True, **kwargs)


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
