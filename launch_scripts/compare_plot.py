"""The planner comparison's plot: objects found vs distance flown (``comparison.png``)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from launch_scripts.compare_stats import Comparison

__all__ = ["plot_comparison"]


def plot_comparison(comparison: Comparison, path: Path) -> None:
    """Draw ``comparison.png``: mean objects found vs distance flown per planner.

    One step curve per planner (mean over its scenes and seeds, with a band of one standard
    deviation when it has several runs) and a dotted line at each scene's matched distance.

    Raises:
        OSError: the file cannot be written.
    """
    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.add_subplot()
    for c in comparison.curves:
        (line,) = ax.step(c.distance_m, c.mean, where="post", lw=1.8,
                          label=f"{c.planner} ({c.runs} run{'s' if c.runs > 1 else ''})")
        if c.runs > 1:
            ax.fill_between(c.distance_m, c.mean - c.std, c.mean + c.std, step="post",
                            color=line.get_color(), alpha=0.15, lw=0)
    for scene, d in sorted(comparison.matched_distance_m.items()):
        ax.axvline(d, color="0.5", ls=":", lw=1)
        ax.annotate(f"matched ({scene})", (d, 0), xytext=(2, 2), textcoords="offset points",
                    fontsize=6, color="0.4", rotation=90)
    ax.set_xlabel("distance flown (m)")
    ax.set_ylabel("objects localized (mean over scenes and seeds)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title("objects found vs distance")
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)

