"""Each benchmark script runs end to end in its tiny smoke mode and prints its table."""

import csv
import importlib
import json
import re
import shutil

import pytest

from benchmarks.control import compare
from benchmarks.control.correction import main as correction
from benchmarks.prediction.quality import main as prediction


def check_meta(out, module, protocol, **config):
    """``out/meta.json`` names the command, a commit, the protocol and the resolved config."""
    meta = json.loads((out / "meta.json").read_text())
    assert meta["command"].startswith(f"python -m {module}")
    assert re.fullmatch(r"[0-9a-f]{40}|unknown", meta["commit"])
    assert meta["protocol"] == protocol
    for key, value in config.items():
        assert meta["config"][key] == value, key
    return meta


@pytest.mark.parametrize(
    "module,expect",
    [
        ("generators", "ratio ours/nflows"),
        ("losses", "x SAC time"),
        ("gmve", "x TD(0)"),
        ("flow_matching", "midpoint err"),
        ("gpi", "x SAC actor"),
    ],
)
def test_benchmark_smoke(module, expect, capsys):
    importlib.import_module(f"benchmarks.speed.{module}").main(["--smoke"])
    out = capsys.readouterr().out
    assert expect in out


def test_recipe_speed_smoke_writes_every_table(tmp_path, capsys):
    """Both recipes' rounds, the phase breakdown, the estimator and flow tables, as CSVs."""
    from benchmarks.speed import recipe

    argv = ["--smoke", "--no-compile", "--rounds", "1", "--recipes", "sac,gmve,gmve_fm2"]
    recipe.main([*argv, "--out", str(tmp_path)])
    assert "Milliseconds per frame by phase" in capsys.readouterr().out
    meta = check_meta(tmp_path, "benchmarks.speed.recipe", None, modes=["eager"])
    fm2 = meta["config"]["recipe_overrides"]["gmve_fm2"]  # what each row ran with
    assert fm2[0] == "sac_gmve" and "gamma_model=flow_matching" in fm2[1]
    tables = {p.stem: p.read_text().splitlines() for p in tmp_path.glob("*.csv")}
    assert sorted(tables) == ["estimator", "flow_bound", "phases", "recipes"]
    assert [r.split(",")[:2] for r in tables["recipes"][1:]] == [
        ["sac", "eager"],
        ["gmve", "eager"],
        ["gmve_fm2", "eager"],
    ]
    phases = {r.split(",")[2] for r in tables["phases"][1:] if r.startswith("gmve")}
    assert {"γ-model step", "γ-MVE estimator", "collection", "SAC optimiser"} <= phases
    assert len(tables["estimator"]) == 1 + 3 and len(tables["flow_bound"]) == 1 + 2


