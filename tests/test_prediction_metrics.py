"""The prediction benchmark's metrics: the sampling floor (a second exact sample set
scored as a model), spread and value bias, the detail table, and merging runs."""

import re

import pytest
import torch
from tensordict.nn import TensorDictModule

from benchmarks.prediction.metrics import convergence_markdown, evaluate_gamma_model
from benchmarks.prediction.truth import FLOOR_MODEL, EmpiricalOccupancy
from torchrl_gamma import AnalyticReward

torch.set_num_threads(1)


def _inputs(k=3, n=256, d=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs, act = torch.randn(k, d, generator=g), torch.randn(k, 1, generator=g)
    actor = TensorDictModule(lambda o: torch.zeros(*o.shape[:-1], 1), ["observation"], ["action"])
    reward = AnalyticReward(lambda o, a: -o.pow(2).sum(-1))
    return obs, act, actor, reward


def test_the_same_sample_set_scores_zero_and_an_independent_one_its_floor():
    """Scored against itself an empirical occupancy is at EMD 0 with the exact values (the
    unbiased energy distance is not a distance of a set to itself: its within-set means skip
    the diagonal, so it is < 0 there); a second set of the same distribution is at the EMD floor
    (> 0: for 256 vs 256 standard normal samples in 4-D, ≈ 0.8) while the energy distance, an
    unbiased estimator, is ~0 and the value MSE is the Monte-Carlo noise (≈ 2 s.e.²)."""
    obs, act, actor, reward = _inputs()
    g = torch.Generator().manual_seed(1)
    first, second = torch.randn(2, 3, 256, 4, generator=g).unbind(0)
    same, _ = evaluate_gamma_model(EmpiricalOccupancy(first), obs, act, first, reward, actor, 0.9)
    assert all(r["emd"] == pytest.approx(0, abs=1e-9) for r in same)
    assert all(-0.05 < r["energy"] < 0 for r in same)
    assert all(r[f"w1_d{i}"] == 0 for r in same for i in range(4))
    assert all(r["value_model"] == pytest.approx(r["value_mc"], rel=1e-6) for r in same)
    floor, _ = evaluate_gamma_model(EmpiricalOccupancy(second), obs, act, first, reward, actor, 0.9)
    emd = [r["emd"] for r in floor]
    assert all(0.6 < e < 1.0 for e in emd), emd
    assert all(abs(r["energy"]) < 0.02 for r in floor)  # unbiased: its floor is ~0
    se2 = sum(r["value_se"] ** 2 for r in floor) / len(floor)
    mse = sum((r["value_model"] - r["value_mc"]) ** 2 for r in floor) / len(floor)
    assert mse < 20 * se2  # noise, not bias: E[mse] = 2 se² (3 starts: a wide margin)


def test_empirical_occupancy_errors():
    with pytest.raises(ValueError, match=r"\[K starts, N samples, obs_dim\], got shape \(5, 2\)"):
        EmpiricalOccupancy(torch.zeros(5, 2))
    model = EmpiricalOccupancy(torch.zeros(3, 8, 2))
    assert model.sample(torch.zeros(3, 2), torch.zeros(3, 1), 4).shape == (4, 3, 2)
    with pytest.raises(ValueError, match="holds 8 samples for each of 3 starts; asked for 9"):
        model.sample(torch.zeros(3, 2), torch.zeros(3, 1), 9)
    with pytest.raises(ValueError, match="asked for 8 samples for 2 starts"):
        model.sample(torch.zeros(2, 2), torch.zeros(2, 1), 8)


def _row(model, emd, energy=1.0):
    return dict(
        env="e", gamma=0.99, model=model, emd=emd, energy=energy, value_mse=1.0, value_rel=0.1,
        train_steps=10, stop_steps=20, train_seconds=5.0,
    )  # fmt: skip


def test_detail_table_reports_the_emd_above_the_floor():
    """(EMD − floor) / (EMD_flow − floor): a model at 3 with the flow at 5 and the floor at 2 is
    1/3 of the flow's removable distance (its plain ratio 0.60); the floor scores 0, the flow 1;
    the energy ratio is beside it; without a floor row there is no such column."""
    rows = [_row("flow_mle", 5.0, 2.0), _row("fm", 3.0, 0.5), _row(FLOOR_MODEL, 2.0, 0.0)]
    table = convergence_markdown(rows)
    cells = {line.split(" | ")[2]: line.split(" | ")[7:] for line in table.splitlines()[2:]}
    assert cells["fm"] == ["0.60", "1.00", "1.00", "0.25", "0.33 |"]
    assert cells["flow_mle"][-1] == "1.00 |" and cells[FLOOR_MODEL][-1] == "0.00 |"
    assert "(EMD − floor) ÷ flow_mle" in table.splitlines()[0]
    plain = convergence_markdown(rows[:2])
    assert "floor" not in plain and re.search(r"\| 0\.25 \|$", plain.splitlines()[3])


def test_spread_and_value_bias_show_an_over_dispersed_model():
    """Samples spread twice as far about the truth's mean have 4× its total variance, and
    under the concave reward −‖x‖² their values are biased low (by 3 tr Cov / (1 − γ)); the
    independent exact set has spread ≈ 1 and no such bias."""
    from benchmarks.prediction.metrics import summarise

    obs, act, actor, reward = _inputs(k=4, n=512)
    g = torch.Generator().manual_seed(2)
    first, second = torch.randn(2, 4, 512, 4, generator=g).unbind(0)
    first, second = first * 0.5 + 1.0, second * 0.5 + 1.0
    mean = first.mean(1, keepdim=True)
    wide = mean + 2 * (first - mean)
    rows = []
    for name, samples in [("wide", wide), (FLOOR_MODEL, second)]:
        rs, _ = evaluate_gamma_model(
            EmpiricalOccupancy(samples), obs, act, first, reward, actor, 0.9
        )
        for r in rs:
            r.update(env="e", gamma=0.9, model=name, train_steps=0, train_seconds=0.0)
        rows += rs
    summary = {r["model"]: r for r in summarise(rows)}
    assert summary["wide"]["spread"] == pytest.approx(4.0, rel=1e-5)
    for i in range(4):  # each coordinate twice as far: each variance 4x
        assert summary["wide"][f"spread_d{i}"] == pytest.approx(4.0, rel=1e-5)
    assert summary[FLOOR_MODEL]["spread"] == pytest.approx(1.0, abs=0.1)
    tr_cov = float(first.var(1, correction=0).sum(-1).mean())  # ≈ 4 · 0.25
    assert summary["wide"]["value_bias"] == pytest.approx(-3 * tr_cov / 0.1, rel=1e-4)
    assert abs(summary[FLOOR_MODEL]["value_bias"]) < 0.1 * abs(summary["wide"]["value_bias"])
    assert summary["wide"]["value_bias"] ** 2 <= summary["wide"]["value_mse"] * (1 + 1e-9)


def test_merge_keeps_one_model_name_across_envs_and_this_runs_cells(tmp_path):
    """A model name merged from several runs joins in every (env, γ) cell it was run in (one
    run per env, as a later run merged them); a cell this run already has keeps
    this run's rows."""
    from benchmarks.common.csvio import write_csv
    from benchmarks.prediction.metrics import merge_rows

    def rows(env, model, value_model, starts=2):
        return [
            dict(env=env, gamma=0.99, model=model, start=k, emd=1.0, value_model=value_model,
                 value_mc=-1.0 - k, train_steps=10)
            for k in range(starts)
        ]  # fmt: skip

    here = rows("pendulum", "flow_mle", -5.0)
    write_csv(tmp_path / "a.csv", rows("acrobot", "flow_mle", -2.0) + rows("pendulum", "fm", -3.0))
    write_csv(tmp_path / "b.csv", rows("pendulum", "flow_mle", -9.0) + rows("acrobot", "fm", -4.0))
    merged = merge_rows(merge_rows(here, tmp_path / "a.csv"), tmp_path / "b.csv")
    cells = {(r["env"], r["model"]): r["value_model"] for r in merged}
    assert cells == {
        ("pendulum", "flow_mle"): -5.0,  # this run's, not b's -9
        ("acrobot", "flow_mle"): -2.0,
        ("pendulum", "fm"): -3.0,
        ("acrobot", "fm"): -4.0,
    }
    assert len(merged) == 4 * 2


def test_merge_curves_joins_the_curves_of_the_cells_that_joined(tmp_path):
    """The validation curves beside a merged metrics.csv join for exactly the cells that
    joined: not a cell this run already has (its own curve stays, once), not a cell the rows
    did not take; a run without curves.csv adds nothing."""
    from benchmarks.common.csvio import write_csv
    from benchmarks.prediction.metrics import merge_curves

    def points(env, model, emd):
        return [
            dict(step=s, seconds=s / 10, emd=emd, value_rel=0.5, env=env, gamma=0.99, model=model)
            for s in (500, 1000)
        ]

    here = points("pendulum", "flow_mle", 1.0)
    write_csv(tmp_path / "a" / "metrics.csv", [dict(env="x")])
    write_csv(
        tmp_path / "a" / "curves.csv",
        points("pendulum", "flow_mle", 9.0) + points("pendulum", "fm", 2.0)
        + points("acrobot", "fm", 3.0),
    )  # fmt: skip
    joined = {("pendulum", 0.99, "fm"), ("pendulum", 0.99, "flow_mle")}
    merged = merge_curves(here, tmp_path / "a" / "metrics.csv", joined)
    by_cell = {}
    for p in merged:
        by_cell.setdefault((p["env"], p["model"]), []).append((p["step"], p["emd"]))
    assert by_cell == {
        ("pendulum", "flow_mle"): [(500, 1.0), (1000, 1.0)],  # this run's, not a's 9.0
        ("pendulum", "fm"): [(500.0, 2.0), (1000.0, 2.0)],
    }  # acrobot fm: its rows did not join, so neither does its curve
    assert merge_curves(here, tmp_path / "none" / "metrics.csv", joined) == here


def test_effective_gamma_is_the_grid_point_whose_mean_rewards_match():
    import numpy as np

    from benchmarks.prediction.horizon import effective_gamma

    mc = {0.9: np.array([-3.0, -2.0]), 0.97: np.array([-2.0, -1.5]), 0.99: np.array([-1.0, -1.0])}
    g, mse = effective_gamma(np.array([-2.1, -1.4]), mc)
    assert g == 0.97 and mse[0.97] == pytest.approx((0.1**2 + 0.1**2) / 2)
    assert effective_gamma(mc[0.99], mc)[0] == 0.99


def test_a_tagged_run_is_timed_as_the_variant_it_extends():
    from benchmarks.prediction.cost import timed_as

    timed = ["flow_mle", "fm_td2", "fm_td2@w256x3", "fm_td2@w256x3m2", "fm_td2@w256x3m4"]
    assert timed_as("fm_td2@w256x3m2", timed) == "fm_td2@w256x3m2"
    assert timed_as("fm_td2@w256x3m2s20k", timed) == "fm_td2@w256x3m2"  # trained longer
    assert timed_as("fm_td2@w256x3c1250", timed) == "fm_td2@w256x3"  # 8 steps, curriculum
    assert timed_as("flow_mle@c1250", timed) == "flow_mle"
    assert timed_as("fm_td2@w256x3m1", timed) is None  # 1 step: not timed
    assert timed_as("fm_td2@w512x3", timed) is None  # another field
    assert timed_as("gan", timed) is None


def test_coordinate_w1_is_each_coordinates_shift_and_spread_its_variance():
    """Shifting coordinate 1 by 0.5 moves its 1-D W1 by exactly 0.5 and no other coordinate's
    (and no variance); the EMD, whose cost couples coordinates, is at least each of them.
    Widening one coordinate about its mean scales that coordinate's spread alone."""
    obs, act, actor, reward = _inputs(k=2, n=128, d=3)
    truth = torch.randn(2, 128, 3, generator=torch.Generator().manual_seed(3))
    shifted = truth + torch.tensor([0.0, 0.5, 0.0])
    rows, _ = evaluate_gamma_model(EmpiricalOccupancy(shifted), obs, act, truth, reward, actor, 0.9)
    for r in rows:
        assert r["w1_d1"] == pytest.approx(0.5, abs=1e-6)
        assert [r[f"spread_d{i}"] for i in range(3)] == pytest.approx([1.0, 1.0, 1.0])  # a shift
        assert r["w1_d0"] == pytest.approx(0, abs=1e-6) and r["w1_d2"] == pytest.approx(0, abs=1e-6)
        assert r["emd"] >= max(r["w1_d0"], r["w1_d1"], r["w1_d2"]) - 1e-9
    # coordinate 2 three times as far from its mean: its variance 9x, the others unchanged
    mean = truth.mean(1, keepdim=True)
    wide = truth + (truth - mean) * torch.tensor([0.0, 0.0, 2.0])
    rows, _ = evaluate_gamma_model(EmpiricalOccupancy(wide), obs, act, truth, reward, actor, 0.9)
    for r in rows:
        assert [r[f"spread_d{i}"] for i in range(3)] == pytest.approx([1.0, 1.0, 9.0], rel=1e-5)
