"""Sampling a TorchRL actor without host syncs: one reused ``TanhNormal`` per shape."""

from __future__ import annotations

from contextlib import contextmanager

import torch
from tensordict.nn import ProbabilisticTensorDictModule, ProbabilisticTensorDictSequential
from torchrl.modules import TanhNormal

__all__ = ["reused_distribution"]

_MAX_SHAPES = 8  # distinct (device, dtype, shape) entries kept per actor


def _tanh_normal_module(actor) -> ProbabilisticTensorDictModule | None:
    """The probabilistic module that builds ``actor``'s distribution, when it is a TorchRL
    ``TanhNormal`` on ``(loc, scale)`` (without ``tanh_loc``), else ``None``."""
    module = actor
    if isinstance(actor, ProbabilisticTensorDictSequential):
        module = actor.module[-1]
    if not isinstance(module, ProbabilisticTensorDictModule):
        return None
    cls = module.distribution_class
    if not (isinstance(cls, type) and issubclass(cls, TanhNormal)):
        return None
    kwargs = module.distribution_kwargs or {}
    names = [k[-1] if isinstance(k, tuple) else k for k in module.dist_keys]
    if kwargs.get("tanh_loc", False) or sorted(names) != ["loc", "scale"]:
        return None
    return module


@contextmanager
def reused_distribution(actor, cache: dict):
    r"""Within the block, ``actor`` builds its ``TanhNormal`` once per (device, dtype, shape)
    and re-parameterises it (``TanhNormal.update(loc, scale)``) on later calls.

    TorchRL's ``TanhNormal`` constructor reads its bounds on the host (``(high > low).all()``,
    ``(high != 1).any()``): two device syncs per actor call. The distribution is a function of
    ``(loc, scale)`` given its fixed bounds, so reusing it draws the same samples with the same
    log-probabilities, with no sync after the first call for each shape. Actors of any other
    distribution (or under ``torch.compile``, where TorchRL skips those reads) run unchanged.

    Args:
        actor: a TorchRL actor (``ProbabilisticActor`` or its probabilistic module).
        cache: a dict owned by the caller, kept across calls (the reused distributions).

    Example:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.modules import ProbabilisticActor
        >>> net = TensorDictModule(torch.nn.Sequential(torch.nn.Linear(3, 2),
        ...     NormalParamExtractor()), ["observation"], ["loc", "scale"])
        >>> actor = ProbabilisticActor(net, ["loc", "scale"], distribution_class=TanhNormal)
        >>> cache, td = {}, TensorDict(observation=torch.randn(4, 3), batch_size=[4])
        >>> with reused_distribution(actor, cache):
        ...     first = actor.get_dist(td.copy())
        ...     second = actor.get_dist(td.copy())
        >>> first is second, len(cache)
        (True, 1)
    """
    module = _tanh_normal_module(actor)
    if module is None or torch.compiler.is_compiling() or "get_dist" in module.__dict__:
        yield  # not a TanhNormal actor, compiled, or already inside such a block
        return
    original = module.get_dist
    names = [k[-1] if isinstance(k, tuple) else k for k in module.dist_keys]
    loc_key, scale_key = (module.in_keys[names.index(n)] for n in ("loc", "scale"))
    entries = cache.setdefault(id(module), {})

    def get_dist(tensordict):
        loc, scale = tensordict.get(loc_key), tensordict.get(scale_key)
        key = (loc.device, loc.dtype, loc.shape, getattr(scale, "shape", None))
        dist = entries.get(key)
        if dist is None:
            dist = original(tensordict)
            if len(entries) >= _MAX_SHAPES:
                entries.pop(next(iter(entries)))
            entries[key] = dist
        else:
            dist.update(loc, scale)
        return dist

    module.__dict__["get_dist"] = get_dist
    try:
        yield
    finally:
        del module.__dict__["get_dist"]
