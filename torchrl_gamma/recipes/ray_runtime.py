"""Starting or joining Ray quietly, and the error that names the extra when Ray is missing.

Shared by the recipe's ``collector.backend=ray`` and the benchmarks' sweep runner
(``benchmarks/common/runner.py``).
"""

from __future__ import annotations

import logging

__all__ = ["import_ray", "ray_init_kwargs"]


def import_ray():
    """``ray``, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(
            "Ray is not installed; collector.backend=ray and the benchmark sweeps run on it: "
            'pip install "torchrl-gamma[ray]" (or pip install -e ".[ray]" in a checkout)'
        ) from err
    return ray


def ray_init_kwargs(address: str | None, num_cpus: int | None, **extra) -> dict:
    """``ray.init`` arguments: join ``address`` (``"auto"``, ``"head-ip:6379"``), or start a
    local instance of ``num_cpus`` CPUs; Ray's own logs kept to errors, no dashboard, worker
    output not forwarded to this process (a task's failure still raises here, with its
    traceback)."""
    kwargs = dict(logging_level=logging.ERROR, log_to_driver=False, **extra)
    if address:
        return dict(kwargs, address=address)
    return dict(kwargs, num_cpus=num_cpus, include_dashboard=False)
