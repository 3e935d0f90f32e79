"""The prediction benchmark's composed rows (a shorter-discount model composed by Theorem 1 and
scored on the longer cell's ground truth) and its committed policy store."""

import csv

import pytest
import torch

from torchrl_gamma.functional import horizon_for_tail

torch.set_num_threads(1)


@pytest.mark.slow
def test_composed_rows_are_scored_in_the_longer_cells_and_charged_the_source(tmp_path,
                                                                            one_ray_instance):  # fmt: skip
    from benchmarks.prediction import quality

    out = tmp_path / "q"
    quality.main(["--smoke", "--compose-from", "0.5", "--out", str(out), "--workers", "1"])
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    composed = [r for r in rows if r["model"].endswith("@from0.5")]
    assert {(r["model"], r["gamma"]) for r in composed} == {
        ("flow_mle@from0.5", "0.9"), ("gan@from0.5", "0.9")
    }  # fmt: skip
    assert {r["horizon"] for r in composed} == {str(horizon_for_tail(0.5, 0.9, 0.01))}
    assert all(float(r["tail_weight"]) <= 0.01 for r in composed)
    source = {r["model"]: r["train_seconds"] for r in rows if r["gamma"] == "0.5"}
    for r in composed:
        assert r["train_seconds"] == source[r["model"].split("@")[0]]
    assert len(composed) == 2 * 2  # every reported start of the smoke protocol
    assert (out / "models" / "pendulum_g0.5_flow_mle.pt").exists()  # what composition reads


def test_compose_from_must_be_a_shorter_cell(tmp_path):
    from benchmarks.prediction import quality

    with pytest.raises(SystemExit, match="must be one of --gammas"):
        quality.main(["--smoke", "--compose-from", "0.9", "--out", str(tmp_path)])


@pytest.mark.slow
def test_policy_store_is_read_first_and_checks_its_frames(tmp_path):
    from benchmarks.prediction.truth import load_policy

    store = tmp_path / "store"
    actor, data, policy_id = load_policy("pendulum", tmp_path / "train", 300, True, store)
    assert (store / "pendulum.pt").is_file()
    again, data2, id2 = load_policy("pendulum", tmp_path / "nowhere", 300, True, store)
    assert id2 == policy_id and len(data2) == len(data)
    for key in data.keys(True, True):
        assert torch.equal(data[key], data2[key])
    with pytest.raises(ValueError, match="trained for 300 frames, not the 600"):
        load_policy("pendulum", tmp_path / "nowhere", 600, True, store)


def test_goal_monitor_is_zero_for_exact_samples_and_positive_otherwise():
    """``goal_rel`` on the validation starts: the truth's own samples score exactly 0; samples
    of other starts (a wrong model) score > 0."""
    import argparse

    from benchmarks.prediction.cells import scored_model, validation_metrics
    from benchmarks.prediction.models import support_model
    from benchmarks.prediction.truth import EmpiricalOccupancy, prediction_reward
    from benchmarks.transfer.rewards import reward_family
    from torchrl_gamma import ClampedGammaModel
    from torchrl_gamma.envs import make_env

    torch.manual_seed(0)
    env = make_env("pendulum", seed=0)
    data = env.rollout(40)
    actor = _random_actor()
    obs, act = data["observation"][:4], data["action"][:4]
    truth = data["next", "observation"][:32].reshape(4, 8, 3).numpy()
    inputs = dict(actor=actor, val_obs=obs, val_act=act, val_truth=truth)
    goals = reward_family("pendulum", 3, seed=1)
    evaluate = validation_metrics(inputs, prediction_reward("pendulum"), 0.9, 0, goals)
    assert evaluate(EmpiricalOccupancy(truth))["goal_rel"] == 0.0
    assert evaluate(EmpiricalOccupancy(truth[::-1].copy()))["goal_rel"] > 0
    assert "goal_rel" not in validation_metrics(inputs, prediction_reward("pendulum"), 0.9, 0)(
        EmpiricalOccupancy(truth)
    )
    from torchrl_gamma import GaussianGammaModel

    model = GaussianGammaModel(3, 1, hidden_sizes=(8,))
    on = scored_model(model, "pendulum", argparse.Namespace(support=True), data)
    assert isinstance(on, ClampedGammaModel)
    assert torch.equal(on.high, support_model(model, "pendulum", data).high)
    assert scored_model(model, "pendulum", argparse.Namespace(support=False), data) is model


