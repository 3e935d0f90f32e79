"""The learning-curve statistics of the control benchmark (benchmarks.common.stats)."""

import numpy as np
import pytest

from benchmarks.common.stats import (
    area_under_curve,
    bootstrap_ci,
    improvement_probability,
    iqm_ci,
    probability_of_improvement_ci,
    steps_to_threshold,
)


def test_bootstrap_interval_covers_mean_at_the_stated_rate():
    """95 % bootstrap intervals of the mean of 10 N(0, 1) draws cover 0 in 85-97 % of 400
    repetitions. The percentile bootstrap under-covers at n = 10 (rliable's: 87.5 % and
    90.8 % measured on two data seeds; the binomial SE at 400 repetitions is 1.6 %); an
    interval of the wrong width (68 %, or the SE) covers <= 70 %."""
    rng = np.random.default_rng(0)
    covered = 0
    for i in range(400):
        _, lo, hi = bootstrap_ci(rng.standard_normal((10, 1)), num_resamples=500, seed=i)
        covered += bool(lo[0] <= 0 <= hi[0])
    assert 0.85 <= covered / 400 <= 0.97


def test_intervals_are_reproducible_and_leave_numpys_rng_alone():
    x = np.random.default_rng(0).standard_normal((10, 3))
    state = np.random.get_state()[1].copy()  # noqa: NPY002 (what rliable draws from)
    a, b = bootstrap_ci(x, seed=3), bootstrap_ci(x, seed=3)
    assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))
    assert not np.array_equal(a[1], bootstrap_ci(x, seed=4)[1])  # the seed is used
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002


def test_bootstrap_shapes_single_seed_and_bad_input():
    m, lo, hi = bootstrap_ci(np.arange(12.0).reshape(3, 4))
    assert m.shape == lo.shape == hi.shape == (4,) and (lo <= m).all() and (m <= hi).all()
    m, lo, hi = bootstrap_ci(np.array([[1.0, 2.0]]))
    np.testing.assert_array_equal(lo, m) and np.testing.assert_array_equal(hi, m)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_ci(np.array([1.0, np.nan]))


def test_area_under_curve_is_the_average_return():
    frames = np.array([0.0, 1.0, 3.0])
    # piecewise linear 0 -> 2 -> 2: area 1 + 4 = 5 over a span of 3
    np.testing.assert_allclose(area_under_curve(frames, [[0.0, 2.0, 2.0]]), [5 / 3])
    np.testing.assert_allclose(area_under_curve(frames, np.full((2, 3), -7.0)), [-7.0, -7.0])
    with pytest.raises(ValueError, match="frames"):
        area_under_curve([0.0], [[1.0]])


def test_steps_to_threshold():
    frames = [500, 1000, 1500]
    out = steps_to_threshold(frames, [[-900, -300, -500], [-900, -800, -100], [-1, -1, -1]], -400)
    np.testing.assert_array_equal(out, [1000, 1500, 500])
    assert np.isinf(steps_to_threshold(frames, [[-900, -900, -900]], -400)[0])


def test_iqm_is_the_trimmed_mean_and_ignores_an_outlier():
    values = np.array([[0.0, 5.0], [1.0, 5.0], [2.0, 5.0], [3.0, 5.0], [1000.0, 5.0]])
    iqm, lo, hi = iqm_ci(values)
    # 5 runs: rliable's IQM trims 25 % from each end (scipy trim_mean): runs 1, 2, 3 remain
    np.testing.assert_allclose(iqm, [2.0, 5.0])
    assert lo[0] <= 2.0 <= hi[0]  # (resamples that draw the outlier twice widen hi)
    np.testing.assert_allclose([lo[1], hi[1]], [5.0, 5.0])  # no spread, no interval


