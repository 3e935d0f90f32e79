"""Cost of one SAC update with γ-MVE targets, as a ratio to the same update with TD(0).

H ∈ {0, 1, 3, 5} and M ∈ {1, 8}, default FlowGammaModel (6 couplings, 3x256), SAC with 256x256
MLPs and 2 critics, batch 256. The γ-model's own training step (GammaModelLoss, density
objective) is reported separately: it is not part of the SAC update. All variants are timed in
the same run, interleaved.

    python -m benchmarks.speed.gmve           # obs dim 3 (Pendulum-sized)
    python -m benchmarks.speed.gmve --smoke   # tiny sizes (CI)
"""

from __future__ import annotations

import argparse

import torch

from benchmarks.common.sac_setup import make_sac, reward_module, sac_step_fn, transitions
from benchmarks.common.timing import interleaved_ms, print_ratios
from benchmarks.speed.losses import gamma_step_fn
from torchrl_gamma import FlowGammaModel, GammaModelLoss, GammaMVEEstimator


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--obs-dim", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    obs_dim, act_dim = args.obs_dim, 1
    hidden = (16,) if args.smoke else (256, 256)
    # the paper's flow: 6 couplings, 3x256, absolute targets
    paper_flow = dict(num_layers=6, hidden_sizes=(256, 256, 256), delta=False)
    flow_kw = dict(num_layers=2, hidden_sizes=(16,)) if args.smoke else paper_flow
    batch = 32 if args.smoke else 256
    td = transitions(batch, obs_dim, act_dim)
    model = FlowGammaModel(obs_dim, act_dim, validate_args=False, **flow_kw)
    fns = {}
    sac, optim, updater = make_sac(obs_dim, act_dim, hidden)
    fns["TD(0)"] = sac_step_fn(sac, optim, updater, td)
    settings = [(0, 1), (1, 1), (1, 8), (3, 1), (3, 8), (5, 1), (5, 8)]
    for horizon, m in settings:
        loss, optim, updater = make_sac(obs_dim, act_dim, hidden)
        est = GammaMVEEstimator.from_sac_loss(
            loss,
            gamma_model=model,
            reward_network=reward_module(),
            model_gamma=0.8,
            horizon=horizon,
            num_samples=m,
            horizon_weighting="last",  # the paper's V̂_H (M = 1 has no variance to weight by)
        )
        loss.make_value_estimator(est)
        fns[f"H={horizon} M={m}"] = sac_step_fn(loss, optim, updater, td)
    gm_loss = GammaModelLoss(
        model, actor_network=sac.actor_network, model_gamma=0.8, objective="density"
    )
    fns["gamma-model step"] = gamma_step_fn(gm_loss, transitions(batch, obs_dim, act_dim))
    kw = dict(rounds=1, repeats=2, warmup=1) if args.smoke else dict(rounds=3, repeats=5)
    t = interleaved_ms(fns, **kw)
    print(f"obs dim {obs_dim}, batch {batch}, threads {args.threads}")
    print_ratios(t, "TD(0)", label="update", width=18)


if __name__ == "__main__":
    main()
