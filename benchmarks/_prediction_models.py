"""The prediction benchmark's γ-model families (:data:`MODELS`) and their training by
generative TD on a fixed policy's replay buffer."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from torchrl_gamma import (
    DiscountSchedule,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelModule,
    GammaModelTrainer,
    GANGammaModel,
)

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent


@dataclass(frozen=True)
class ModelSpec:
    """How to build and train one γ-model family for the benchmark."""

    build: Callable[[int, int, tuple], GammaModelModule]  # (obs_dim, act_dim, hidden) -> model
    objective: str
    hidden_sizes: tuple = (128, 128)
    lr: float = 1e-3
    betas: tuple = (0.9, 0.999)
    batch_size: int = 256
    num_samples: int | None = None  # generator samples per pair (GAN objectives)


def _flow(o, a, hidden):
    return FlowGammaModel(o, a, num_layers=4, num_bins=16, hidden_sizes=hidden, delta=True)


def _flow_matching(o, a, hidden):
    return FlowMatchingGammaModel(o, a, hidden_sizes=hidden, num_steps=8, delta=True)


def _gan(o, a, hidden):
    return GANGammaModel(o, a, noise_dim=16, hidden_sizes=hidden, delta=True)


MODELS: dict[str, ModelSpec] = {
    "flow_density": ModelSpec(_flow, "density"),
    "flow_mle": ModelSpec(_flow, "mle"),
    # flow matching (Temporal Difference Flows), the recipe's gamma_model=flow_matching
    "fm_td2": ModelSpec(_flow_matching, "td2_cfm", hidden_sizes=(256, 256), lr=3e-4),
    "fm_td_cfm": ModelSpec(_flow_matching, "td_cfm", hidden_sizes=(256, 256), lr=3e-4),
    "gan": ModelSpec(
        _gan,
        "gan",
        hidden_sizes=(256, 256),
        lr=1e-4,
        betas=(0.5, 0.9),
        batch_size=128,
        num_samples=16,
    ),
}


# ------------------------------------------------------------------------------ training
def train_gamma_model(
    spec: ModelSpec, obs_dim, act_dim, data, actor, gamma, steps, hidden, seed, tau
):
    """Generative TD on ``data`` for ``steps`` updates (γ ramped from 0.5 over the first half,
    target network moved by Polyak averaging at rate ``tau``).

    Returns ``(model, seconds)``.
    """
    torch.manual_seed(seed)
    model = spec.build(obs_dim, act_dim, hidden)
    if hasattr(model, "fit_normalization"):
        model.fit_normalization(data["observation"])
    loss = GammaModelLoss(
        model,
        actor_network=actor,
        gamma=gamma,
        objective=spec.objective,
        num_samples=spec.num_samples,
    )
    loss.target_gamma_model_params.data.update_(loss.gamma_model_params.data)
    start = min(0.5, gamma)
    schedule = DiscountSchedule(
        loss, start=start, end=gamma, burn_in_steps=steps // 4, ramp_steps=steps // 4
    )
    trainer = GammaModelTrainer(loss, lr=spec.lr, betas=spec.betas, tau=tau, schedule=schedule)
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        idx = torch.randint(len(data), (spec.batch_size,), generator=g)
        trainer.step(data[idx])
    return model, time.perf_counter() - t0
