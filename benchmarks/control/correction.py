"""What the γ-MVE expansion changes in the target, at the end of training, per env and seed.

For each finished run of :mod:`benchmarks.control.compare` (its run directory, with the
checkpoint the recipe wrote), the recipe's parts are rebuilt and restored, ``--transitions``
transitions are drawn from the run's own replay buffer, and with ``--samples`` γ-model
rollouts per next state the estimator's candidates are computed: V̂_0 (TD(0), V(s') averaged over the rollouts' next
actions) and V̂_H (the γ-MVE expansion). Per transition, the correction

    d̄ = V̂_H - V̂_0,    its standard error s_d / √M,    β = max(0, 1 - (s_d² / M) / d̄²)

(β at M = ``--samples``; ``beta_m4`` recomputes it from the first 4 rollouts, as the
``shrinkage`` weighting sees it in training). Rows of ``correction.csv``: env, method, seed,
the critic's mean V̂_0, the mean correction, the fraction of transitions where it is negative,
its mean absolute size, the mean standard error, and the mean β at M and at 4.

    python -m benchmarks.control.correction --runs results/control/short/runs \
        --methods gmve_shrink --out docs/results/archive/control_steve/round5
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.recipe_config import recipe_config


def correction_stats(run_dir: Path, transitions: int, samples: int, seed: int = 0) -> dict:
    """The correction's statistics for one finished run (see the module docstring)."""
    import torch
    from omegaconf import OmegaConf
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from torchrl_gamma.envs import make_env
    from torchrl_gamma.functional import shrinkage_weight
    from torchrl_gamma.recipes.builders import build_parts
    from torchrl_gamma.recipes.checkpoint import load_checkpoint
    from torchrl_gamma.recipes.config import fingerprint

    summary = json.loads((run_dir / "summary.json").read_text())
    overrides = [o for o in summary["overrides"] if o != "resume=true"]
    config = "sac" if summary["method"].startswith("sac") else "sac_gmve"
    cfg = recipe_config(config, overrides)
    if cfg.value_target != "gmve" or cfg.gmve.horizon < 1:
        raise SystemExit(f"{run_dir}: not a γ-MVE run (value_target={cfg.value_target})")
    resolved = OmegaConf.to_container(cfg, resolve=True)
    state = load_checkpoint(run_dir / "checkpoints" / "last.pt", fingerprint=fingerprint(resolved))
    env = make_env(cfg.env.name, seed=cfg.seed, device="cpu")
    parts = build_parts(cfg, env, torch.device("cpu"))
    buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.replay_buffer.size), batch_size=transitions)
    parts.load_state_dict(state)
    buffer.load_state_dict(state["replay_buffer"])
    est = parts.sac_loss.value_estimator
    torch.manual_seed(seed)
    batch = buffer.sample()
    obs = batch["next", "observation"]

    def candidates():  # one rollout: V̂_0 and V̂_H on the same a' (any weighting reads M = 1)
        h, weighting = cfg.gmve.horizon, "mean"
        return est.expand(
            obs, horizon=h, num_samples=1, horizon_weighting=weighting, all_horizons=True
        ).candidates

    with torch.no_grad():  # [H + 1, M, N]
        per_sample = torch.stack([candidates() for _ in range(samples)], 1)
    d = per_sample[-1] - per_sample[0]  # paired per-rollout corrections [M, N]
    mean, sem = d.mean(0), d.std(0) / samples**0.5
    return dict(
        env=summary["env"],
        method=summary["method"],
        seed=summary["seed"],
        frames=state["frames"],
        transitions=transitions,
        samples=samples,
        td0_value=float(per_sample[0].mean()),
        correction=float(mean.mean()),
        negative=float((mean < 0).float().mean()),
        abs_correction=float(mean.abs().mean()),
        standard_error=float(sem.mean()),
        beta=float(shrinkage_weight(d, 0).mean()),
        beta_m4=float(shrinkage_weight(d[:4], 0).mean()),
    )


def main(argv=None):
    # the defaults are the shrinkage ablation's (docs/ablations.md): its runs under the short
    # protocol, 2,048 transitions, 32 rollouts per state
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default=str(ROOT / "results" / "control" / "short" / "runs"))
    parser.add_argument("--envs", default="pendulum,acrobot")
    parser.add_argument("--methods", default="gmve_shrink")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--transitions", type=int, default=2048)
    parser.add_argument("--samples", type=int, default=32, help="γ-model rollouts per state")
    parser.add_argument("--out", default=str(ROOT / "results" / "gmve_correction"))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if args.samples < 4:
        raise SystemExit(f"--samples must be >= 4 (beta_m4 uses the first 4), got {args.samples}")
    rows = []
    for env in args.envs.split(","):
        for method in args.methods.split(","):
            for seed in args.seeds.split(","):
                run_dir = Path(args.runs) / env / method / f"seed{seed}"
                if not (run_dir / "checkpoints" / "last.pt").exists():
                    raise SystemExit(f"{run_dir}: no finished run with a checkpoint")
                rows.append(correction_stats(run_dir, args.transitions, args.samples))
                print(
                    ", ".join(
                        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in rows[-1].items()
                    ),
                    flush=True,
                )
    out = Path(args.out)
    write_csv(out / "correction.csv", rows)
    write_meta(out, module="benchmarks.control.correction", argv=argv, protocol=None,
               config=vars(args))  # fmt: skip
    print(f"wrote {out / 'correction.csv'}")


if __name__ == "__main__":
    main()
