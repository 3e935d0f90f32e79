"""The reward transfer benchmark's figure: held-out value error against the number of rewards
sharing the critics' budget."""

from __future__ import annotations

from pathlib import Path

__all__ = ["plot_vs_k"]

STYLE = {
    "critic": dict(color="tab:gray", marker="o", label="per-reward critics, budget / K each"),
    "gamma_model_fm": dict(color="tab:blue", ls="--", label="γ-model (flow matching)"),
    "gamma_model_flow": dict(color="tab:orange", ls=":", label="γ-model (spline flow)"),
}


def plot_vs_k(rows: list[dict], path: Path) -> None:
    """One panel per (env, γ): median (and IQR) relative value MSE over the held-out rewards
    against K, for critics that share the γ-model's training time K ways and for the γ-models
    (one model for any K: flat); the line at 1 is the error of one constant for every start."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = list(dict.fromkeys((r["env"], r["gamma"]) for r in rows))
    fig, axes = plt.subplots(1, len(cells), figsize=(4 * len(cells), 3.4), squeeze=False)
    for ax, (env, gamma) in zip(axes[0], cells, strict=True):
        for method, style in STYLE.items():
            pts = sorted(
                (r["k"], r["median_rel_mse"], r["iqr_lo"], r["iqr_hi"])
                for r in rows
                if (r["env"], r["gamma"], r["method"]) == (env, gamma, method)
            )
            if not pts:
                continue
            k, med, lo, hi = zip(*pts, strict=True)
            ax.plot(k, med, **style)
            ax.fill_between(k, lo, hi, color=style["color"], alpha=0.15)
        ax.axhline(1.0, color="black", lw=0.6, alpha=0.5)  # one constant for every start
        ax.set(xscale="log", yscale="log", title=f"{env}, γ = {gamma}", xlabel="rewards K")
        ks = sorted({r["k"] for r in rows})
        ax.set_xticks(ks)  # ticks less than 10 % apart (16, 17): the larger's label only
        after = [*ks[1:], float("inf")]
        ax.set_xticklabels(["" if b < 1.1 * a else str(a) for a, b in zip(ks, after, strict=True)])
    axes[0][0].set_ylabel("held-out rel. value MSE (median, IQR)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
