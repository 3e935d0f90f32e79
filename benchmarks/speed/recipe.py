"""The SAC and SAC + γ-MVE recipes' training loops side by side: frames/s and where time goes.

One process, one torch thread, the recipe's own parts (``torchrl_gamma.recipes.builders.build_parts``,
``update``) on Pendulum, γ-MVE targets on (past the TD(0) warm-up), for the control
benchmark's methods named by ``--recipes`` (:mod:`benchmarks.control.methods`: ``sac``, the
recipe's default ``gmve``, the paper's setting ``gmve_paper``, the 2-step flow-matching
``gmve_fm2``). Each "round" is what the recipe does per collector batch: collect
``frames_per_batch`` frames with the current actor, extend the replay buffer, run one update per
frame, log. Rounds of the two recipes alternate, so machine drift hits both alike; every table
is a ratio measured in this run. Printed and written as CSV (``--out``):

* ``recipes.csv``: frames/s of each recipe, eager and ``compile=true``, and their ratios to
  SAC's in the same mode;
  compilation time (cold inductor cache unless ``--warm-cache``) and dynamo's graph count
  after warm-up and at the end (equal: no recompiles).
* ``phases.csv``: milliseconds per frame in each phase (collection, replay sampling, γ-model
  step, reward model, γ-MVE estimator, SAC forward without the estimator, SAC optimiser,
  target updates, logging, and the rest of the update: SAC backward and bookkeeping).
* ``estimator.csv``: one SAC update with γ-MVE targets at H = 1, M = 1 and M = 8, against the
  same update with TD(0) targets (interleaved medians).
* ``flow_bound.csv``: the flow γ-model's sampling and training step against their
  matmul-bound time — FLOPs of the conditioner MLPs (and the actor pass of the step), and
  this machine's measured matmul time at exactly those shapes.

    python -m benchmarks.speed.recipe --out docs/results/speed   # docs/results/speed.md
    python -m benchmarks.speed.recipe --no-compile                # eager only (~1 min)
    python -m benchmarks.speed.recipe --smoke                     # tiny sizes (tests)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.recipe_config import recipe_config
from benchmarks.common.timing import interleaved_ms
from benchmarks.control.methods import PAPER
from benchmarks.control.runs import ALL_METHODS

os.environ.setdefault("RL_WARNINGS", "False")

# The recipes of the throughput table: control methods (their overrides), SAC first
RECIPES = ["sac", "gmve", "gmve_paper", "gmve_fm2"]
# The estimator and flow tables' γ-MVE: the paper's value with one sample per target, on the
# spline flow; --smoke shrinks everything.
MEASURED = PAPER
SMOKE = [
    "network.hidden_sizes=[32,32]",
    "gamma_model.hidden_sizes=[16]",
    "++gamma_model.num_layers=2",  # the flow's couplings (other families ignore it)
    "replay_buffer.batch_size=32",
    "gamma_model.batch_size=32",
    "collector.frames_per_batch=10",
]


def measured(args) -> list[str]:
    """The estimator and flow tables' overrides: :data:`MEASURED`, and with ``--smoke``
    :data:`SMOKE`."""
    return [*MEASURED, *(SMOKE if args.smoke else [])]


def recipe_of(label: str, args) -> tuple[str, list[str]]:
    """The control method ``label``'s recipe config and overrides (with ``--smoke``,
    :data:`SMOKE` after them)."""
    if label not in ALL_METHODS:
        raise SystemExit(
            f"unknown recipe {label!r}; choose from the control methods {sorted(ALL_METHODS)}"
        )
    config, overrides = ALL_METHODS[label]
    return config, [*overrides, *(SMOKE if args.smoke else [])]


class Phases:
    """Wall-clock accumulators, attached by wrapping instance methods."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, obj, name: str, phase: str) -> None:
        fn = getattr(obj, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start

        setattr(obj, name, timed)

    def add(self, phase: str, seconds: float) -> None:
        self.seconds[phase] += seconds


class Recipe:
    """One recipe's parts, replay buffer, collector and logger, instrumented by phase."""

    def __init__(self, label, config_name, overrides, data, compile_backend=None):
        import torch
        from torchrl.data import LazyTensorStorage, ReplayBuffer
        from torchrl.record.loggers import get_logger

        from recipes.sac_gmve import update
        from torchrl_gamma.envs import make_env
        from torchrl_gamma.recipes.builders import build_parts
        from torchrl_gamma.recipes.collectors import make_collector
        from torchrl_gamma.recipes.compile import compile_parts

        self.cfg = cfg = recipe_config(config_name, overrides)
        self.label, self.update = label, update
        torch.manual_seed(0)
        env = make_env(cfg.env.name, seed=0)
        self.parts = parts = build_parts(cfg, env, torch.device("cpu"))
        self.buffer = ReplayBuffer(
            storage=LazyTensorStorage(cfg.replay_buffer.size),
            batch_size=cfg.replay_buffer.batch_size,
        )
        self.buffer.extend(data.clone())  # the same replay data for every recipe
        if parts.gamma_loss is not None:
            parts.gamma_loss.fit_normalization(data["observation"])
            parts.counters["gamma_updates"] = cfg.gmve.warmup_updates + 1  # γ-MVE targets on
        self.compile_s = 0.0
        if compile_backend is not None:
            compile_parts(parts, backend=compile_backend)
        self.collector = make_collector(
            cfg.env.name, 1, parts.actor, frames_per_batch=cfg.collector.frames_per_batch,
            total_frames=10**9, init_random_frames=0, device="cpu",
        )  # fmt: skip
        self.batches = iter(self.collector)
        self.logger = get_logger(
            "csv", logger_name=tempfile.mkdtemp(prefix="recipe_speed_"), experiment_name=str(label)
        )
        self.phases = Phases()
        self._instrument()
        self.frames = 0
        self.wall = 0.0

    def _instrument(self) -> None:
        p, ph = self.parts, self.phases
        ph.wrap(self.buffer, "sample", "replay sampling")
        if p.gamma_trainer is not None:
            ph.wrap(p.gamma_trainer, "step", "γ-model step")
            ph.wrap(p.sac_loss.value_estimator, "value_estimate", "γ-MVE estimator")
        if p.reward_loss is not None:
            ph.wrap(p.reward_loss, "forward", "reward model (forward)")
        ph.wrap(p.sac_loss, "forward", "SAC forward (incl. estimator)")
        ph.wrap(p.sac_optimizer, "step", "SAC optimiser")
        ph.wrap(p.sac_target_updater, "step", "target updates")
        ph.wrap(p.guard, "watch_losses", "non-finite guard")  # per update: no host sync
        ph.wrap(p.guard, "check", "non-finite guard")  # per round, as the recipe's loop does

    def round(self) -> float:
        """One collector batch and its updates; returns its wall time (s)."""
        start = time.perf_counter()
        data = next(self.batches).reshape(-1)
        self.phases.add("collection", time.perf_counter() - start)
        self.buffer.extend(data)
        n = data.numel()
        t_updates = time.perf_counter()
        for i in range(n):
            metrics = self.update(self.parts, self.buffer, self.cfg, with_metrics=i == n - 1)
        self.parts.guard.check()
        self.phases.add("update (total)", time.perf_counter() - t_updates)
        t_log = time.perf_counter()
        for key, value in metrics.items():
            self.logger.log_scalar(key, value, step=self.frames)
        self.phases.add("logging", time.perf_counter() - t_log)
        self.collector.update_policy_weights_()
        wall = time.perf_counter() - start
        self.frames += n
        self.wall += wall
        return wall

    def reset_counts(self) -> None:
        self.phases.seconds.clear()
        self.frames, self.wall = 0, 0.0

    def phase_ms_per_frame(self) -> dict[str, float]:
        s = dict(self.phases.seconds)
        sac_fwd = s.pop("SAC forward (incl. estimator)", 0.0)
        est = s.get("γ-MVE estimator", 0.0)
        s["SAC forward (excl. estimator)"] = sac_fwd - est
        inside = sum(
            s.get(k, 0.0)
            for k in (
                "replay sampling",
                "γ-model step",
                "reward model (forward)",
                "γ-MVE estimator",
                "SAC forward (excl. estimator)",
                "SAC optimiser",
                "target updates",
                "non-finite guard",
            )
        )
        s["SAC backward and the rest of the update"] = s.pop("update (total)") - inside
        return {k: 1e3 * v / max(self.frames, 1) for k, v in s.items()}

    def close(self) -> None:
        self.collector.shutdown()


def graph_count() -> int:
    import torch._dynamo.utils as du

    return int(du.counters["stats"]["unique_graphs"])


def recipe_comparison(data, args, modes) -> tuple[list, list]:
    """Rounds of every (recipe, mode) alternating; returns the recipes rows and phase rows."""
    if args.recipes[0] != "sac":
        raise SystemExit(f"--recipes must start with sac (the ratios' base), got {args.recipes}")
    recipes = []
    for mode in modes:
        backend = None if mode == "eager" else "inductor"
        recipes += [
            Recipe((label, mode), *recipe_of(label, args), data, backend) for label in args.recipes
        ]
    for r in recipes:  # warm-up round: compilation happens here
        start = time.perf_counter()
        r.round()
        warm = time.perf_counter() - start
        r.reset_counts()
        r.round()  # a steady round, to subtract from the warm-up
        r.compile_s = max(0.0, warm - r.wall) if r.label[1] != "eager" else 0.0
    for r in recipes:  # a second pass: every recipe has run after every other one
        r.round()
        r.reset_counts()
    graphs_after_warmup = graph_count()
    for _ in range(args.rounds):
        for r in recipes:
            r.round()
    graphs_end = graph_count()
    rows, phase_rows = [], []
    fps = {r.label: r.frames / r.wall for r in recipes}
    for r in recipes:
        name, mode = r.label
        rows.append(
            {
                "recipe": name,
                "mode": mode,
                "frames": r.frames,
                "frames_per_s": round(fps[r.label], 2),
                "ms_per_frame": round(1e3 * r.wall / r.frames, 3),
                "ratio_to_sac": round(fps[r.label] / fps[("sac", mode)], 3),
                "speedup_vs_eager": round(fps[r.label] / fps[(name, "eager")], 3),
                "compile_s": round(r.compile_s, 1),
                "graphs_after_warmup": graphs_after_warmup,
                "graphs_end": graphs_end,
            }
        )
        for phase, ms in sorted(r.phase_ms_per_frame().items()):
            phase_rows.append(
                {"recipe": name, "mode": mode, "phase": phase, "ms_per_frame": round(ms, 3)}
            )
        r.close()
    return rows, phase_rows


def estimator_costs(data, args, modes) -> list[dict]:
    """SAC update with TD(0) vs γ-MVE (H = 1) targets at M = 1 and M = 8, eager and as
    ``compile=true`` compiles it, all interleaved."""
    extra = measured(args)
    fns = {}
    for mode in modes:
        for m in (1, 8):
            backend = None if mode == "eager" else "inductor"  # as compile=true
            r = Recipe(f"M={m}", "sac_gmve", [*extra, f"gmve.num_samples={m}"], data, backend)
            batch, p = r.buffer.sample(), r.parts
            est = p.sac_loss.value_estimator

            def step(p=p, batch=batch, est=est, h=1):
                est.horizon = h
                out = p.sac_loss(batch)
                p.sac_optimizer.zero_grad(set_to_none=True)
                (out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]).backward()
                p.sac_optimizer.step()
                p.sac_target_updater.step()

            if m == 1:
                fns[("TD(0)", mode)] = lambda step=step: step(h=0)
            fns[(f"γ-MVE H=1 M={m}", mode)] = step
            r.close()
    kw = dict(rounds=1, repeats=2, warmup=2) if args.smoke else dict(rounds=3, repeats=10)
    t = interleaved_ms(fns, **kw)
    return [
        {
            "update": name,
            "mode": mode,
            "ms": round(v, 2),
            "ratio_to_td0": round(v / t[("TD(0)", mode)], 2),
            "ratio_to_eager": round(v / t[(name, "eager")], 2),
        }
        for (name, mode), v in t.items()
    ]