@pytest.mark.slow
def test_control_benchmark_smoke_writes_csv_table_and_figure(tmp_path, capsys, one_ray_instance):
    """Two methods x two seeds on 300 frames, through the recipe; then a rerun skips them."""
    compare.main(["--smoke", "--out", str(tmp_path)])
    for name in ("curves.csv", "curves.png", "table.csv", "table.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    meta = check_meta(tmp_path, "benchmarks.control.compare", "smoke", seeds=[0, 1])
    assert meta["config"]["frames"] == {"pendulum": 300}
    gmve = meta["config"]["run_overrides"]["pendulum"]["gmve"]  # what the label ran with
    assert gmve[0] == "config=sac_gmve" and "network.hidden_sizes=[32,32]" in gmve
    rows = (tmp_path / "curves.csv").read_text().splitlines()
    assert rows[0] == "env,method,seed,frames,eval_return,goal"  # today's columns, then new
    assert len(rows) == 1 + 2 * 2 * 3  # 2 methods x 2 seeds x evaluations at 100, 200, 300
    table = (tmp_path / "table.md").read_text()
    assert "| pendulum | sac | 2 |" in table and "| pendulum | gmve | 2 |" in table
    runs = list(csv.DictReader(open(tmp_path / "runs.csv")))  # every run's wall time
    assert [(r["method"], r["seed"], r["frames"]) for r in runs] == [
        (m, s, "300") for m in ("sac", "gmve") for s in "01"
    ]
    table_rows = list(csv.DictReader(open(tmp_path / "table.csv")))
    for row in table_rows:  # the mean over the runs that were not resumed (all of them here)
        walls = [float(r["wall_time_s"]) for r in runs if r["method"] == row["method"]]
        assert row["wall_s_runs"] == "2"
        assert float(row["wall_s"]) == pytest.approx(sum(walls) / 2)
    # the γ-MVE correction of the finished γ-MVE runs, from their checkpoints
    argv = ["--runs", str(tmp_path / "runs"), "--envs", "pendulum", "--seeds", "0,1"]
    argv += ["--methods", "gmve", "--transitions", "16", "--samples", "4"]
    correction([*argv, "--out", str(tmp_path / "correction")])
    check_meta(tmp_path / "correction", "benchmarks.control.correction", None, samples=4)
    rows = list(csv.DictReader(open(tmp_path / "correction" / "correction.csv")))
    assert [(r["seed"], r["frames"]) for r in rows] == [("0", "300"), ("1", "300")]
    for r in rows:
        assert 0 <= float(r["negative"]) <= 1 and 0 <= float(r["beta_m4"]) <= 1
        assert float(r["abs_correction"]) >= abs(float(r["correction"])) > 0
        assert float(r["standard_error"]) > 0
    with pytest.raises(SystemExit, match="not a γ-MVE run"):
        correction([*argv[:6], "--methods", "sac", *argv[8:], "--out", str(tmp_path / "c")])
    summary = tmp_path / "runs" / "pendulum" / "sac" / "seed0" / "summary.json"
    stamp = summary.stat().st_mtime_ns
    compare.main(["--smoke", "--out", str(tmp_path)])  # resumable: nothing to redo
    assert summary.stat().st_mtime_ns == stamp
    # a finished run is never reused under a smaller budget (two protocols in one table)
    with pytest.raises(SystemExit, match=r"finished under other overrides .*total_frames=200"):
        compare.main(["--smoke", "--frames", "200", "--out", str(tmp_path)])
    assert summary.stat().st_mtime_ns == stamp
    # ... and a larger one for one env extends it from its checkpoint, evaluations kept
    before = (summary.parent / "curve.csv").read_text().splitlines()
    argv = ["--smoke", "--methods", "sac", "--seeds", "0"]
    compare.main([*argv, "--frames", "pendulum=400", "--out", str(tmp_path)])
    after = (summary.parent / "curve.csv").read_text().splitlines()
    assert after[: len(before)] == before and after[-1].startswith("400,")
    extended = json.loads(summary.read_text())
    assert (extended["frames"], extended["resumed_from_frames"]) == (400, 300)
    # ... and where the checkpoint is gone (a fresh clone: they are not committed), it says so
    # and runs again from frame 0 — the same protocol, all of its evaluations new
    shutil.rmtree(tmp_path / "runs" / "pendulum" / "sac" / "seed1" / "checkpoints")
    capsys.readouterr()
    argv1 = ["--smoke", "--methods", "sac", "--seeds", "1", "--frames", "pendulum=400"]
    compare.main([*argv1, "--out", str(tmp_path)])
    assert "checkpoint is gone" in capsys.readouterr().out
    rerun = json.loads(
        (tmp_path / "runs" / "pendulum" / "sac" / "seed1" / "summary.json").read_text()
    )
    assert (rerun["frames"], rerun["resumed_from_frames"]) == (400, 0)
    with pytest.raises(SystemExit, match="env=N pairs with env in"):
        compare.main([*argv, "--frames", "cartpole=400", "--out", str(tmp_path)])


def test_control_compares_with_the_baseline_on_the_seeds_both_finished(tmp_path):
    """A sweep in progress (SAC seeds 0 and 1, γ-MVE seed 0 only): P(AUC > SAC) and the steps to
    SAC's final return use SAC's seed 0 alone — against both seeds P would be 0.5, not 1."""
    from benchmarks.control.analysis import analyse

    curves = {("sac", 0): [-10.0, -10.0], ("sac", 1): [0.0, 0.0], ("gmve", 0): [-9.0, -5.0]}
    for (method, seed), returns in curves.items():
        run = tmp_path / "runs" / "pendulum" / method / f"seed{seed}"
        run.mkdir(parents=True)
        rows = "".join(f"{f},{r},\n" for f, r in zip((500, 1000), returns, strict=True))
        (run / "curve.csv").write_text("frames,eval_return,eval_terminated\n" + rows)
        summary = dict(frames=1000, wall_time_s=1.0, resumed_from_frames=0)
        (run / "summary.json").write_text(json.dumps(summary))
    table = {r["method"]: r for r in analyse(tmp_path, ["pendulum"], ["sac", "gmve"], [0, 1])}
    assert table["gmve"]["compared_seeds"] == 1 and table["sac"]["compared_seeds"] == 0
    assert table["gmve"]["p_improve"] == 1.0
    # SAC's seed-0 final return (-10) is reached at 500 steps by γ-MVE (-9), by SAC at 500
    assert table["gmve"]["steps_to_base_final"] == 500 and table["gmve"]["frac_base_steps"] == 1.0


def test_control_evidence_protocol_overrides_only_what_an_env_requires(tmp_path):
    """The default protocol, evidence: 10,000 steps, the recipe's own γ-model schedule,
    Reacher's learned reward; the short protocol halves the schedule on the 4,000-step envs."""
    from benchmarks.control.runs import plan_run

    evidence, short = compare.load("evidence"), compare.load("short")
    assert compare.protocol_of([])["name"] == "evidence" == compare.DEFAULT_PROTOCOL
    assert compare.protocol_of(["--evidence"]) == evidence
    assert compare.budgets_of(evidence, ["pendulum", "reacher"], None) == {
        "pendulum": 10_000,
        "reacher": 10_000,
    }
    assert compare.budgets_of(short, ["pendulum", "acrobot"], "acrobot=20000") == {
        "pendulum": 6000,
        "acrobot": 20_000,
    }
    ev = plan_run(evidence, "reacher", "gmve", 0, 10_000, tmp_path)
    assert (ev.config, ev.frames) == ("sac_gmve", 10_000)
    assert [o for o in ev.overrides if o not in evidence["overrides"]] == [
        "gmve.reward=learned",
        "env=reacher",
        "seed=0",
        "collector.total_frames=10000",
        f"run_dir={tmp_path}",
    ]
    halved = plan_run(short, "reacher", "gmve_paper", 0, 4000, tmp_path).overrides
    assert "gmve.warmup_updates=1000" in halved and "gmve.reward=learned" in halved
    assert "gmve.num_samples=1" in halved  # the paper's setting: one sample per target
    sac = plan_run(evidence, "acrobot", "sac", 1, 10_000, tmp_path)
    assert sac.config == "sac"
    assert not any("gamma_model" in o or "warmup" in o for o in sac.overrides)
    # n-step SAC is the SAC recipe with 5-step targets; SAC runs again on seed 0 of each env
    nstep = plan_run(evidence, "acrobot", "nstep", 1, 10_000, tmp_path)
    assert nstep.config == "sac" and "optim.nstep=5" in nstep.overrides
    assert evidence["methods"] == ["sac", "mve", "gmve", "nstep", "gmve_fm2"]
    assert evidence["wall_runs"] == {"sac_wall": [0], "sac_wall2": [0]}
    fm2 = plan_run(evidence, "reacher", "gmve_fm2", 1, 10_000, tmp_path).overrides
    assert {"gamma_model=flow_matching", "gamma_model.num_steps=2", "gmve.num_samples=1"} <= set(
        fm2
    )
    # the extensions are the evidence protocol on one env with a longer budget, for the
    # methods of the 10,000-step sweep they extend
    for name, env, frames in [("evidence_mc30k", "mountaincar", 30_000),
                              ("evidence_acrobot20k", "acrobot", 20_000)]:  # fmt: skip
        longer = compare.load(name)
        assert longer["envs"] == [env] and longer["frames"] == frames
        assert longer["methods"] == ["sac", "mve", "gmve"] and longer["wall_runs"] == {}
        own = ("envs", "frames", "name", "description", "methods", "wall_runs")
        assert {k: v for k, v in longer.items() if k not in own} == {
            k: v for k, v in evidence.items() if k not in own
        }
    # the ceiling and γ-MVE on n-step windows: the evidence protocol's budget and overrides;
    # the ceiling and gmve_nstep read the evidence sweep's references (same overrides, so their
    # runs are reused)
    ceiling, select = compare.load("oracle_ceiling"), compare.load("gmve_nstep_select")
    both = compare.load("gmve_nstep")
    for p in (ceiling, select, both):
        assert {k: v for k, v in p.items() if k not in (*own, "seeds")} == {
            k: v for k, v in evidence.items() if k not in (*own, "seeds")
        }
    assert ceiling["envs"] == ["mountaincar", "acrobot"] and ceiling["seeds"] == [0, 1, 2, 3, 4]
    assert ceiling["wall_runs"] == {"sac_wall": [0], "sac_wall3": [0]}
    for method in ("sac", "gmve", "nstep"):
        assert (
            plan_run(ceiling, "acrobot", method, 3, 10_000, tmp_path).overrides
            == plan_run(evidence, "acrobot", method, 3, 10_000, tmp_path).overrides
        )
    for method, paper_target in [("gmve_default_oracle", False), ("gmve_paper_oracle", True)]:
        oracle = plan_run(ceiling, "mountaincar", method, 0, 10_000, tmp_path)
        assert oracle.config == "sac_gmve" and "gamma_model=simulator" in oracle.overrides
        assert ("gmve.horizon_weighting=last" in oracle.overrides) == paper_target
    assert select["methods"] == ["sac", "nstep", "gmve_nstep3", "gmve_nstep5"] and select[
        "seeds"
    ] == [0, 1]
    n3 = plan_run(select, "pendulum", "gmve_nstep3", 0, 10_000, tmp_path)
    assert n3.config == "sac_gmve" and "optim.nstep=3" in n3.overrides
    assert both["envs"] == evidence["envs"] and both["seeds"] == evidence["seeds"]
    assert both["methods"] == ["sac", "gmve", "nstep", "gmve_nstep"]
    assert both["wall_runs"] == {"sac_wall": [0], "sac_wall5": [0]}
    # the chosen n; the same overrides as the selection's label, so its runs are that label's
    chosen = plan_run(both, "mountaincar", "gmve_nstep", 2, 10_000, tmp_path)
    assert chosen.config == "sac_gmve" and chosen.overrides[5] == "optim.nstep=3"
    assert (
        chosen.overrides
        == plan_run(select, "mountaincar", "gmve_nstep3", 2, 10_000, tmp_path).overrides
    )
    # the levers on Acrobot: the same windows, the paper's target, exact or 2-step flow-matching
    levers = compare.load("gmve_nstep_levers")
    assert levers["envs"] == ["acrobot"] and levers["seeds"] == [0, 1]
    assert levers["wall_runs"] == {"sac_wall": [0], "sac_wall6": [0]}
    for method, model, n in [
        ("gmve_paper_oracle_nstep", "simulator", 3),
        ("gmve_paper_oracle_nstep5", "simulator", 5),
        ("gmve_fm2_nstep", "flow_matching", 3),
        ("gmve_paper_oracle_nstep5_m4", "simulator", 5),
        ("gmve_fm2_nstep5", "flow_matching", 5),
        ("gmve_fm2_nstep5_m4", "flow_matching", 5),
    ]:
        lever = plan_run(levers, "acrobot", method, 0, 10_000, tmp_path).overrides
        samples = 4 if method.endswith("_m4") else 1
        assert {f"gamma_model={model}", f"optim.nstep={n}", "gmve.horizon_weighting=last"} <= set(
            lever
        )
        assert [o for o in lever if o.startswith("gmve.num_samples=")] == [
            f"gmve.num_samples={samples}"
        ]


def test_protocols_name_the_fix_when_they_are_wrong(tmp_path):
    from benchmarks.common.protocols import load_protocol

    with pytest.raises(
        SystemExit, match=r"unknown protocol 'evidense': choose from \[.*'evidence'"
    ):
        compare.protocol_of(["--protocol", "evidense"])
    with pytest.raises(SystemExit, match="name one protocol"):
        compare.protocol_of(["--protocol", "short", "--smoke"])
    (tmp_path / "typo.yaml").write_text("seed: [0]\n")
    with pytest.raises(SystemExit, match=r"typo.yaml: unknown keys \['seed'\]"):
        load_protocol(tmp_path, "typo", ["seeds"])


def test_every_prediction_protocol_and_variant_resolves():
    """Each protocol parses into options; each variant sets training options of a family."""
    from benchmarks.prediction import quality
    from benchmarks.prediction.cells import model_options
    from benchmarks.prediction.models import MODELS, VARIANT_OPTIONS, VARIANTS

    for label, options in VARIANTS.items():
        assert set(options) <= set(VARIANT_OPTIONS) and options["model"] in MODELS, label
    default = quality.parser_for(quality.protocol_of([])).parse_args([])
    assert (default.protocol, default.gammas, default.steps, default.starts) == (
        "converged", "0.95,0.99", 10_000, 32,
    )  # fmt: skip
    assert default.converge and default.floor and default.models == "flow_mle@g,fm_td2@w256x3m2g"
    assert (default.compose_from, default.save_models, default.monitor) == (0.95, True, "emd")
    field = model_options(default, "fm_td2@w256x3m2g")
    assert (field.family, field.fm_hidden, field.fm_steps, field.steps) == (
        "fm_td2", "256,256,256", 2, 10_000,
    )  # fmt: skip
    assert (field.monitor, field.support) == ("goal_rel", True)
    plain = model_options(default, "fm_td2@w256x3m2")  # the EMD rule, as the older tables
    assert (plain.monitor, plain.support) == ("emd", False)
    long = quality.parser_for(quality.protocol_of(["--protocol", "converged_long"]))
    long = model_options(long.parse_args([]), "fm_td2@w256x3m2s20k")
    assert (long.envs, long.steps, long.curriculum_steps, long.floor) == (
        "pendulum", 20_000, 2500, False,
    )  # fmt: skip
    across = quality.parser_for(quality.protocol_of(["--protocol", "across_gamma"]))
    across = across.parse_args(["--steps", "3000"])  # a flag overrides the protocol
    assert (across.gammas, across.steps, across.starts, across.converge) == (
        "0.5,0.9,0.95,0.99", 3000, 8, False,
    )  # fmt: skip


@pytest.mark.slow
def test_collector_speed_smoke_times_the_ray_collector_beside_the_local_one(tmp_path):
    from benchmarks.infra import collector_speed

    collector_speed.main(["--smoke", "--out", str(tmp_path)])
    check_meta(tmp_path, "benchmarks.infra.collector_speed", None, frames=60)
    rows = (tmp_path / "collector_speed.csv").read_text().splitlines()
    assert rows[0].startswith("env,collector,frames_per_s,ratio_to_first,startup_s")
    assert [r.split(",")[1] for r in rows[1:]] == ["local x1", "ray x1"]
    assert all(float(r.split(",")[2]) > 0 for r in rows[1:])


@pytest.mark.slow
def test_sweep_overhead_smoke_runs_both_runners(tmp_path, capsys):
    from benchmarks.infra import sweep_overhead

    sweep_overhead.main(["--smoke", "--out", str(tmp_path)])
    meta = check_meta(tmp_path, "benchmarks.infra.sweep_overhead", None, runs=1, frames=200)
    assert meta["config"]["protocol"] == "smoke"  # the control protocol its runs follow
    header, row = (tmp_path / "sweep_overhead.csv").read_text().splitlines()
    values = dict(zip(header.split(","), row.split(","), strict=True))
    assert float(values["pool_s"]) > 0 and float(values["ray_s"]) > 0
    assert "overhead" in capsys.readouterr().out


@pytest.mark.slow
def test_prediction_benchmark_smoke_with_a_loaded_model(tmp_path, one_ray_instance):
    """Tiny run: trains a policy, ground truth, two γ-model families, plus any saved
    GammaModelModule given by --load; writes per-start and summary CSVs and the figures."""
    import csv

    import torch

    from torchrl_gamma import GaussianGammaModel

    torch.save(GaussianGammaModel(3, 1, hidden_sizes=(8,)), tmp_path / "gauss.pt")
    argv = ["--smoke", "--out", str(tmp_path / "out")]
    load = ["--load", f"gauss={tmp_path / 'gauss.pt'}", "--floor"]
    prediction([*argv, *load])
    out = tmp_path / "out"
    meta = check_meta(out, "benchmarks.prediction.quality", "smoke", steps=10, floor=True)
    assert meta["config"]["model_config"]["gan"]["objective"] == "gan"
    assert meta["config"]["model_config"]["gauss"] == {"loaded": str(tmp_path / "gauss.pt")}
    for name in ("samples_pendulum.png", "value_map_pendulum.png", "metrics_vs_gamma.png"):
        assert (out / name).stat().st_size > 0, name
    summary = list(csv.DictReader(open(out / "summary.csv")))
    assert {(r["gamma"], r["model"]) for r in summary} == {
        (g, m) for g in ("0.5", "0.9") for m in ("flow_mle", "gan", "gauss", "monte_carlo")
    }
    nll = {r["model"]: float(r["nll"]) for r in summary}
    assert nll["gan"] != nll["gan"] and abs(nll["flow_mle"]) < 1e3  # NaN: no density
    assert all(float(r["emd"]) > 0 and float(r["value_mse"]) >= 0 for r in summary)
    per_start = list(csv.DictReader(open(out / "metrics.csv")))
    assert len(per_start) == 2 * 4 * 2  # γ x (models + the --floor set) x starts
    floor_files = list((out / "ground_truth").glob("pendulum_*_s1.npy"))  # its own MC set
    assert len(floor_files) == 2, floor_files
    assert "(EMD − floor) ÷ flow_mle" in (out / "summary_detail.md").read_text()
    _effective_gamma_of_the_smoke_run(out, tmp_path / "horizon", per_start)
    assert (out / "ground_truth").is_dir() and any((out / "ground_truth").iterdir())
    # a second run (the flow-matching model) joins the first one's numbers with --merge
    (tmp_path / "first.csv").write_text((out / "metrics.csv").read_text())
    # ... trained to convergence with the new options, and saved
    converge = ["--converge", "--save-models", "--tau-end", "0.01", "--curriculum-steps", "2"]
    fm = ["--fm-steps", "2", "--fm-method", "euler", "--fm-frequencies", "0", "--tag", "@e2"]
    prediction(
        [*argv, "--models", "fm_td2", *converge, *fm, "--merge", str(tmp_path / "first.csv")]
    )
    meta = json.loads((out / "meta.json").read_text())  # the second command, the first kept
    assert "--merge" in meta["command"] and "--load" in meta["earlier"][0]["command"]
    summary = list(csv.DictReader(open(out / "summary.csv")))
    assert {r["model"] for r in summary} == {"flow_mle", "gan", "gauss", "monte_carlo", "fm_td2@e2"}
    curve = list(csv.DictReader(open(out / "curves.csv")))
    assert {(r["gamma"], r["model"]) for r in curve} == {("0.5", "fm_td2@e2"), ("0.9", "fm_td2@e2")}
    assert [int(r["step"]) for r in curve if r["gamma"] == "0.9"] == [4, 8, 10]  # smoke: 10
    for r in curve:  # the rate of the update before the evaluation: 0.05 → 0.01 geometric
        expected = 0.05 * (0.01 / 0.05) ** ((int(r["step"]) - 1) / 10)
        assert float(r["tau"]) == pytest.approx(expected)
    assert all(float(r["emd"]) > 0 and float(r["value_rel"]) >= 0 for r in curve)
    assert (out / "convergence.png").stat().st_size > 0
    table = (out / "summary_detail.md").read_text()
    assert re.search(r"\| pendulum \| 0.9 \| fm_td2@e2 \| [\d.]+ \| .+ \| (4|8|10) / 10 \|", table)
    fm_rows = [r for r in summary if r["model"] == "fm_td2@e2"]
    assert all(int(float(r["stop_steps"])) == 10 for r in fm_rows)
    saved = torch.load(out / "models" / "pendulum_g0.9_fm_td2@e2.pt", weights_only=False)
    assert (saved.num_steps, saved.method, saved.num_frequencies) == (2, "euler", 0)
    _saved_model_drives_gamma_mve(saved)
    # merge-only: two runs' metrics into one summary, checked against each other
    rows = list(csv.DictReader(open(out / "metrics.csv")))

    def write(name, keep, **change):
        path = tmp_path / name
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows({**r, **change} for r in rows if keep(r))
        return str(path)

    fm = write("fm.csv", lambda r: r["model"] == "fm_td2@e2" and r["gamma"] == "0.9")
    merged_out = tmp_path / "merged"
    only = ["--protocol", "smoke", "--models", "", "--out", str(merged_out)]
    only += ["--merge", str(tmp_path / "first.csv")]
    prediction([*only, "--merge", fm])
    summary = list(csv.DictReader(open(merged_out / "summary.csv")))
    assert {(r["gamma"], r["model"]) for r in summary} == {
        *((g, m) for g in ("0.5", "0.9") for m in ("flow_mle", "gan", "gauss", "monte_carlo")),
        ("0.9", "fm_td2@e2"),
    }
    assert (merged_out / "metrics_vs_gamma.png").stat().st_size > 0
    assert not (merged_out / "curves.csv").exists()  # neither merged file has curves beside it
    # a merged run keeps the validation curves of the run it merges (curves.csv beside it)
    curves_out = tmp_path / "merged_curves"
    argv_curves = ["--models", "", "--no-floor", "--out", str(curves_out)]
    prediction([*argv_curves, "--merge", str(out / "metrics.csv")])
    merged_curve = list(csv.DictReader(open(curves_out / "curves.csv")))
    assert [(r["model"], *map(float, (r["gamma"], r["step"], r["emd"]))) for r in merged_curve] == [
        (r["model"], *map(float, (r["gamma"], r["step"], r["emd"]))) for r in curve
    ]
    assert (curves_out / "convergence.png").stat().st_size > 0
    bad = write("bad.csv", lambda r: r["model"] == "fm_td2@e2", value_mc="12345.0")
    with pytest.raises(SystemExit, match="cannot compare"):
        prediction([*only, "--merge", bad])
    with pytest.raises(SystemExit, match="--tag '../x': use letters"):
        prediction([*only, "--tag", "../x"])  # it becomes part of file names
    half = write("half.csv", lambda r: r["model"] == "gan" and r["gamma"] == "0.5")
    with pytest.raises(SystemExit, match="no \\(env, γ, start\\) in common"):
        prediction([*only[:-1], half, "--merge", fm])


def _saved_model_drives_gamma_mve(model):
    """A γ-model saved by the prediction benchmark plugs into GammaMVEEstimator unchanged."""
    import torch
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    from torchrl_gamma import GammaMVEEstimator, PendulumReward

    est = GammaMVEEstimator(
        gamma_model=model,
        actor_network=TensorDictModule(lambda o: o[..., :1].tanh(), ["observation"], ["action"]),
        value_network=TensorDictModule(
            lambda o: -o.pow(2).sum(-1, keepdim=True), ["observation"], ["state_value"]
        ),
        reward_network=PendulumReward(),
        gamma=0.99,
        model_gamma=0.9,
        horizon=2,
        num_samples=3,
    )
    obs = torch.nn.functional.normalize(torch.randn(6, 2), dim=-1)
    obs = torch.cat([obs, torch.randn(6, 1)], -1)
    td = TensorDict(
        {
            "observation": obs,
            "action": torch.zeros(6, 1),
            "next": {
                "observation": obs,
                "reward": torch.zeros(6, 1),
                "done": torch.zeros(6, 1, dtype=torch.bool),
                "terminated": torch.zeros(6, 1, dtype=torch.bool),
            },
        },
        [6],
    )
    y = est.value_estimate(td)
    assert y.shape == (6, 1) and torch.isfinite(y).all()


def test_prediction_cost_smoke_and_estimated_time_ratio(tmp_path, capsys):
    """Per-update costs of the flow and the flow-matching variants, interleaved; with a
    summary, each timed model's estimated time ratio = per-update ratio × stop-update ratio."""
    from benchmarks.prediction import cost as prediction_cost

    summary = tmp_path / "summary.csv"
    summary.write_text(
        "env,gamma,model,stop_steps\n"
        "pendulum,0.99,flow_mle,7500.0\n"
        "pendulum,0.99,fm_td2@w16x1m4,10000.0\n"
        "pendulum,0.99,gan,7000.0\n"  # not timed here: no row
    )
    prediction_cost.main(["--smoke", "--summary", str(summary), "--out", str(tmp_path)])
    check_meta(tmp_path, "benchmarks.prediction.cost", None, smoke=True)
    costs = list(csv.DictReader(open(tmp_path / "cost.csv")))
    assert [r["model"] for r in costs] == ["flow_mle", "fm_td2@w16x1", "fm_td2@w16x1m4"]
    assert float(costs[0]["per_update_vs_flow"]) == 1.0
    assert all(float(r["ms_per_update"]) > 0 for r in costs)
    times = {
        r["model"]: float(r["est_time_vs_flow"])
        for r in csv.DictReader(open(tmp_path / "time.csv"))
    }
    per_update = float(costs[2]["per_update_vs_flow"])
    assert times == {"flow_mle": 1.0, "fm_td2@w16x1m4": pytest.approx(per_update * 10000 / 7500)}
    assert "time ÷ flow ≈" in capsys.readouterr().out
    # --costs reuses a cost.csv: the same ratios, nothing measured
    again = tmp_path / "again"
    prediction_cost.main(["--costs", str(tmp_path / "cost.csv"), "--summary", str(summary),
                          "--out", str(again)])  # fmt: skip
    assert (again / "time.csv").read_text() == (tmp_path / "time.csv").read_text()


def _effective_gamma_of_the_smoke_run(out, horizon_out, per_start):
    """benchmarks.prediction.horizon on the smoke run's metrics: one row per model with γ_eff on the
    grid and r̄ = (1 − γ) V of the Monte-Carlo values it checked against the metrics'; other
    starts (another seed) are refused."""
    from benchmarks.prediction import horizon as prediction_horizon

    argv = [
        "--metrics", str(out / "metrics.csv"), "--envs", "pendulum", "--gamma", "0.9",
        "--grid", "0.5,0.9", "--starts", "2", "--samples", "32", "--policy-frames", "300",
        "--policy-dir", str(out / "policies" / "{env}"), "--cache", str(out / "ground_truth"),
        "--out", str(horizon_out), "--smoke",
    ]  # fmt: skip
    prediction_horizon.main(argv)
    rows = list(csv.DictReader(open(horizon_out / "horizon.csv")))
    check_meta(horizon_out, "benchmarks.prediction.horizon", None, gamma=0.9)
    assert [r["model"] for r in rows] == ["flow_mle", "gan", "gauss", "monte_carlo"]
    assert all(r["gamma_eff"] in ("0.5", "0.9") for r in rows)
    mc = [float(r["value_mc"]) * 0.1 for r in per_start if r["gamma"] == "0.9"]
    assert float(rows[0]["rbar_mc"]) == pytest.approx(sum(mc) / len(mc), rel=1e-5)
    with pytest.raises(SystemExit, match="differ from"):
        prediction_horizon.main([*argv, "--seed", "1"])
    with pytest.raises(SystemExit, match="must contain the trained --gamma 0.9"):
        prediction_horizon.main([*argv, "--grid", "0.5"])


def test_control_run_finished_meanwhile_by_another_sweep_is_kept_as_it_is(tmp_path):
    """Two sweeps on one --out plan their runs at start; when one reaches a run the other has
    finished since, it returns that run's summary instead of resuming it from its last frame
    (which would rewrite its summary.json). A finished run under other overrides still fails."""
    from benchmarks.control.runs import plan_run, run_one

    run = tmp_path / "runs" / "acrobot" / "sac" / "seed0"
    run.mkdir(parents=True)
    planned = plan_run(compare.load("evidence"), "acrobot", "sac", 0, 2000, run)
    summary = dict(frames=2000, final_eval_return=-41.0, wall_time_s=966.0, resumed_from_frames=0)
    summary.update(env="acrobot", method="sac", seed=0, overrides=list(planned.overrides))
    (run / "summary.json").write_text(json.dumps(summary))
    before = (run / "summary.json").read_text()
    assert run_one(planned) == {**summary, "reused": True}
    assert (run / "summary.json").read_text() == before
    assert sorted(p.name for p in run.iterdir()) == [".lock", "summary.json"]  # nothing trained
    with pytest.raises(SystemExit, match="other overrides"):  # a smaller budget: not this run
        run_one(plan_run(compare.load("evidence"), "acrobot", "sac", 0, 1000, run))
