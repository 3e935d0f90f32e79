"""Training steps per second of each GammaModelLoss objective, beside a TorchRL SAC update.

Paper batch sizes: flow objectives 1024 transitions x 1 sample, GAN objectives 128 x 512. One
step = loss forward + backward + Adam + SoftUpdate. The SAC update (batch 256, 256x256 MLPs,
2 critics) is timed in the same run, interleaved, so the ratios are robust to machine drift.

    python -m benchmarks.speed.losses           # obs dims 3 and 17
    python -m benchmarks.speed.losses --smoke   # tiny sizes (CI)
"""

from __future__ import annotations

import argparse

import torch

from benchmarks.common.sac_setup import make_sac, sac_step_fn, transitions
from benchmarks.common.timing import interleaved_ms
from torchrl_gamma import FlowGammaModel, GammaModelLoss, GammaModelTrainer, GANGammaModel


def gamma_step_fn(loss, td):
    trainer = GammaModelTrainer(loss, lr=1e-4, tau=5e-3)
    return lambda: trainer.step(td)


def bench(obs_dim, act_dim, smoke):
    # the paper's flow: 6 couplings, 3x256, absolute targets
    paper_flow = dict(num_layers=6, hidden_sizes=(256, 256, 256), delta=False)
    flow_kw = dict(num_layers=2, hidden_sizes=(16,)) if smoke else paper_flow
    gan_kw = dict(hidden_sizes=(16,)) if smoke else dict(delta=False)
    flow_batch, gan_batch, gan_samples = (32, 8, 8) if smoke else (1024, 128, 512)
    sac, optim, updater = make_sac(obs_dim, act_dim, (16,) if smoke else (256, 256))
    fns = {
        "sac": sac_step_fn(sac, optim, updater, transitions(32 if smoke else 256, obs_dim, act_dim))
    }
    actor = sac.actor_network
    for objective in ("density", "mle", "gan", "lsgan"):
        gan = objective in ("gan", "lsgan")
        model = (
            GANGammaModel(obs_dim, act_dim, validate_args=False, **gan_kw)
            if gan
            else FlowGammaModel(obs_dim, act_dim, validate_args=False, **flow_kw)
        )
        loss = GammaModelLoss(
            model,
            actor_network=actor,
            model_gamma=0.99,
            objective=objective,
            num_samples=gan_samples if gan else 1,
        )
        td = transitions(gan_batch if gan else flow_batch, obs_dim, act_dim)
        fns[objective] = gamma_step_fn(loss, td)
    kw = dict(rounds=1, repeats=2, warmup=1) if smoke else dict(rounds=3, repeats=5, warmup=2)
    return interleaved_ms(fns, **kw)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"threads {args.threads}; one step = forward + backward + Adam + SoftUpdate")
    print(f"{'dim':>4} {'update':<10} {'ms/step':>9} {'steps/s':>9} {'x SAC time':>11}")
    for dim in [3] if args.smoke else [3, 17]:
        t = bench(dim, 1 if dim == 3 else 6, args.smoke)
        for name, ms in t.items():
            print(f"{dim:>4} {name:<10} {ms:>9.1f} {1e3 / ms:>9.1f} {ms / t['sac']:>11.2f}")


if __name__ == "__main__":
    main()
