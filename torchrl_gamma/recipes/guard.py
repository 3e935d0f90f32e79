"""Stop a training run at the first non-finite loss, parameter or optimiser state."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

__all__ = ["NonFiniteError", "NonFiniteGuard"]


class NonFiniteError(RuntimeError):
    """A loss, parameter or optimiser state of the run turned non-finite (NaN or ±inf)."""


class NonFiniteGuard:
    """Watches a run for NaN/inf: its losses at every update, its state at every check.

    :meth:`watch` records, per named loss, the first update at which it was non-finite. It
    works on the device, without a host sync, so it can run on every update: three small
    tensor ops per group of losses. :meth:`check` (once per round of updates, before anything
    is saved; or ``with guard:`` around the round) reads those records with one sync and scans
    every parameter and optimiser state tensor (Adam's moments too: with a huge learning rate
    they overflow while the losses still look finite). It raises :class:`NonFiniteError` naming the update, the quantity and
    ``hint`` (a likely cause and its fix), so that the loop stops before the bad state reaches
    a checkpoint.

    Args:
        modules: name → module whose parameters (and buffers) must stay finite.
        optimizers: name → optimiser whose state must stay finite.
        hint: appended to the error: the likely cause and the fix.

    Example:
        >>> net = torch.nn.Linear(2, 1)
        >>> guard = NonFiniteGuard({"net": net}, {}, hint="lower the learning rate")
        >>> guard.watch("loss", ["mse"], torch.tensor([1.0]), update=1)
        >>> guard.check()  # all finite: nothing happens
        >>> guard.watch("loss", ["mse"], torch.tensor([float("nan")]), update=2)
        >>> guard.check()
        Traceback (most recent call last):
        ...
        torchrl_gamma.recipes.guard.NonFiniteError: update 2: loss mse is nan; lower the learning rate
    """

    def __init__(
        self,
        modules: Mapping[str, torch.nn.Module],
        optimizers: Mapping[str, torch.optim.Optimizer],
        *,
        hint: str = "",
    ) -> None:
        self.modules = dict(modules)
        self.optimizers = dict(optimizers)
        self.hint = hint
        self._first_bad: dict[str, tuple[Sequence[str], torch.Tensor, torch.Tensor]] = {}
        self.last_update = 0

    def watch(self, group: str, names: Sequence[str], values: torch.Tensor, *, update: int):
        """Record the losses ``values`` ``[len(names)]`` of update number ``update`` (no sync)."""
        values = values.detach()
        if group not in self._first_bad:
            first = torch.full(values.shape, -1, dtype=torch.long, device=values.device)
            self._first_bad[group] = (tuple(names), first, values.clone())
        names, first, seen = self._first_bad[group]
        fresh = (first < 0) & ~torch.isfinite(values)
        first.masked_fill_(fresh, update)
        seen.copy_(torch.where(fresh, values, seen))
        self.last_update = update

    def watch_losses(self, group: str, out, *, update: int) -> None:
        """:meth:`watch` the ``loss_*`` entries of a loss's output ``out`` (a TensorDict or a
        mapping of scalars), e.g. ``guard.watch_losses("sac", sac_loss(batch), update=k)``."""
        names = [k for k in out.keys() if isinstance(k, str) and k.startswith("loss")]
        self.watch(group, names, torch.stack([out[k].detach() for k in names]), update=update)

    def __enter__(self) -> NonFiniteGuard:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        """``with guard:`` around a round of updates checks at its end, also when an update
        raised: NaN parameters can crash the next forward pass (e.g. a spline's bin search),
        and the non-finite value is then the error to report."""
        self.check()
        return False

    def check(self) -> None:
        """Raise :class:`NonFiniteError` if a watched loss or any state is non-finite."""
        hint = f"; {self.hint}" if self.hint else ""
        worst = None
        for group, (names, first, seen) in self._first_bad.items():
            for name, step, value in zip(names, first.tolist(), seen.tolist(), strict=True):
                if step >= 0 and (worst is None or step < worst[0]):
                    worst = (step, f"{group} {name}", value)
        if worst is not None:
            step, what, value = worst
            raise NonFiniteError(f"update {step}: {what} is {value}{hint}")
        where = self._bad_state()
        if where is not None:
            raise NonFiniteError(f"by update {self.last_update}: {where} is not finite{hint}")

    def _bad_state(self) -> str | None:
        """The first non-finite parameter, buffer or optimiser state, named; or ``None``."""
        named: list[tuple[str, torch.Tensor]] = []
        for name, module in self.modules.items():
            named += [(f"{name} parameter {k}", v) for k, v in module.named_parameters()]
            named += [
                (f"{name} buffer {k}", v)
                for k, v in module.named_buffers()
                if v.is_floating_point()
            ]
        for name, opt in self.optimizers.items():
            for i, state in enumerate(opt.state.values()):
                named += [
                    (f"{name} state {k} (tensor {i})", v)
                    for k, v in state.items()
                    if torch.is_tensor(v) and v.is_floating_point() and v.dim() > 0
                ]
        if not named:
            return None
        finite = torch.stack([torch.isfinite(v.detach()).all() for _, v in named]).tolist()
        bad = [(name, v) for (name, v), ok in zip(named, finite, strict=True) if not ok]
        if not bad:
            return None
        name, v = bad[0]
        count = int((~torch.isfinite(v)).sum())
        more = f" (and {len(bad) - 1} more tensors)" if len(bad) > 1 else ""
        return f"{name} ({count} of {v.numel()} entries){more}"
