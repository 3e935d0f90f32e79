"""When the γ-MVE recipe trusts its γ-model: the TD(0) weight of each update."""

from __future__ import annotations

__all__ = ["td0_weight_schedule"]


def td0_weight_schedule(update: int, *, warmup_updates: int, switch_on_updates: int = 0) -> float:
    r"""The weight w of the TD(0) target in update number ``update`` (1-based) of a run that
    switches from TD(0) to γ-MVE targets once its γ-model has had ``warmup_updates`` updates.

    .. math::

        w(k) = \begin{cases} 1 & k \le W \\
                             \max\!\left(0,\ 1 - \frac{k - W}{S}\right) & k > W,\ S > 0 \\
                             0 & k > W,\ S = 0 \end{cases}

    with W = ``warmup_updates`` and S = ``switch_on_updates``: plain TD(0) while the γ-model
    is untrained, then the γ-MVE target mixed in linearly over S updates (S = 0: at once). The
    target is ``w · y_TD(0) + (1 - w) · y_γ-MVE`` (``GammaMVEEstimator.td0_weight``).

    Args:
        update: the update's number, counting from 1 (the first update is 1).
        warmup_updates: W >= 0.
        switch_on_updates: S >= 0.

    Returns:
        w in [0, 1].

    Example:
        >>> [td0_weight_schedule(k, warmup_updates=2) for k in (1, 2, 3)]
        [1.0, 1.0, 0.0]
        >>> [td0_weight_schedule(k, warmup_updates=2, switch_on_updates=4) for k in (3, 4, 7)]
        [0.75, 0.5, 0.0]
    """
    for name, value in (
        ("warmup_updates", warmup_updates),
        ("switch_on_updates", switch_on_updates),
    ):
        if not (isinstance(value, int) and value >= 0):
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    if not (isinstance(update, int) and update >= 1):
        raise ValueError(f"update counts from 1, got {update!r}")
    since = update - warmup_updates
    if since <= 0:
        return 1.0
    if switch_on_updates == 0:
        return 0.0
    return max(0.0, 1.0 - since / switch_on_updates)
