"""Plots of meta-test results (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

from sb3_vib.evaluation import AdaptationResult


def plot_adaptation_curve(
    result: AdaptationResult, path: str | Path, title: str = "Adaptation on held-out tasks"
) -> Path:
    """Mean return per episode of context with its 95% CI, over the per-task curves; saved as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = range(1, result.n_episodes + 1)
    fig, ax = plt.subplots(figsize=(6, 4))
    for row in result.returns:
        ax.plot(episodes, row, color="tab:blue", alpha=0.15, linewidth=1)
    ax.plot(episodes, result.curve, color="tab:blue", marker="o", linewidth=2, label="mean over tasks")
    ax.fill_between(
        episodes,
        result.curve - result.curve_ci95,
        result.curve + result.curve_ci95,
        color="tab:blue",
        alpha=0.25,
        label="95% CI",
    )
    ax.set_xticks(list(episodes))
    ax.set_xlabel("episode on the new task (1 = prior, k = posterior of episodes 1..k-1)")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
