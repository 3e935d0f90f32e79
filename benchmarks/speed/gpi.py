"""Cost of one GPI action over N policies, as a ratio to one SAC actor step, side by side.

A batch of 8 Pendulum-sized states (as 8 environments stepped together), one CPU thread:
``GPIPolicy`` over N (SAC actor, γ-model) pairs scores C sampled actions and the mode of each
policy by every policy's γ-model value (M rollouts per candidate), against the SAC actor's own
sampled action on the same states. γ-models: the spline flow and the flow-matching model at
their class defaults (the recipe's) and the GPI benchmark's field (256 x 3, 2 midpoint steps),
untrained (the cost does not depend on the weights).

    python -m benchmarks.speed.gpi           # N = 1, 2, 4; M = 4, 16; C = 4 (and 0, 1 at N = 4)
    python -m benchmarks.speed.gpi --out docs/results/gpi/speed.csv   # docs/results/gpi.md
    python -m benchmarks.speed.gpi --smoke   # tiny sizes (CI)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.timing import interleaved_ms, print_ratios
from benchmarks.prediction.models import FM_DEFAULTS, MODELS
from torchrl_gamma import FlowGammaModel, FlowMatchingGammaModel, GPIPolicy, PendulumReward
from torchrl_gamma.envs import make_env
from torchrl_gamma.recipes.builders import make_sac


def actors(n: int, hidden) -> list:
    env = make_env("pendulum", seed=0)
    out = []
    for seed in range(n):
        torch.manual_seed(seed)
        _, actor = make_sac(
            env,
            hidden_sizes=hidden,
            alpha_init=1.0,
            loss_function="l2",
            gamma=0.99,
            device=torch.device("cpu"),
        )
        out.append(actor)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--envs", type=int, default=8, help="states acted on together")
    parser.add_argument("--out", type=Path, help="also write the table as CSV (and meta.json)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    hidden = [16] if args.smoke else [256, 256]
    models = {
        "flow": lambda: FlowGammaModel(3, 1, **(dict(num_layers=1, hidden_sizes=(8,)) if args.smoke else {})),
        "fm": lambda: FlowMatchingGammaModel(3, 1, **(dict(hidden_sizes=(8,)) if args.smoke else {})),
        # the GPI benchmark's γ-model (benchmarks.transfer.gpi): a 256 x 3 field, 2 midpoint steps
        "fm 256x3 m2": lambda: MODELS["fm_td2"].build(3, 1, (8,) if args.smoke else (256,) * 3,
                                              **dict(FM_DEFAULTS, num_steps=2)),
    }  # fmt: skip
    ns = (1, 2) if args.smoke else (1, 2, 4)
    ms = (2,) if args.smoke else (4, 16)
    pool = actors(max(ns), hidden)
    td = TensorDict(observation=torch.randn(args.envs, 3), batch_size=[args.envs])

    def sac_step():
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            return pool[0](td.copy())

    settings = [(n, m, 4) for n in ns for m in ms]
    settings += [(max(ns), min(ms), c) for c in (0, 1)]  # fewer candidates: the cost's lever
    fns = {"SAC actor": sac_step}
    for kind, make in models.items():
        for n, m, c in settings:
            gpi = GPIPolicy(
                [(pool[i], make()) for i in range(n)],
                PendulumReward(),
                model_gamma=0.9,
                num_samples=m,
                num_candidates=c,
            )
            fns[f"GPI {kind} N={n} M={m} C={c}"] = lambda gpi=gpi: gpi(td.copy())
    kw = dict(rounds=1, repeats=2, warmup=1) if args.smoke else dict(rounds=3, repeats=5)
    t = interleaved_ms(fns, **kw)
    print(f"{args.envs} states, threads {args.threads}; C sampled candidates + the mode per policy")
    print_ratios(t, "SAC actor", label="action", width=26, ratio_width=12, digits=1)
    if args.out is not None:
        rows = [dict(action=name, ms=ms, vs_sac_actor=ms / t["SAC actor"], states=args.envs,
                     threads=args.threads) for name, ms in t.items()]  # fmt: skip
        write_csv(args.out, rows)
        write_meta(args.out.parent, module="benchmarks.speed.gpi", argv=argv, protocol=None,
                   config=vars(args))  # fmt: skip


if __name__ == "__main__":
    main()
