"""A fixed-seed run of the recipe's update step, for checking that speed work changes no result.

``recorded_updates(overrides)`` builds the recipe's parts (default network sizes), fills a
replay buffer from a seeded random-action Pendulum rollout and returns the metrics of a few
updates (TD(0) warm-up, then γ-MVE targets). ``tests/data/update_golden.json`` holds what the
implementation of commit 3d87849 (before the speed work) returned; regenerate it
only when a change is *meant* to change results:

    python tests/_update_fixture.py --write
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("RL_WARNINGS", "False")

GOLDEN = Path(__file__).resolve().parent / "data" / "update_golden.json"
# metric names the golden file was recorded under -> today's: GammaModelLoss's diagnostic
# "gamma" is now "model_gamma" (the γ-model's discount; "gamma" is the value discount γ̃)
RENAMED_METRICS = {"gamma_model/gamma": "gamma_model/model_gamma"}


def load_golden() -> dict[str, list[dict[str, float]]]:
    """``GOLDEN``'s recorded metrics, under today's metric names (:data:`RENAMED_METRICS`)."""
    golden = json.loads(GOLDEN.read_text())
    return {
        case: [{RENAMED_METRICS.get(k, k): v for k, v in step.items()} for step in steps]
        for case, steps in golden.items()
    }


# name -> (config name, overrides, number of updates)
CASES = {
    "sac": ("sac", [], 4),
    "gmve_flow": ("sac_gmve", [], 5),
    "gmve_flow_h2_m8": ("sac_gmve", ["gmve.horizon=2", "gmve.num_samples=8"], 4),
    "gmve_learned_reward": ("sac_gmve", ["gmve.reward=learned"], 4),
    "mve_gaussian": ("sac_gmve", ["+preset=mve"], 4),
    "gmve_flow_matching": ("sac_gmve", ["gamma_model=flow_matching"], 4),
    "gmve_gan": ("sac_gmve", ["gamma_model=gan", "gamma_model.num_samples=16"], 3),
}
# Every case: γ-MVE targets from the third update on, the γ-model's γ burnt in for 2 updates and ramped over 2.
# The recipe's defaults when the metrics were recorded, pinned (a case's own overrides come later
# and win): the γ-MVE value with one sample, TorchRL's Huber critic loss.
COMMON = [
    "gmve.horizon_weighting=last",
    "gmve.num_samples=1",
    "optim.loss_function=smooth_l1",
    "gmve.warmup_updates=2",
    "gamma_model.burn_in_steps=2",
    "gamma_model.ramp_steps=2",
    "logger.backend=csv",
]


def build(case: str, overrides=()):
    """The recipe's config, parts and a filled replay buffer for ``case`` (seeded)."""
    from hydra import compose, initialize_config_dir
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from torchrl_gamma.envs import make_env
    from torchrl_gamma.recipes.builders import build_parts

    name, case_overrides, steps = CASES[case]
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose(name, overrides=[*COMMON, *case_overrides, *overrides])
    torch.manual_seed(0)
    env = make_env(cfg.env.name, seed=0)
    parts = build_parts(cfg, env, torch.device("cpu"))
    buffer = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=cfg.replay_buffer.batch_size)
    buffer.extend(env.rollout(600, break_when_any_done=False).reshape(-1))
    if parts.gamma_loss is not None:
        parts.gamma_loss.fit_normalization(buffer[:600]["observation"])
    return cfg, parts, buffer


def recorded_updates(case: str, compile_backend: str | None = None) -> list[dict[str, float]]:
    """The metrics of ``CASES[case]``'s updates; ``compile_backend``: as ``compile=true``."""
    from recipes.sac_gmve import update
    from torchrl_gamma.recipes.compile import compile_parts

    cfg, parts, buffer = build(case)
    if compile_backend is not None:
        compile_parts(parts, backend=compile_backend)
    records = []
    for _ in range(CASES[case][2]):
        metrics = update(parts, buffer, cfg)
        records.append({k: float(v) for k, v in sorted(metrics.items())})
    return records


def main() -> None:
    torch.set_num_threads(1)
    if "--write" not in sys.argv:
        sys.exit(__doc__)
    golden = {case: recorded_updates(case) for case in CASES}
    GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
