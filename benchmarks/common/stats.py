"""Summary statistics of learning curves over seeds, as the field reports them (``rliable``).

Intervals are ``rliable``'s stratified percentile bootstrap (Agarwal et al. 2021, *Deep RL at the
Edge of the Statistical Precipice*): resampling runs (seeds) within each task. Point estimates:
the mean, the interquartile mean (IQM: the mean of the middle 50 % of runs, robust to one
outlying seed), and the probability of improvement P(X > Y) (Mann-Whitney U / (n_x n_y)).
Plus the curve summaries the control benchmark tabulates: area under the curve and the first
step at which a curve reaches a threshold.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = [
    "area_under_curve",
    "bootstrap_ci",
    "improvement_probability",
    "iqm_ci",
    "paired_ratio_ci",
    "probability_of_improvement_ci",
    "steps_to_threshold",
    "verdict",
]

REPS = 2000  # bootstrap replications: 95 % bounds to ~0.01 of a seed-spread unit


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as err:
        raise ImportError(
            'the benchmarks\' statistics use rliable: pip install "torchrl-gamma[bench]"'
        ) from err
    return library, metrics


def _check(values) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim < 1 or len(values) == 0 or not np.isfinite(values).all():
        raise ValueError(f"need a non-empty [S, ...] array of finite values, got {values.shape}")
    return values


def _estimates(scores: dict, aggregate, num_resamples: int, level: float, seed: int):
    library, _ = _rliable()
    # rliable's StratifiedBootstrap draws its indices from numpy's global RNG (not from the
    # random_state it is given): seed it for reproducible intervals, then restore it
    state = np.random.get_state()  # noqa: NPY002 (rliable uses the legacy global RNG)
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch's notice that it will prefer numpy Generators
            warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
            return library.get_interval_estimates(
                scores,
                aggregate,
                reps=num_resamples,
                confidence_interval_size=level,
                random_state=np.random.RandomState(seed),
            )
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _interval(values: np.ndarray, aggregate, num_resamples: int, level: float, seed: int):
    """rliable's stratified bootstrap of ``aggregate`` over the seeds (axis 0) of ``values``."""
    flat = values.reshape(len(values), -1)
    point, interval = _estimates({"x": flat}, aggregate, num_resamples, level, seed)
    shape = values.shape[1:]
    return (
        point["x"].reshape(shape),
        interval["x"][0].reshape(shape),
        interval["x"][1].reshape(shape),
    )


def bootstrap_ci(values, num_resamples: int = REPS, level: float = 0.95, seed: int = 0):
    """Mean over axis 0 (seeds) and its stratified-bootstrap confidence interval (rliable).

    Args:
        values: ``[S, ...]`` one row per seed (NaN rows are not allowed).

    Returns:
        ``(mean, low, high)``, each of shape ``values.shape[1:]``. With one seed the interval
        is the point itself (no spread can be estimated).

    Example:
        >>> m, lo, hi = bootstrap_ci(np.array([[0.0], [1.0], [2.0], [3.0]]))
        >>> float(m[0]), bool(lo[0] < 1.5 < hi[0])
        (1.5, True)
    """
    values = _check(values)
    mean = values.mean(0)
    if len(values) == 1:
        return mean, mean.copy(), mean.copy()
    return _interval(values, lambda x: x.mean(0), num_resamples, level, seed)


def iqm_ci(values, num_resamples: int = REPS, level: float = 0.95, seed: int = 0):
    """Interquartile mean over seeds (axis 0) of ``values [S, ...]`` and its interval (rliable's
    ``aggregate_iqm`` per column: the 25 %-trimmed mean).

    Example:
        >>> iqm, lo, hi = iqm_ci(np.array([[0.0], [1.0], [2.0], [100.0]]))
        >>> float(iqm[0])  # the outlier does not move it
        1.5
    """
    values = _check(values)
    _, metrics = _rliable()

    def aggregate(x):
        return np.array([metrics.aggregate_iqm(x[:, j]) for j in range(x.shape[1])])

    if len(values) == 1:
        return values[0], values[0].copy(), values[0].copy()
    return _interval(values, aggregate, num_resamples, level, seed)


def improvement_probability(x: np.ndarray, y: np.ndarray) -> float:
    r"""P(X > Y) of scores ``x [S_x, T]`` over ``y [S_y, T]`` averaged over the T tasks, ties
    counting a half: rliable's ``metrics.probability_of_improvement`` (the Mann-Whitney
    statistic U / (S_x S_y) per task), as one comparison of all pairs instead of a rank test
    per task. U is a count of half-integers, so both give the same float.

    .. math:: P(X > Y) = \frac 1T \sum_t \frac{1}{S_x S_y} \sum_{i, j}
              \big([x_{it} > y_{jt}] + \tfrac12 [x_{it} = y_{jt}]\big)

    Example:
        >>> improvement_probability(np.array([[1.0], [3.0]]), np.array([[0.0], [3.0]]))
        0.625
    """
    x, y = x[:, None, :], y[None, :, :]
    pairs = (x > y).sum((0, 1)) + 0.5 * (x == y).sum((0, 1))  # [T]
    return float(np.mean(pairs / (x.shape[0] * y.shape[1])))