def flow_bound(data, args, modes) -> list[dict]:
    """The flow γ-model's sampling and training step against their matmul-bound time."""
    import torch
    from torch.nn import functional as F

    extra = measured(args)
    fns, recipes = {}, []
    for mode in modes:
        r = Recipe("flow", "sac_gmve", extra, data)
        recipes.append(r)
        model, trainer = r.parts.gamma_loss.gamma_model, r.parts.gamma_trainer
        batch = r.buffer.sample(r.cfg.gamma_model.batch_size)
        if mode != "eager":
            model.compile_kernels()

        def sample(model=model, obs=batch["observation"], act=batch["action"]):
            with torch.no_grad():
                model.sample(obs, act)

        fns[("flow sample", mode)] = sample
        fns[("flow training step (mle)", mode)] = lambda trainer=trainer, b=batch: trainer.step(b)
    r = recipes[0]
    batch_size = r.cfg.gamma_model.batch_size
    model = r.parts.gamma_loss.gamma_model
    # the matmuls: every Linear of the coupling conditioners, and the actor's (a' ~ π(s'))
    flow_linears = [m for m in model.transform.modules() if isinstance(m, torch.nn.Linear)]
    actor_linears = [m for m in r.parts.actor.modules() if isinstance(m, torch.nn.Linear)]

    def shapes(linears):
        return [(batch_size, m.in_features, m.out_features) for m in linears]

    def flops(sh):
        return sum(2 * b * i * o for b, i, o in sh)

    for b, i, o in set(shapes(flow_linears) + shapes(actor_linears)):
        x, w, bias, g = torch.randn(b, i), torch.randn(o, i), torch.randn(o), torch.randn(b, o)
        fns[(b, i, o, "fwd")] = lambda x=x, w=w, bias=bias: F.linear(x, w, bias)
        fns[(b, i, o, "grad_in")] = lambda g=g, w=w: g @ w
        fns[(b, i, o, "grad_w")] = lambda g=g, x=x: g.t() @ x
    kw = dict(rounds=1, repeats=3, warmup=2) if args.smoke else dict(rounds=3, repeats=20)
    t = interleaved_ms(fns, **kw)

    def mm_ms(sh, kinds):
        return sum(t[(b, i, o, k)] for b, i, o in sh for k in kinds)

    sample_bound = mm_ms(shapes(flow_linears), ["fwd"])
    # step (mle): a' ~ π(s') + target sample (inverse, no grad) + log-prob forward + backward
    step_bound = (
        mm_ms(shapes(actor_linears), ["fwd"])
        + sample_bound
        + mm_ms(shapes(flow_linears), ["fwd", "grad_in", "grad_w"])
    )
    f_sample = flops(shapes(flow_linears))
    cost = {
        "flow sample": (f_sample, sample_bound),
        "flow training step (mle)": (flops(shapes(actor_linears)) + 4 * f_sample, step_bound),
    }
    for r in recipes:
        r.close()
    return [
        {
            "what": what,
            "mode": mode,
            "batch": batch_size,
            "mflop": round(cost[what][0] / 1e6, 1),
            "ms": round(t[(what, mode)], 3),
            "matmul_bound_ms": round(cost[what][1], 3),
            "ratio_to_bound": round(t[(what, mode)] / cost[what][1], 2),
        }
        for mode in modes
        for what in cost
    ]


