"""Training γ-models to convergence in the prediction benchmark: the stopping rule, the
target-rate schedule, and the loop that records a learning curve on held-out starts.

Generative TD converges like fitted value iteration — each ~1/τ updates apply the Bellman
operator about once — so a fixed update count is either wasteful (γ = 0.5) or far too short
(γ = 0.99). :func:`train_to_convergence` evaluates the model every ``eval_every`` updates on
*validation* starts (their own cached Monte-Carlo ground truth, disjoint from the starts the
benchmark reports), stops on a :class:`Plateau` of the monitored metric, and restores the
best validation model.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Plateau", "polyak_rate", "train_to_convergence"]


@dataclass
class Plateau:
    r"""Stop when a metric to minimise has not improved for ``patience`` evaluations.

    An evaluation improves when :math:`m_t < m^\star (1 - \delta)` (``min_rel`` = δ; for a
    metric that can be ≤ 0 the relative margin is taken of :math:`|m^\star|`), where
    :math:`m^\star` is the best value so far; a non-finite value never improves. :meth:`update`
    returns True on the ``patience``-th evaluation in a row without improvement. The rule is
    applied only from evaluation ``start`` on (e.g. after a discount curriculum has reached
    the final γ): earlier values neither improve nor count.

    Example:
        >>> rule = Plateau(patience=2, min_rel=0.1)
        >>> [rule.update(m) for m in [4.0, 2.0, 1.95, 1.9]]
        [False, False, False, True]
        >>> rule.best, rule.best_index
        (2.0, 1)
    """

    patience: int = 5
    min_rel: float = 0.01
    start: int = 0
    best: float = math.inf
    best_index: int = -1
    index: int = -1
    since_best: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.patience, int) and self.patience >= 1):
            raise ValueError(f"patience must be an integer >= 1, got {self.patience!r}")
        if not 0 <= self.min_rel < 1:
            raise ValueError(f"min_rel must be in [0, 1), got {self.min_rel!r}")

    def update(self, value: float) -> bool:
        """Record one evaluation; True when training should stop."""
        self.index += 1
        if self.index < self.start:
            return False
        if math.isfinite(value) and (
            self.best == math.inf or value < self.best - self.min_rel * abs(self.best)
        ):
            self.best, self.best_index, self.since_best = float(value), self.index, 0
            return False
        self.since_best += 1
        return self.since_best >= self.patience

    @property
    def improved(self) -> bool:
        """Whether the last :meth:`update` set a new best."""
        return self.best_index == self.index


def polyak_rate(step: int, steps: int, start: float, end: float | None) -> float:
    r"""Target-network rate at update ``step`` of ``steps``: constant ``start`` when ``end`` is
    None, else geometric from ``start`` to ``end`` (fast early, slow late).

    .. math:: \tau_t = \tau_0 (\tau_1 / \tau_0)^{\min(t / T, 1)}

    Example:
        >>> round(polyak_rate(50, 100, 0.1, 0.001), 6), polyak_rate(50, 100, 0.1, None)
        (0.01, 0.1)
    """
    if end is None:
        return start
    return start * (end / start) ** min(step / max(steps, 1), 1.0)


def train_to_convergence(
    model,
    trainer,
    sample_batch: Callable[[], object],
    evaluate: Callable[[object], dict] | None,
    *,
    max_steps: int,
    eval_every: int,
    rule: Plateau | None,
    monitor: str = "emd",
    tau: float,
    tau_end: float | None = None,
) -> tuple[list[dict], dict]:
    """Train ``model`` through ``trainer`` until ``rule`` stops it (or ``max_steps``).

    Every ``eval_every`` updates (and at the last one) ``evaluate(model)`` returns validation
    metrics (must contain ``monitor``); the model is put back in train mode afterwards. With a
    ``rule``, the best-``monitor`` state is restored at the end; without, the last one is kept.
    ``evaluate=None``: ``max_steps`` updates, no evaluations (the fixed-budget benchmark).

    Returns:
        ``(curve, info)``: one dict per evaluation (``step``, ``seconds`` of training so far,
        evaluation time excluded, ``tau``, the metrics), and ``info`` with ``steps`` (updates
        done), ``best_step``, ``seconds`` (training time to the stop) and ``stopped``
        (True when the rule stopped it before ``max_steps``).
    """
    if rule is not None and evaluate is None:
        raise ValueError("a stopping rule needs evaluate (the validation metrics it watches)")
    if eval_every < 1 or max_steps < 1:
        raise ValueError(f"need eval_every >= 1 and max_steps >= 1, got {eval_every}, {max_steps}")
    curve, seconds, best_state, best_step, stopped = [], 0.0, None, 0, False
    step = 0
    while step < max_steps:
        trainer.target_updater.tau = polyak_rate(step, max_steps, tau, tau_end)
        t0 = time.perf_counter()
        trainer.step(sample_batch())
        seconds += time.perf_counter() - t0
        step += 1
        if evaluate is None or (step % eval_every and step != max_steps):
            continue
        model.eval()
        metrics = evaluate(model)
        model.train()
        if monitor not in metrics:
            raise KeyError(f"evaluate returned no {monitor!r} (got {sorted(metrics)})")
        curve.append(dict(step=step, seconds=seconds, tau=trainer.target_updater.tau, **metrics))
        if rule is None:
            best_step = step
            continue
        stop = rule.update(float(metrics[monitor]))
        if rule.improved:
            best_state, best_step = copy.deepcopy(model.state_dict()), step
        if stop:
            stopped = step < max_steps
            break
    if rule is not None and best_state is not None:
        model.load_state_dict(best_state)
    info = dict(steps=step, best_step=best_step, seconds=seconds, stopped=stopped)
    return curve, info
