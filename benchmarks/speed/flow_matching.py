"""FlowMatchingGammaModel: sampling cost and integration error versus ODE steps.

Cost: ms per ``sample`` (batch 1024, obs dim 3, one thread) for Euler and midpoint at
1–32 steps, beside the neural-spline FlowGammaModel (recipe size: 4 couplings, 2x128) and the
GANGammaModel (2x256), interleaved in one run. Error: mean distance of the samples to those of
the same model and noise integrated with 256 midpoint steps, relative to the samples' spread
(std), for a field briefly trained by TD²-CFM on the linear-Gaussian system (so that it is a
field a γ-model actually learns, not a random network). Also the cost of one training step of
each TD objective at the recipe's 8 midpoint steps.

    python -m benchmarks.speed.flow_matching
    python -m benchmarks.speed.flow_matching --smoke
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("RL_WARNINGS", "False")

import torch  # noqa: E402

from benchmarks.common.sac_setup import transitions as random_transitions  # noqa: E402
from benchmarks.common.timing import interleaved_ms  # noqa: E402
from torchrl_gamma import (  # noqa: E402
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelLoss,
    GammaModelTrainer,
    GANGammaModel,
)
from torchrl_gamma.validation import LinearGaussianSystem  # noqa: E402


def trained_field(hidden, steps):
    torch.manual_seed(0)
    system = LinearGaussianSystem.default()
    model = FlowMatchingGammaModel(2, 1, hidden_sizes=hidden, num_steps=4, validate_args=False)
    model.fit_normalization(torch.randn(2000, 2) * 1.5)
    loss = GammaModelLoss(model, actor_network=system.actor(), model_gamma=0.9, objective="td2_cfm")
    trainer = GammaModelTrainer(loss, lr=1e-3, tau=0.02)
    for _ in range(steps):
        trainer.step(system.transitions(256))
    return model, system


@torch.no_grad()
def integration_error(model, system, steps_list, n):
    torch.manual_seed(1)
    s = torch.randn(n, 2)
    a = system.policy(s)
    u0 = torch.randn(n, 2)

    def run(steps, method):
        model.num_steps, model.method = steps, method
        return model.param.decode(model.flow(u0, s, a), s)

    ref = run(256, "midpoint")
    spread = float(ref.std(0).mean())
    return {
        (m, k): float((run(k, m) - ref).norm(dim=-1).mean()) / spread
        for m in ("euler", "midpoint")
        for k in steps_list
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    smoke = args.smoke
    batch, dim = (64, 3) if smoke else (1024, 3)
    steps_list = [1, 2, 4] if smoke else [1, 2, 4, 8, 16, 32]
    hidden = (16,) if smoke else (256, 256)
    kw = dict(rounds=1, repeats=2, warmup=1) if smoke else dict(rounds=3, repeats=10)
    obs, act = torch.randn(batch, dim), torch.randn(batch, 1)
    fm = FlowMatchingGammaModel(dim, 1, hidden_sizes=hidden, validate_args=False)
    nsf_hidden = (16,) if smoke else (128, 128)
    nsf = FlowGammaModel(
        dim, 1, num_layers=4, num_bins=16, hidden_sizes=nsf_hidden, validate_args=False
    )
    gan = GANGammaModel(dim, 1, hidden_sizes=hidden, validate_args=False)

    def fm_sample(steps, method):
        def fn():
            fm.num_steps, fm.method = steps, method
            with torch.no_grad():
                fm.sample(obs, act)

        return fn

    fns = {f"fm/{m}/{k}": fm_sample(k, m) for m in ("euler", "midpoint") for k in steps_list}
    fns["nsf"] = lambda: nsf.sample(obs, act).detach()
    fns["gan"] = lambda: gan.sample(obs, act).detach()
    t = interleaved_ms(fns, **kw)
    model, system = trained_field((16,) if smoke else (64, 64), 20 if smoke else 2000)
    err = integration_error(model, system, steps_list, 256 if smoke else 4000)
    print(f"sampling, batch {batch}, obs dim {dim}, field {hidden}, {args.threads} thread(s)")
    print(
        f"{'steps':>5} {'euler ms':>9} {'midpoint ms':>12} {'euler err':>10} {'midpoint err':>13}"
    )
    for k in steps_list:
        print(
            f"{k:>5} {t[f'fm/euler/{k}']:>9.2f} {t[f'fm/midpoint/{k}']:>12.2f} "
            f"{err[('euler', k)]:>10.4f} {err[('midpoint', k)]:>13.4f}"
        )
    print(f"neural spline flow (4 couplings, {nsf_hidden}) sample: {t['nsf']:.2f} ms")
    print(f"GAN generator ({hidden}) sample: {t['gan']:.2f} ms")
    print("err: mean |x_k - x_256 midpoint| / sample std (trained TD²-CFM field, linear-Gaussian)")

    # one training step per TD objective, the recipe's integration (8 midpoint steps)
    from tensordict.nn import TensorDictModule

    actor = TensorDictModule(torch.nn.Linear(dim, 1), ["observation"], ["action"])
    train_batch = batch if smoke else 256
    data = random_transitions(train_batch, dim, 1)
    steps = {}
    for objective in ("td_cfm", "td_cfm_c", "td2_cfm"):
        m = FlowMatchingGammaModel(dim, 1, hidden_sizes=hidden, num_steps=8, validate_args=False)
        trainer = GammaModelTrainer(
            GammaModelLoss(m, actor_network=actor, model_gamma=0.9, objective=objective), lr=3e-4
        )
        steps[objective] = lambda tr=trainer: tr.step(data)
    ts = interleaved_ms(steps, **kw)
    print(
        f"training step, batch {train_batch}, 8 midpoint steps: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in ts.items())
    )


if __name__ == "__main__":
    main()
