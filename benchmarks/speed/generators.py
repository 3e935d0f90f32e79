"""Speed of the γ-model generators: ms per training step, per sample, per log_prob.

For the default FlowGammaModel (6 couplings, 16 bins, 3x256 conditioners) at batch 1024 on
observation dims 3, 11 and 17, side by side with a plain nflows neural spline flow of the same
size (``PiecewiseRationalQuadraticCouplingTransform`` with nflows' masked linear tails), and
optionally the ``torch.compile``-d training step. A training step is log_prob + backward + Adam.

    python -m benchmarks.speed.generators            # full run (a few minutes on 2 cores)
    python -m benchmarks.speed.generators --smoke    # tiny sizes, seconds (CI)
    python -m benchmarks.speed.generators --compile  # add the torch.compile'd training step
"""

from __future__ import annotations

import argparse

import torch
from nflows.distributions import StandardNormal
from nflows.flows import Flow
from nflows.transforms import CompositeTransform, PiecewiseRationalQuadraticCouplingTransform
from nflows.utils import torchutils

from benchmarks.common.timing import interleaved_ms
from torchrl_gamma import FlowGammaModel, GANGammaModel
from torchrl_gamma.modules.flow import _Conditioner


def plain_nflows(obs_dim, act_dim, layers, bins, hidden):
    ctx = obs_dim + act_dim

    def net(i, o):
        return _Conditioner(i + ctx, o, hidden)

    transforms = [
        PiecewiseRationalQuadraticCouplingTransform(
            torchutils.create_alternating_binary_mask(obs_dim, even=i % 2 == 0),
            net,
            num_bins=bins,
            tails="linear",
            tail_bound=10.0,
        )
        for i in range(layers)
    ]
    return Flow(CompositeTransform(transforms), StandardNormal([obs_dim]))


def train_step_fn(log_prob, params, x):
    opt = torch.optim.Adam(params, lr=1e-4)

    def step():
        loss = -log_prob(x).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def no_grad(fn):
    def wrapped():
        with torch.no_grad():
            return fn()

    return wrapped


def bench_dim(dim, act_dim, batch, layers, bins, hidden, use_compile, kw):
    """Time every variant at one observation dim; returns {name/op: ms}."""
    obs, act = torch.randn(batch, dim), torch.randn(batch, act_dim)
    x = torch.randn(batch, dim) * 2
    ctx = torch.cat([obs, act], -1)
    ours = FlowGammaModel(  # absolute targets (delta=False), as nflows'
        dim,
        act_dim,
        num_layers=layers,
        num_bins=bins,
        hidden_sizes=hidden,
        delta=False,
        validate_args=False,
    )
    ref = plain_nflows(dim, act_dim, layers, bins, hidden)
    gan = GANGammaModel(dim, act_dim, delta=False, validate_args=False)
    fns = {
        "ours/train": train_step_fn(lambda v: ours.log_prob(v, obs, act), ours.parameters(), x),
        "nflows/train": train_step_fn(lambda v: ref.log_prob(v, context=ctx), ref.parameters(), x),
        "ours/sample": no_grad(lambda: ours.sample(obs, act)),
        "nflows/sample": no_grad(lambda: ref.sample(1, context=ctx)),
        "ours/log_prob": no_grad(lambda: ours.log_prob(x, obs, act)),
        "nflows/log_prob": no_grad(lambda: ref.log_prob(x, context=ctx)),
        "gan/sample": no_grad(lambda: gan.sample(obs, act)),
    }
    if use_compile:
        compiled = torch.compile(ours._log_prob)
        fns["ours+compile/train"] = train_step_fn(
            lambda v: compiled(v, obs, act), ours.parameters(), x
        )
    return interleaved_ms(fns, **kw)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="tiny sizes for CI")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.smoke:
        dims, batch, layers, bins, hidden, kw = [3], 64, 2, 4, (16,), dict(rounds=1, repeats=2)
    else:
        dims, batch, layers, bins, hidden, kw = [3, 11, 17], 1024, 6, 16, (256,) * 3, {}
    print(f"batch {batch}, {layers} layers, {bins} bins, hidden {hidden}, threads {args.threads}")
    print(f"{'dim':>4} {'model':<22} {'train ms':>9} {'sample ms':>10} {'log_prob ms':>12}")
    nan = float("nan")
    for dim in dims:
        t = bench_dim(dim, 1, batch, layers, bins, hidden, args.compile, kw)
        for name in ("ours", "nflows", "ours+compile"):
            if f"{name}/train" in t:
                print(
                    f"{dim:>4} {name:<22} {t[f'{name}/train']:>9.1f} "
                    f"{t.get(f'{name}/sample', nan):>10.1f} {t.get(f'{name}/log_prob', nan):>12.1f}"
                )
        print(
            f"{dim:>4} {'ratio ours/nflows':<22} {t['ours/train'] / t['nflows/train']:>9.2f} "
            f"{t['ours/sample'] / t['nflows/sample']:>10.2f} "
            f"{t['ours/log_prob'] / t['nflows/log_prob']:>12.2f}"
        )
        print(f"{dim:>4} {'gan (2x256) sample':<22} {'':>9} {t['gan/sample']:>10.1f}")


if __name__ == "__main__":
    main()