def probability_of_improvement_ci(x, y, num_resamples: int = REPS, level: float = 0.95, seed=0):
    """P(X > Y) for scores ``x [S_x]`` and ``y [S_y]`` of one task (ties count a half,
    :func:`improvement_probability`), with rliable's stratified-bootstrap interval.

    Example:
        >>> p, lo, hi = probability_of_improvement_ci([3.0, 4.0, 5.0], [0.0, 1.0, 2.0])
        >>> float(p)
        1.0
    """
    x, y = _check(x).reshape(-1, 1), _check(y).reshape(-1, 1)
    point, interval = _estimates(
        {"xy": [x, y]},
        lambda a, b: np.array([improvement_probability(a, b)]),
        num_resamples,
        level,
        seed,
    )
    return float(point["xy"][0]), float(interval["xy"][0][0]), float(interval["xy"][1][0])


def area_under_curve(frames, returns) -> np.ndarray:
    """Trapezoidal area under return-vs-frames curves, divided by the frame span: the
    average return over the run (same units as a return, comparable across budgets).

    Example:
        >>> float(area_under_curve([0, 10], [[0.0, 2.0]])[0])
        1.0
    """
    frames = np.asarray(frames, dtype=np.float64)
    returns = np.atleast_2d(np.asarray(returns, dtype=np.float64))
    if len(frames) < 2 or returns.shape[-1] != len(frames):
        raise ValueError(f"need >= 2 frames and returns [..., {len(frames)}], got {returns.shape}")
    widths = np.diff(frames)
    area = ((returns[..., 1:] + returns[..., :-1]) / 2 * widths).sum(-1)
    return area / (frames[-1] - frames[0])


def steps_to_threshold(frames, returns, threshold: float) -> np.ndarray:
    """First frame count at which each curve reaches ``threshold`` (``inf`` if never).

    Example:
        >>> steps_to_threshold([1, 2, 3], [[-5.0, -1.0, 0.0], [-5.0, -5.0, -5.0]], -2.0)
        array([ 2., inf])
    """
    frames = np.asarray(frames, dtype=np.float64)
    returns = np.atleast_2d(np.asarray(returns, dtype=np.float64))
    hit = returns >= threshold
    first = np.argmax(hit, axis=-1)
    return np.where(hit.any(-1), frames[first], np.inf)


def paired_ratio_ci(a, b, num_resamples: int = REPS, level: float = 0.95, seed: int = 0):
    r"""The median ratio of two methods' positive errors ``a [U]`` and ``b [U]`` on the same U
    units (starts, or rewards), with a percentile-bootstrap interval over the units, and how
    many units ``a`` is lower on.

    .. math:: \hat\rho = \exp \operatorname{median}_u \log(a_u / b_u)

    Units where either error is not finite are left out. Returns ``(ratio, lo, hi, lower,
    units)``; :func:`verdict` reads the interval.

    Example:
        >>> ratio, lo, hi, lower, units = paired_ratio_ci([1.0, 2.0, 3.0, 4.0], [2.0] * 4)
        >>> round(ratio, 3), lower, units
        (1.225, 1, 4)
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"need two [units] arrays of one shape, got {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    d = np.log(a[keep] / b[keep])
    if d.size == 0:
        return (float("nan"),) * 3 + (0, 0)
    rng = np.random.default_rng(seed)
    boot = np.median(d[rng.integers(0, d.size, (num_resamples, d.size))], axis=1)
    lo, hi = np.percentile(boot, [50 * (1 - level), 50 * (1 + level)])
    lower = int((a[keep] < b[keep]).sum())
    return float(np.exp(np.median(d))), float(np.exp(lo)), float(np.exp(hi)), lower, int(d.size)


def verdict(lo: float, hi: float) -> str:
    """The word a page uses for an error ratio's interval ``[lo, hi]`` (first method over
    second): ``"lower"`` when the whole interval is below 1, ``"higher"`` when above, else
    ``"tie"``.

    Example:
        >>> verdict(0.5, 0.9), verdict(0.9, 1.1), verdict(1.2, 3.0)
        ('lower', 'tie', 'higher')
    """
    if hi < 1:
        return "lower"
    if lo > 1:
        return "higher"
    return "tie"
