"""``compile=true``: ``torch.compile`` what pays off in the recipes' update step."""

from __future__ import annotations

import torch

__all__ = ["compile_parts"]


def compile_parts(parts, backend: str = "inductor", sac_loss: bool = False) -> None:
    """``compile=true``: ``torch.compile`` what pays off, in place (see docs/results/speed.md).

    * the γ-model's pure-tensor kernels (:meth:`GammaModelModule.compile_kernels`: the flow's
      coupling stack, the flow-matching field, ...), one graph each, no graph break: they are
      elementwise-heavy (spline arithmetic), where fusion pays most;
    * the γ-MVE estimator's ``candidate_samples`` (rollout, rewards, bootstrap values, the
      Theorem 2 candidates): dynamo splits it into a few graphs around TensorDict plumbing,
      all reused from the first γ-MVE update on;
    * with ``sac_loss=True`` (``compile_sac_loss=true``) also the SAC loss's forward, as
      TorchRL's recipes compile it; off by default (``docs/results/speed.md`` has what it
      costs and gains). The γ-MVE estimator stays out of that graph (``GammaMVEEstimator.value_estimate`` is ``torch.compiler.disable``-d,
      non-recursively: the γ-model kernels it calls still run compiled), so the TD(0) warm-up
      and the switch to γ-MVE targets do not recompile the loss (the horizon combiner runs
      eagerly: a few elementwise operations).

    Random draws inside compiled code use the eager generators
    (``torch._inductor.config.fallback_random``), so a seeded compiled run samples the same
    numbers as an eager one and its losses agree to float rounding (tested).
    """
    import torch._inductor.config as inductor_config

    inductor_config.fallback_random = True
    if parts.gamma_loss is not None:
        parts.gamma_loss.gamma_model.compile_kernels(backend=backend)
        est = parts.sac_loss.value_estimator
        est.candidate_samples = torch.compile(est.candidate_samples, backend=backend)
    if sac_loss:
        parts.sac_loss.forward = torch.compile(parts.sac_loss.forward, backend=backend)
