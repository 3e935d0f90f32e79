"""The prediction benchmark's figures: samples over ground truth, the value map, metrics
against γ."""

from __future__ import annotations

import numpy as np


def _angles(o, i, j):
    return np.arctan2(o[..., j], o[..., i])


# env -> (observation -> two plotting coordinates, their names)
PLOT_COORDS = {
    "pendulum": (lambda o: np.stack([_angles(o, 0, 1), o[..., 2]], -1), ("θ", "dθ/dt")),
    "acrobot": (lambda o: np.stack([_angles(o, 0, 1), _angles(o, 2, 3)], -1), ("θ0", "θ1")),
    "reacher": (lambda o: o[..., 8:10], ("fingertip − target x", "y")),
}


# ----------------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_samples(env, cells, models, gammas, path):
    plt = _plt()
    coords, names = PLOT_COORDS[env]
    fig, axes = plt.subplots(
        len(models), len(gammas), figsize=(3 * len(gammas), 2.8 * len(models)), squeeze=False
    )
    colors = ["tab:blue", "tab:orange", "tab:green"]
    for j, gamma in enumerate(gammas):
        cell = cells[(env, gamma)]
        for i, name in enumerate(models):
            ax = axes[i][j]
            if name not in cell["samples"]:  # a composed model: only in its longer cells
                ax.axis("off")
                continue
            for k in range(len(cell["truth"])):
                t, m = coords(cell["truth"][k]), coords(cell["samples"][name][k])
                ax.scatter(*t.T, s=3, c="lightgrey", label="ground truth" if k == 0 else None)
                ax.scatter(*m.T, s=3, c=colors[k % 3], alpha=0.4)
                ax.scatter(
                    *coords(cell["obs"][k]).T, marker="*", s=120, c=colors[k % 3], edgecolors="k"
                )
            ax.set_title(f"{name}, γ={gamma}", fontsize=9)
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{env}: γ-model samples (colour), Monte Carlo (grey), ★ start", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_value_map(th, thd, maps, gamma, path):
    plt = _plt()
    fig, axes = plt.subplots(
        1, len(maps), figsize=(3.2 * len(maps) + 1, 3.4), squeeze=False, layout="constrained"
    )
    truth = maps["Monte Carlo"]  # one colour scale, the true one: model errors saturate
    for ax, (name, m) in zip(axes[0], maps.items(), strict=True):
        im = ax.pcolormesh(th, thd, m, vmin=truth.min(), vmax=truth.max(), shading="auto")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("θ")
    axes[0][0].set_ylabel("dθ/dt")
    fig.colorbar(im, ax=axes[0].tolist())
    fig.suptitle(f"Pendulum Q(s, a~π(s)), γ = {gamma} (colour scale of the Monte-Carlo map)")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_metrics(summary, envs, models, path):
    plt = _plt()
    metrics = [
        ("emd", "EMD"),
        ("nll", "NLL"),
        ("value_mse", "value MSE"),
        ("value_rel", "value MSE / Var(V) over starts"),
    ]
    fig, axes = plt.subplots(len(envs), len(metrics), figsize=(14, 3 * len(envs)), squeeze=False)
    for i, env in enumerate(envs):
        for j, (key, label) in enumerate(metrics):
            ax = axes[i][j]
            for name in models:
                pts = sorted(
                    (s["gamma"], s[key]) for s in summary if s["env"] == env and s["model"] == name
                )
                if pts and np.isfinite([p[1] for p in pts]).any():
                    ax.plot(*zip(*pts, strict=True), "o-", label=name)
            ax.set_xlabel("γ")
            ax.set_title(f"{env}: {label}", fontsize=9)
            if key.startswith("value"):
                ax.set_yscale("log")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_convergence(curve, path):
    """Validation EMD and relative value MSE against updates and training seconds, one
    panel column per (env, γ), one line per model (``curves.csv`` of ``--converge``)."""
    plt = _plt()
    cells = list(dict.fromkeys((p["env"], p["gamma"]) for p in curve))
    models = list(dict.fromkeys(p["model"] for p in curve))
    rows = [("emd", "step"), ("value_rel", "step"), ("emd", "seconds"), ("value_rel", "seconds")]
    fig, axes = plt.subplots(
        len(rows), len(cells), figsize=(3.4 * len(cells), 2.5 * len(rows)), squeeze=False
    )
    for j, (env, gamma) in enumerate(cells):
        for name in models:
            pts = [p for p in curve if (p["env"], p["gamma"], p["model"]) == (env, gamma, name)]
            for i, (metric, x) in enumerate(rows):
                axes[i][j].plot([p[x] for p in pts], [p[metric] for p in pts], label=name)
        for i, (metric, x) in enumerate(rows):
            ax = axes[i][j]
            ax.set_yscale("log")
            ax.set_xlabel("updates" if x == "step" else "training seconds")
            ax.set_ylabel("validation " + ("EMD" if metric == "emd" else "value MSE (rel.)"))
            if metric == "value_rel":
                ax.axhline(1.0, color="grey", lw=0.8, ls="--")  # one constant for all starts
        axes[0][j].set_title(f"{env}, γ={gamma}", fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_curves(curves, critics, path):
    """Per env: the held-out goal rewards' median relative value MSE against training seconds
    (γ-models with and without the support projection, critics sharing that time), and the
    held-out EMD against updates (``benchmarks.prediction.curves``)."""
    plt = _plt()
    envs = list(dict.fromkeys(p["env"] for p in curves))
    fig, axes = plt.subplots(2, len(envs), figsize=(4.2 * len(envs), 6.4), squeeze=False)
    for j, env in enumerate(envs):
        top, bottom = axes[0, j], axes[1, j]
        for model in dict.fromkeys(p["model"] for p in curves if p["env"] == env):
            pts = [p for p in curves if p["env"] == env and p["model"] == model]
            sec = [p["seconds"] for p in pts]
            line = top.plot(sec, [p["test_goal_rel"] for p in pts], label=model)[0]
            top.plot(sec, [p["test_goal_rel_clamped"] for p in pts], ls="--",
                     color=line.get_color(), label=f"{model}, on support")  # fmt: skip
            bottom.plot([p["step"] for p in pts], [p["test_emd"] for p in pts], label=model,
                        color=line.get_color())  # fmt: skip
        for tau in dict.fromkeys(c["critic_tau"] for c in critics if c["env"] == env):
            pts = [c for c in critics if c["env"] == env and c["critic_tau"] == tau]
            top.plot([c["seconds"] for c in pts], [c["goal_rel"] for c in pts], ls=":",
                     marker=".", label=f"17 critics, τ = {tau}")  # fmt: skip
        top.axhline(1.0, color="gray", lw=0.8)
        top.set(yscale="log", title=env, xlabel="training seconds (critics: shared)",
                ylabel="held-out median rel. value MSE")  # fmt: skip
        bottom.set(xlabel="γ-model updates", ylabel="held-out EMD", yscale="log")
        top.legend(fontsize=6)
        bottom.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