def _random_actor():
    from tensordict.nn import TensorDictModule

    return TensorDictModule(
        lambda o: torch.zeros(*o.shape[:-1], 1), in_keys=["observation"], out_keys=["action"]
    )


def test_goal_monitor_refuses_the_held_out_seed(tmp_path):
    from benchmarks.prediction import quality

    with pytest.raises(SystemExit, match="held-out goals"):
        quality.main(["--smoke", "--monitor", "goal_rel", "--val-goal-seed", "0",
                      "--out", str(tmp_path)])  # fmt: skip


def test_composed_monitor_scores_the_composition_against_the_longer_truth(monkeypatch):
    """``monitor_gamma`` above the cell's γ: the stopping rule's validation metric is computed
    on the longer cell's inputs (its truth) at that discount, of the model composed to it
    (Theorem 1, H from ``--compose-tail``) after the support projection; at or below the
    cell's γ it scores the model itself."""
    import argparse

    from benchmarks.prediction import cells
    from benchmarks.prediction.models import VARIANTS
    from torchrl_gamma import ClampedGammaModel, ComposedGammaModel, GaussianGammaModel
    from torchrl_gamma.envs import make_env

    data = make_env("pendulum", seed=0).rollout(20)
    seen, trained = [], []

    def fake_inputs(env, gamma, args):
        return dict(data=data, actor=_random_actor(), gamma=gamma)

    def fake_metrics(inputs, reward, gamma, seed, goals=None, project=None):
        seen.append((inputs["gamma"], gamma, project))
        return lambda model: {}

    monkeypatch.setattr(cells, "cell_inputs", fake_inputs)
    monkeypatch.setattr(cells, "validation_metrics", fake_metrics)
    monkeypatch.setattr(cells, "train_gamma_model", lambda *a, **k: trained.append(k))
    options = argparse.Namespace(
        family="flow_mle", tiny=True, fm_hidden=None, converge=True, monitor="goal_rel",
        val_goals=2, val_goal_seed=1, support=True, seed=0, eval_every=5, patience=2,
        min_rel=0.02, compose_tail=0.01, fm_steps=2, fm_method="midpoint", fm_frequencies=0,
        steps=10, tau=0.05, curriculum_steps=0, tau_end=None, monitor_gamma=0.99,
    )  # fmt: skip
    assert VARIANTS["flow_mle@c"]["monitor_gamma"] == 0.99
    for cell_gamma in (0.95, 0.99):
        cells.fit_model("pendulum", cell_gamma, options, fake_inputs("pendulum", cell_gamma, None))
    (inputs_gamma, scored_gamma, compose), (direct_inputs, direct_gamma, project) = seen
    assert (inputs_gamma, scored_gamma) == (0.99, 0.99) and (direct_inputs, direct_gamma) == (
        0.99, 0.99
    )  # fmt: skip
    model = GaussianGammaModel(3, 1, hidden_sizes=(8,))
    composed = compose(model)
    assert isinstance(composed, ComposedGammaModel)
    assert composed.horizon == horizon_for_tail(0.95, 0.99, 0.01)
    assert isinstance(composed.base, ClampedGammaModel)  # projected before composing
    assert isinstance(project(model), ClampedGammaModel)  # the 0.99 cell: the model itself
    assert len(trained) == 2 and trained[0]["monitor"] == "goal_rel"
