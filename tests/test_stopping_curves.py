"""Stopping rules replayed on a recorded curve, the support projection, and the learning-curve
study's smoke run (its curves, critics, rules and the resume)."""

import csv
import json

import pytest
import torch

from benchmarks.prediction.convergence import Plateau
from benchmarks.prediction.stopping import RULES, select
from torchrl_gamma import ClampedGammaModel, GaussianGammaModel

torch.set_num_threads(1)


def _curve(emd, goal):
    return [
        dict(step=500 * (i + 1), seconds=float(i + 1), val_emd=e, val_goal_rel=g,
             val_goal_rel_clamped=g / 2)
        for i, (e, g) in enumerate(zip(emd, goal, strict=True))
    ]  # fmt: skip


def test_emd_plateau_replay_keeps_what_the_training_loop_would_have_kept():
    """The replay is the loop's rule: the same Plateau fed the same values stops at the same
    evaluation and keeps the same best."""
    emd = [9.0, 5.0, 3.0, 2.0, 1.97, 1.99, 1.98, 2.1, 1.0, 0.5]
    curve = _curve(emd, [1.0] * len(emd))
    kept, stop = select(curve, "emd_plateau", cap=5000, final_step=1500)
    rule = Plateau(patience=4, min_rel=0.02, start=2)
    stop_at = next(i for i, v in enumerate(emd) if rule.update(v))  # the loop breaks there
    assert (kept, stop) == (rule.best_index, stop_at) == (3, 7)  # 1.97: < 2 % better


def test_cap_and_validation_reward_rules_read_only_up_to_the_cap_and_from_the_final_gamma():
    emd = [1.0] * 8
    goal = [0.1, 5.0, 4.0, 0.9, 2.0, 0.8, 3.0, 0.01]  # the first is before the final γ
    curve = _curve(emd, goal)
    assert select(curve, "cap", cap=3000, final_step=1000) == (5, 5)
    assert select(curve, "val_reward", cap=3000, final_step=1000) == (5, 5)  # 0.8, not 0.1
    assert select(curve, "val_reward", cap=4000, final_step=1000) == (7, 7)
    # the clamped variant picks with the clamped validation error
    assert select(curve, "val_reward", cap=3000, final_step=1000, suffix="_clamped") == (5, 5)


def test_select_errors():
    curve = _curve([1.0, 2.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="unknown stopping rule 'best'"):
        select(curve, "best", cap=1000, final_step=500)
    with pytest.raises(ValueError, match="no evaluation at or before update 100"):
        select(curve, "cap", cap=100, final_step=0)
    with pytest.raises(ValueError, match="no evaluation between the final"):
        select(curve, "cap", cap=1000, final_step=5000)


def test_projection_is_what_the_clamped_model_samples():
    torch.manual_seed(0)
    inner = GaussianGammaModel(3, 1, hidden_sizes=(8,))
    model = ClampedGammaModel(inner, low=-torch.ones(3) * 0.5, high=torch.ones(3) * 0.5,
                              angle_pairs=[(0, 1)])  # fmt: skip
    obs, act = torch.randn(4, 3), torch.randn(4, 1)
    torch.manual_seed(1)
    raw = inner.sample(obs, act, num_samples=6)
    torch.manual_seed(1)
    assert torch.equal(model.sample(obs, act, num_samples=6), model.project(raw))
    projected = model.project(torch.tensor([[3.0, 4.0, 9.0]]))
    assert torch.allclose(projected, torch.tensor([[0.5, 0.5, 0.5]]))  # (0.6, 0.8) then the box
    inside = torch.tensor([[0.0, 0.0, 0.2]])  # the circle's norm guard leaves (0, 0) at 0
    assert torch.equal(model.project(inside), inside)


@pytest.mark.slow
def test_curves_smoke_writes_every_table_and_resumes(tmp_path, one_ray_instance):
    from benchmarks.prediction import curves

    out = tmp_path / "curves"
    curves.main(["--smoke", "--out", str(out), "--workers", "1"])
    rows = list(csv.DictReader(open(out / "curves.csv")))
    assert {r["model"] for r in rows} == {"fm_td2", "flow_mle"}
    assert [int(r["step"]) for r in rows if r["model"] == "fm_td2"] == [4, 8, 12]
    for key in ("val_emd", "test_emd", "val_goal_rel", "test_goal_rel_clamped", "test_goal_level"):
        assert all(float(r[key]) >= 0 for r in rows)
    rules = list(csv.DictReader(open(out / "rules.csv")))
    # every rule × projection × cap (fm: the cap 8 and its curve's end 12; flow: 8)
    assert len(rules) == len(RULES) * 2 * 3
    for r in rules:
        assert int(r["kept_step"]) <= int(r["stop_step"]) <= int(r["cap"])
    critics = list(csv.DictReader(open(out / "critics.csv")))
    assert {r["critic_tau"] for r in critics} == {"0.05"}  # the smoke protocol's one rate
    cell = json.loads((out / "cells" / "pendulum_critics_tau0.05.json").read_text())
    fm_seconds = [float(r["seconds"]) for r in rows if r["model"] == "fm_td2"][-1]
    most = max(int(fm_seconds / (cell["critics"] * cell["seconds_per_update"])), 2)
    assert [p["updates_each"] for p in cell["points"]] == [most // 2, most]
    assert cell["critics"] == 4  # the env reward and the smoke protocol's 3 goals
    assert (out / "curves.png").stat().st_size > 0
    stamp = (out / "cells" / "pendulum_fm_td2.json").stat().st_mtime_ns
    curves.main(["--smoke", "--out", str(out), "--workers", "1"])  # resumes: nothing again
    assert (out / "cells" / "pendulum_fm_td2.json").stat().st_mtime_ns == stamp
    assert list(csv.DictReader(open(out / "rules.csv"))) == rules


def test_validation_goals_must_not_be_the_held_out_ones():
    from benchmarks.prediction import curves

    with pytest.raises(SystemExit):
        curves.parse_args(["--val-goal-seed", "0", "--goal-seed", "0"])