def test_probability_of_improvement():
    assert probability_of_improvement_ci([3.0, 4.0, 5.0], [0.0, 1.0, 2.0])[0] == 1.0
    assert probability_of_improvement_ci([0.0, 1.0, 2.0], [3.0, 4.0, 5.0])[0] == 0.0
    # 1 > 0 and 1 < 2 and 3 > 0, 3 > 2: 3 of 4 pairs
    p, lo, hi = probability_of_improvement_ci([1.0, 3.0], [0.0, 2.0])
    assert p == 0.75 and 0 <= lo <= p <= hi <= 1
    assert probability_of_improvement_ci([1.0, 1.0], [1.0, 1.0])[0] == 0.5  # ties: a half


def test_improvement_probability_is_rliables_to_the_bit():
    """The all-pairs count gives exactly rliable's Mann-Whitney P(X > Y) (a rank test per
    task), on tied and untied scores, several tasks, and X identical to Y (rliable: 0.5)."""
    from rliable import metrics

    rng = np.random.default_rng(0)
    for trial in range(300):
        n, m, tasks = rng.integers(1, 9, size=3)
        if trial % 2:  # ties: small integers
            x, y = rng.integers(0, 4, (n, tasks)) * 1.0, rng.integers(0, 4, (m, tasks)) * 1.0
        else:
            x, y = rng.normal(size=(n, tasks)), rng.normal(size=(m, tasks))
        if trial % 10 == 0:
            y = x.copy()
        assert improvement_probability(x, y) == metrics.probability_of_improvement(x, y)


def test_logged_scalars_collects_each_seeds_csv_log(tmp_path):
    from benchmarks.control.analysis import logged_scalars

    for seed, weights in ((0, (0.9, 0.8)), (1, (0.7, 0.6))):
        logs = tmp_path / "runs" / "pendulum" / "gmve_steve" / f"seed{seed}" / "logs" / "x"
        (logs / "gmve").mkdir(parents=True)
        (logs / "gmve" / "weight_h0.csv").write_text(f"100,{weights[0]}\n200,{weights[1]}\n")
        (logs / "gmve" / "weight_h1.csv").write_text(f"100,{1 - weights[0]}\n")
    rows = logged_scalars(tmp_path, ["pendulum"], [0, 1], "gmve_steve")
    got = {(r["seed"], r["frames"], r["metric"]): r["value"] for r in rows}
    assert got[(1, 200, "weight_h0")] == 0.6 and got[(0, 100, "weight_h1")] == pytest.approx(0.1)
    assert len(rows) == 6
    assert (tmp_path / "steve_weights.csv").is_file() and (tmp_path / "steve_weights.png").is_file()


def test_the_benchmarks_doctests_pass():
    """The examples in the benchmarks' docstrings (outside the package's doctest paths)."""
    import doctest
    import importlib

    names = ["common.stats", "common.protocols", "common.meta", "common.recipe_config"]
    names += ["control.methods", "control.runs", "control.verdicts", "prediction.convergence"]
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        failed, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert tried > 0 and failed == 0, name


def test_paired_ratio_verdicts_follow_the_interval():
    from benchmarks.common.stats import paired_ratio_ci, verdict
    from benchmarks.common.verdicts import compare

    rng = np.random.default_rng(0)
    b = rng.uniform(1, 2, 16)
    assert compare(dict(enumerate(b / 3)), dict(enumerate(b)))["verdict"] == "lower"
    assert compare(dict(enumerate(b * 3)), dict(enumerate(b)))["verdict"] == "higher"
    noisy = b * rng.choice([0.5, 2.0], 16)  # half lower, half higher: no direction
    row = compare(dict(enumerate(noisy)), dict(enumerate(b)))
    assert row["verdict"] == "tie" and row["lo"] < 1 < row["hi"] and row["units"] == 16
    # only the common, finite, positive units count
    ratio, lo, hi, lower, units = paired_ratio_ci([1.0, np.nan, 2.0, 0.0], [2.0, 1.0, 4.0, 1.0])
    assert (ratio, lower, units) == (0.5, 2, 2) and verdict(lo, hi) == "lower"
    with pytest.raises(ValueError, match="one shape"):
        paired_ratio_ci([1.0], [1.0, 2.0])
