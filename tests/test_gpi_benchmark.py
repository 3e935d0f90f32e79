"""The GPI benchmark's smoke run: its table, the normalisation, the oracle best base policy,
the resume, and the goal seeds it refuses."""

import csv
import json

import numpy as np
import pytest
import torch

torch.set_num_threads(1)


@pytest.mark.slow
def test_gpi_smoke_writes_the_table_and_resumes(tmp_path, one_ray_instance):
    from benchmarks.transfer import gpi

    out = tmp_path / "gpi"
    gpi.main(["--smoke", "--out", str(out), "--workers", "1"])
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert {"env", "reward", "method", "return", "normalized_return", "episodes"} <= set(rows[0])
    methods = {r["method"] for r in rows}
    assert methods == {"gpi", "gpi_states", "gpi_modes", "gpi_states_modes", "best_base",
                       "random", "sac_per_reward", "base_0", "base_1"}  # fmt: skip
    for k in ("0", "1"):
        per = {r["method"]: r for r in rows if r["reward"] == k}
        record = json.loads((out / "records" / f"pendulum_r{k}.json").read_text())
        bases = {m: np.mean(v["returns"]) for m, v in record.items() if m.startswith("base_")}
        assert float(per["best_base"]["return"]) == pytest.approx(max(bases.values()))
        assert per["best_base"]["best"] == max(bases, key=bases.get)
        low, high = float(per["random"]["return"]), float(per["sac_per_reward"]["return"])
        for r in per.values():
            assert r["episodes"] == "2"
            if high > low:  # random 0, per-reward SAC 1, the rest on that scale
                expected = (float(r["return"]) - low) / (high - low)
                assert float(r["normalized_return"]) == pytest.approx(expected)
            else:
                assert r["normalized_return"] == "nan"
        # the same seeded starts for every method: random's returns are the env's own
        assert len(record["random"]["returns"]) == 2
    summary = list(csv.DictReader(open(out / "summary.csv")))
    for method in ("gpi", "gpi_states", "gpi_modes", "gpi_states_modes"):
        wins = next(s for s in summary if s["method"] == method)["wins_over_best_base"]
        assert 0 <= int(wins) <= 2
    assert (out / "per_reward.png").stat().st_size > 0
    goals = list(csv.DictReader(open(out / "goals.csv")))
    assert [(g["split"], g["index"]) for g in goals] == [
        ("train", "0"), ("train", "1"), ("held_out", "0"), ("held_out", "1")
    ]  # fmt: skip
    held = {g["index"]: g for g in goals if g["split"] == "held_out"}
    assert all(r["goal_x"] == held[r["reward"]]["x"] for r in rows)
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()}
    gpi.main(["--smoke", "--out", str(out), "--workers", "1"])  # resumes: nothing again
    assert {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()} == stamps
    # a variant added later is evaluated alone: the other methods' returns stay as recorded
    before = json.loads((out / "records" / "pendulum_r0.json").read_text())
    for path in (out / "records").glob("pendulum_r*.json"):
        record = json.loads(path.read_text())
        del record["gpi_states"]
        path.write_text(json.dumps(record))
    gpi.main(["--smoke", "--out", str(out), "--workers", "1"])
    after = json.loads((out / "records" / "pendulum_r0.json").read_text())
    # the same seeded episodes: the variant's returns again (its timing anew), the rest kept
    assert {m: v["returns"] for m, v in after.items()} == {
        m: v["returns"] for m, v in before.items()
    }  # fmt: skip
    assert {m: v for m, v in after.items() if m != "gpi_states"} == {
        m: v for m, v in before.items() if m != "gpi_states"
    }  # fmt: skip
    with pytest.raises(SystemExit):
        gpi.parse_args(["--variants", "nope"])


@pytest.mark.parametrize("seed", ["0", "1"])
def test_base_policies_never_train_on_held_out_or_validation_goals(seed):
    from benchmarks.transfer import gpi

    with pytest.raises(SystemExit):
        gpi.parse_args(["--train-goal-seed", seed])


def test_goal_env_pays_the_goal_reward_of_the_state_left():
    from benchmarks.transfer.goal_envs import register_goal_env
    from benchmarks.transfer.rewards import goal_rewards, goals_for
    from torchrl_gamma.envs import make_env

    name = register_goal_env("pendulum", seed=2, index=1, num_goals=4)
    assert register_goal_env("pendulum", seed=2, index=1, num_goals=4) == name  # once
    td = make_env(name, seed=0).rollout(5)
    expected = goal_rewards("pendulum", td["observation"], goals_for("pendulum", 4, 2)[1:2])
    torch.testing.assert_close(td["next", "reward"], expected)
    with pytest.raises(ValueError, match="goal index 4 is not among the 4"):
        register_goal_env("pendulum", seed=2, index=4, num_goals=4)