def replay_data(frames: int):
    """Seeded random-action Pendulum frames from a TorchRL collector (the keys the recipe's
    collector writes): the replay data every recipe starts from."""
    import torch
    from torchrl.collectors import Collector

    from torchrl_gamma.envs import make_env

    torch.manual_seed(0)
    collector = Collector(
        make_env("pendulum", seed=0), None, frames_per_batch=frames, total_frames=frames
    )
    data = next(iter(collector)).reshape(-1)
    collector.shutdown()
    return data


def print_table(title: str, rows: list[dict]) -> None:
    print(f"\n{title}")
    keys = list(rows[0])
    widths = [max(len(k), *(len(str(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths, strict=True)))
    for row in rows:
        print("  ".join(str(row[k]).ljust(w) for k, w in zip(keys, widths, strict=True)))


def main(argv=None) -> None:
    # the defaults are the measurement of docs/results/speed.md
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="tiny sizes (CI)")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per recipe")
    parser.add_argument(
        "--recipes", default=",".join(RECIPES),
        help="comma list of control methods, sac first (benchmarks/control/methods.py)",
    )  # fmt: skip
    parser.add_argument("--no-compile", action="store_true", help="eager only")
    parser.add_argument("--warm-cache", action="store_true", help="reuse the inductor cache")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "speed")
    args = parser.parse_args(argv)
    args.recipes = args.recipes.split(",")
    if not args.warm_cache:  # time a cold compilation, as a fresh machine sees it
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="inductor_")
    import torch

    torch.set_num_threads(1)
    data = replay_data(300 if args.smoke else 2000)
    modes = ["eager"] if args.no_compile else ["eager", "compiled"]
    tables = {}
    tables["recipes"], tables["phases"] = recipe_comparison(data, args, modes)
    tables["estimator"] = estimator_costs(data, args, modes)
    tables["flow_bound"] = flow_bound(data, args, modes)
    titles = {
        "recipes": "Recipe frames/s (γ-MVE targets on; ratio_to_sac: same mode)",
        "phases": "Milliseconds per frame by phase",
        "estimator": "SAC update with γ-MVE targets vs TD(0) (interleaved medians)",
        "flow_bound": "Flow γ-model against its matmul-bound time (same shapes, this machine)",
    }
    for name, rows in tables.items():
        print_table(titles[name], rows)
        write_csv(args.out / f"{name}.csv", rows)
    config = dict(vars(args), modes=modes, overrides=measured(args),
                  recipe_overrides={label: recipe_of(label, args) for label in args.recipes})  # fmt: skip
    write_meta(args.out, module="benchmarks.speed.recipe", argv=argv, protocol=None, config=config)
    print(f"\nthreads 1; CSVs and meta.json in {args.out}")


if __name__ == "__main__":
    main()
