"""Stopping rules replayed on a recorded learning curve.

A γ-model trained without a stopping rule and evaluated every few hundred updates leaves a
curve: one dict per evaluation with its ``step``, training ``seconds`` and validation metrics
(``val_*``; the held-out ones, ``test_*``, are only reported). Every rule below only reads the
validation metrics, so each is a choice of one evaluation on that curve — the state the rule
would have kept — and of the evaluation where it would have stopped (what its training costs):

- ``emd_plateau``: the prediction benchmark's rule (:class:`~benchmarks.prediction.convergence.Plateau`
  on the validation EMD, ``patience`` evaluations without a ``min_rel`` improvement, counted
  from the first evaluation at the final γ; the best state kept);
- ``cap``: the last state at the update cap;
- ``val_reward``: the state of least validation-reward error (the median relative value MSE
  of a goal-reward family disjoint from the held-out one, on the validation starts) up to the
  cap, from the final γ on;
- ``val_reward_plateau``: the plateau rule on that error instead of the EMD.

``suffix`` selects a variant of the value metrics (``"_clamped"``: the model's samples projected
onto the data's support), so that a rule on rewards picks with the variant it is scored with;
the EMD is the model's own (the projection is applied where values are read).
"""

from __future__ import annotations

import math

from benchmarks.prediction.convergence import Plateau

__all__ = ["RULES", "select"]

RULES = ("emd_plateau", "cap", "val_reward", "val_reward_plateau")
_MONITOR = {"emd_plateau": ("val_emd", False), "val_reward_plateau": ("val_goal_rel", True)}


def select(curve, rule: str, *, cap: int, final_step: int, suffix: str = "",
           patience: int = 4, min_rel: float = 0.02) -> tuple[int, int]:  # fmt: skip
    """``(kept, stopped)``: indices into ``curve`` of the state ``rule`` keeps and of the
    evaluation at which it stops, using the evaluations up to update ``cap``; rules count from
    the first evaluation at or after ``final_step`` (the discount schedule's end).

    Example:
        >>> curve = [dict(step=s, val_emd=e, val_goal_rel=g) for s, e, g in
        ...          [(1, 9.0, 9.0), (2, 3.0, 2.0), (3, 2.0, 1.0), (4, 2.5, 0.5), (5, 2.4, 0.7)]]
        >>> [select(curve, r, cap=5, final_step=2, patience=2) for r in RULES]
        [(2, 4), (4, 4), (3, 4), (3, 4)]
    """
    if rule not in RULES:
        raise ValueError(f"unknown stopping rule {rule!r}; choose from {RULES}")
    upto = [i for i, p in enumerate(curve) if p["step"] <= cap]
    if not upto:
        raise ValueError(f"no evaluation at or before update {cap} (first at {curve[0]['step']})")
    start = next((i for i in upto if curve[i]["step"] >= final_step), None)
    if start is None:
        raise ValueError(f"no evaluation between the final γ (update {final_step}) and {cap}")
    last = upto[-1]
    if rule == "cap":
        return last, last
    if rule == "val_reward":
        values = [(curve[i][f"val_goal_rel{suffix}"], i) for i in range(start, last + 1)]
        finite = [(v, i) for v, i in values if math.isfinite(v)]
        return (min(finite)[1] if finite else last), last
    plateau = Plateau(patience=patience, min_rel=min_rel, start=start)
    for i in upto:
        key, varies = _MONITOR[rule]
        if plateau.update(float(curve[i][key + suffix * varies])):
            return plateau.best_index, i
    return (plateau.best_index if plateau.best_index >= 0 else last), last
