"""Collection speed of the recipe's collectors: TorchRL ``Collector`` against ``RayCollector``.

The recipe's own collector (``torchrl_gamma.recipes.collectors.make_collector``) with the recipe's SAC actor,
``frames_per_batch`` 200 and the policy's weights pushed after every batch, as ``train`` does
(no gradient updates in between: this times collection only). Configurations, each rebuilt in
every round and the rounds interleaved so drift hits all alike:

* ``local x1``: ``Collector``, the env in this process (the recipe's default);
* ``local x2``: ``MultiSyncCollector`` with 2 env processes;
* ``ray x1`` / ``ray x2``: ``RayCollector`` with 1 or 2 remote collectors on a local Ray
  instance (``collector.backend=ray``).

Reported per env and configuration: steady frames/s (after the first batch), its ratio to
``local x1``, and the start-up time (construction and first batch: Ray's start included).

    python -m benchmarks.infra.collector_speed --out docs/results/ray   # docs/results/speed.md
    python -m benchmarks.infra.collector_speed --smoke
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from benchmarks import ROOT
from benchmarks.common.csvio import write_csv
from benchmarks.common.meta import write_meta
from benchmarks.common.recipe_config import recipe_config

os.environ.setdefault("RL_WARNINGS", "False")

CONFIGS = {
    "local x1": ["collector.backend=local", "collector.num_workers=1"],
    "local x2": ["collector.backend=local", "collector.num_workers=2"],
    "ray x1": ["collector.backend=ray", "collector.num_workers=1"],
    "ray x2": ["collector.backend=ray", "collector.num_workers=2"],
}


def time_collector(env_name: str, overrides: list[str], frames: int, batch: int):
    """(start-up seconds, steady frames/s) of one collector over ``frames`` frames."""
    import torch

    from torchrl_gamma.envs import make_env
    from torchrl_gamma.recipes.builders import build_parts
    from torchrl_gamma.recipes.collectors import make_collector

    cfg = recipe_config(
        "sac",
        [f"env={env_name}", f"collector.frames_per_batch={batch}", "collector.init_random_frames=0",
         *overrides],
    )  # fmt: skip
    env, c = make_env(env_name, seed=0), cfg.collector
    actor = build_parts(cfg, env, torch.device("cpu")).actor  # the SAC recipe's actor
    start = time.perf_counter()
    collector = make_collector(
        env_name, 0, actor, frames_per_batch=c.frames_per_batch, total_frames=frames,
        init_random_frames=0, device=torch.device("cpu"), num_workers=c.num_workers,
        backend=c.backend, ray_address=c.ray_address,
    )  # fmt: skip
    first, seen = None, 0
    for data in collector:
        seen += data.numel()
        collector.update_policy_weights_()
        end = time.perf_counter()  # not after the loop: its exit shuts the remote workers down
        if first is None:
            first, seen = end, 0
    collector.shutdown()
    return first - start, seen / (end - first)


def main(argv=None):
    # the defaults are the measurement of docs/results/speed.md#ray
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pendulum,halfcheetah")
    parser.add_argument("--configs", default=",".join(CONFIGS))
    parser.add_argument("--frames", type=int, default=4000, help="frames per measurement")
    parser.add_argument("--batch", type=int, default=200, help="frames_per_batch")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "results" / "ray"))
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:
        args.envs, args.frames, args.batch, args.rounds = "pendulum", 60, 20, 1
        if args.configs == parser.get_default("configs"):
            args.configs = "local x1,ray x1"
    import torch

    torch.set_num_threads(1)
    envs, configs = args.envs.split(","), args.configs.split(",")
    samples = {(e, c): [] for e in envs for c in configs}
    for r in range(args.rounds):
        for env in envs:
            for name in configs:
                startup, fps = time_collector(env, CONFIGS[name], args.frames, args.batch)
                samples[(env, name)].append((startup, fps))
                print(f"round {r}: {env:12s} {name:9s} {fps:8.0f} frames/s, start {startup:5.1f} s")
    rows = []
    for env in envs:
        base = statistics.median(f for _, f in samples[(env, configs[0])])
        for name in configs:
            fps = statistics.median(f for _, f in samples[(env, name)])
            rows.append(
                dict(
                    env=env,
                    collector=name,
                    frames_per_s=round(fps, 1),
                    ratio_to_first=round(fps / base, 3),
                    startup_s=round(statistics.median(s for s, _ in samples[(env, name)]), 2),
                    rounds=args.rounds,
                    frames=args.frames,
                    frames_per_batch=args.batch,
                )
            )
    out = Path(args.out)
    write_csv(out / "collector_speed.csv", rows)
    config = dict(vars(args), collectors={name: CONFIGS[name] for name in configs})
    write_meta(out, module="benchmarks.infra.collector_speed", argv=argv, protocol=None,
               config=config)  # fmt: skip
    print(
        f"\n| env | collector | frames/s | × {configs[0]} | start-up (s) |\n|---|---|---|---|---|"
    )
    for r in rows:
        print(
            f"| {r['env']} | {r['collector']} | {r['frames_per_s']:.0f} | "
            f"{r['ratio_to_first']:.2f} | {r['startup_s']:.1f} |"
        )
    print(f"wrote {out / 'collector_speed.csv'}")


if __name__ == "__main__":
    main()
