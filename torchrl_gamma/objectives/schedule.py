"""`DiscountSchedule`: train a γ-model with a short horizon first, then raise γ."""

from __future__ import annotations

from torchrl_gamma._checks import check_model_gamma, check_nonneg_int

__all__ = ["DiscountSchedule"]


class DiscountSchedule:
    r"""Piecewise-linear discount schedule for a :class:`GammaModelLoss`.

    .. math::

        \gamma(k) = \begin{cases} \gamma_0 & k < k_b \\
        \gamma_0 + (\gamma_1-\gamma_0)\,\frac{k-k_b}{k_r} & k_b \le k < k_b + k_r \\
        \gamma_1 & \text{otherwise} \end{cases}

    Long horizons train slowly from scratch: bootstrapping on a γ-model that is still noise
    makes a high-γ target mostly noise. The released γ-model code trains at γ = 0.5 first
    ("burn-in") and then raises it. ``step()`` advances by one update and writes γ(k) into
    ``loss.model_gamma``.

    Args:
        loss: the loss whose ``model_gamma`` buffer to drive (any object with a
            ``model_gamma`` attribute).
        start: γ_0, used during burn-in.
        end: γ_1, the final discount.
        burn_in_steps: k_b, updates at γ_0 (the released code's 1,000 by default).
        ramp_steps: k_r, updates of linear increase (0: jump).

    Example:
        >>> class Loss:
        ...     model_gamma = 0.0
        >>> loss = Loss()
        >>> schedule = DiscountSchedule(loss, start=0.5, end=0.9, burn_in_steps=2, ramp_steps=4)
        >>> [round(schedule.step(), 2) for _ in range(8)]
        [0.5, 0.5, 0.5, 0.6, 0.7, 0.8, 0.9, 0.9]
        >>> round(float(loss.model_gamma), 2)
        0.9
    """

    def __init__(
        self,
        loss,
        *,
        start: float = 0.5,
        end: float,
        burn_in_steps: int = 1000,
        ramp_steps: int = 1000,
    ) -> None:
        self.loss = loss
        self.start, self.end, self.burn_in_steps, self.ramp_steps = self.check(
            start, end, burn_in_steps, ramp_steps
        )
        self.step_count = 0
        self._set(self.value(0))

    @staticmethod
    def check(start, end, burn_in_steps, ramp_steps) -> tuple[float, float, int, int]:
        """The schedule's settings, checked (``0 <= start <= end < 1``, whole step counts
        ``>= 0``) and returned as ``(start, end, burn_in_steps, ramp_steps)``.

        Example:
            >>> DiscountSchedule.check(0.5, 0.9, 10, 0)
            (0.5, 0.9, 10, 0)
        """
        start_g, end_g = check_model_gamma(start, "start"), check_model_gamma(end, "end")
        if start_g > end_g:
            raise ValueError(
                f"start (the burn-in discount γ_0={start!r}) must be <= end (γ_1={end!r}): "
                "the schedule trains at a shorter horizon first, then raises γ"
            )
        steps = check_nonneg_int(burn_in_steps, "burn_in_steps")
        return start_g, end_g, steps, check_nonneg_int(ramp_steps, "ramp_steps")

    def value(self, step: int) -> float:
        """γ after ``step`` updates."""
        k = step - self.burn_in_steps
        if k < 0:
            return self.start
        if k >= self.ramp_steps:
            return self.end
        return self.start + (self.end - self.start) * k / self.ramp_steps

    def step(self) -> float:
        """Set ``loss.model_gamma`` for the next update and return it (written only when it
        changes: a write is a host-to-device copy on an accelerator)."""
        model_gamma = self.value(self.step_count)
        if model_gamma != self._written:
            self._set(model_gamma)
        self.step_count += 1
        return model_gamma

    def _set(self, model_gamma: float) -> None:
        self.loss.model_gamma = model_gamma
        self._written = model_gamma

    def state_dict(self) -> dict:
        return {"step_count": self.step_count}

    def load_state_dict(self, state: dict) -> None:
        self.step_count = int(state["step_count"])
        self._set(self.value(max(self.step_count - 1, 0)))
