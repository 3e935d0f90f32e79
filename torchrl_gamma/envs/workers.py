"""Env factories for the worker processes of multi-process and Ray collectors."""

from __future__ import annotations

import torch

from torchrl_gamma.envs.registry import make_env

__all__ = ["WORKER_SEED_STRIDE", "WorkerEnv"]

WORKER_SEED_STRIDE = 1_000_003  # env worker i of a run with seed k is seeded k + i * stride


class WorkerEnv:
    """Picklable env factory for collector worker ``index``, with its own seeds.

    Calling it (in the worker's process) seeds torch's global RNG — which draws the actions of
    a collector's random phase and of a stochastic policy — and builds :func:`make_env` with
    seed ``seed + index * WORKER_SEED_STRIDE``. Without it every worker process would start
    from the same torch RNG state and env seed, and collect the same trajectories N times.
    Worker 0 uses ``seed`` itself.

    Example:
        >>> env = WorkerEnv("pendulum", seed=3, index=1)()
        >>> env.batch_size
        torch.Size([])
    """

    def __init__(self, env_name: str, seed: int, index: int) -> None:
        self.env_name = env_name
        self.seed = int(seed) + int(index) * WORKER_SEED_STRIDE

    def __call__(self):
        torch.manual_seed(self.seed)
        return make_env(self.env_name, seed=self.seed, device="cpu")
