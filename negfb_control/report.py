"""Tables and plots of runs: success rate against feedback cycles, several runs side by side."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

__all__ = ["comparison_table", "plot_success", "plot_planar_trial", "save_png"]


def save_png(fig, path: str | Path) -> None:  # noqa: ANN001 (a matplotlib Figure)
    """Write ``fig`` as PNG atomically (a reader never sees half a plot), then close it."""
    import io

    import matplotlib.pyplot as plt

    from negfb_control.io import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _cell(results: dict[str, Any], key: str, c: int) -> str:
    value = f"{100 * results[key][c]:.0f}"
    interval = results.get("success_interval") if key == "success_rate" else None
    if interval is None:
        return value
    lo, hi = interval[c]
    return f"{value} ({100 * lo:.0f}-{100 * hi:.0f})"


def comparison_table(rows: list[tuple[str, dict[str, Any]]], key: str = "success_rate") -> str:
    """A markdown table: one row per (label, results), one column per cycle, in percent.

    Success rates carry their 95 % Wilson interval in parentheses where the results hold it.
    """
    n = max(len(r[key]) for _, r in rows)
    head = "| run | " + " | ".join(f"c{c}" for c in range(n)) + " |"
    sep = "|---|" + "---:|" * n
    body = ["| " + label + " | " + " | ".join(_cell(r, key, c) for c in range(len(r[key]))) + " |"
            for label, r in rows]
    return "\n".join([head, sep, *body])


def plot_success(rows: list[tuple[str, dict[str, Any]]], path: str | Path, title: str) -> None:
    """Success rate per cycle, one line per run with its 95 % interval as a band, written as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.8), dpi=120)
    # "method, variant" labels: one colour per method, one line style per variant
    methods = list(dict.fromkeys(label.split(",")[0] for label, _ in rows))
    variants = list(dict.fromkeys(label.split(",")[1].strip() if "," in label else "" for label, _ in rows))
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "^", "D"]
    for label, r in rows:
        rate = r["success_rate"]
        m = methods.index(label.split(",")[0])
        v = variants.index(label.split(",")[1].strip() if "," in label else "")
        ax.plot(range(len(rate)), [100 * x for x in rate], color=f"C{m % 10}", linestyle=styles[v % 4],
                marker=markers[v % 4], ms=4, label=label)
        if "success_interval" in r:  # the 95 % Wilson interval as a band
            lo, hi = zip(*r["success_interval"], strict=True)
            ax.fill_between(range(len(rate)), [100 * x for x in lo], [100 * x for x in hi], color=f"C{m % 10}",
                            alpha=0.12, linewidth=0)
    ax.set_xlabel("feedback cycle")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-3, 103)
    ax.set_title(textwrap.fill(title, 60), fontsize=10)  # long group titles wrap, not run off the figure
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_png(fig, path)


def plot_planar_trial(scene, demos, policy, paths, path: str | Path, title: str) -> None:  # noqa: ANN001
    """One planar trial: mask cells, obstacles, demonstrations, each generated path by outcome.

    ``paths`` is a list of (Trajectory, status) in cycle order.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Circle, Rectangle

    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    if policy.mask is not None:
        g = policy.mask.grid
        free = ~policy.mask.protected
        ax.imshow(free.T.astype(float), origin="lower", extent=(g.lower[0], g.upper[0], g.lower[1], g.upper[1]),
                  cmap="Blues", alpha=0.25, vmin=0, vmax=1.6, aspect="auto")
    for o in scene.obstacles:
        if o.shape == "box":
            ax.add_patch(Rectangle(o.center - o.size / 2, o.size[0], o.size[1], color="tab:red", alpha=0.6))
        else:
            ax.add_patch(Circle(o.center, o.radius, color="tab:red", alpha=0.6))
    for i, d in enumerate(demos.demos):
        ax.plot(d.x[:, 0], d.x[:, 1], color="tab:blue", lw=1.2, label="demonstration" if i == 0 else None)
    colours = {"success": "tab:green", "collision": "tab:orange", "missed_goal": "tab:purple"}
    for c, (traj, status) in enumerate(paths):
        ax.plot(traj.x[:, 0], traj.x[:, 1], color=colours.get(status, "grey"), lw=1.0 if status != "success" else 2.0,
                alpha=0.9, label=f"cycle {c}: {status}")
    ax.plot(*scene.start, "ko", ms=4)
    ax.plot(*scene.goal, "k*", ms=8)
    ax.set_aspect("equal")
    lo = np.minimum(policy.grid.lower, scene.start)
    hi = np.maximum(policy.grid.upper, scene.goal)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    save_png(fig, path)
