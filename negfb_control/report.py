"""Tables and plots of runs: success rate against feedback cycles, several runs side by side."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["comparison_table", "plot_success"]


def comparison_table(rows: list[tuple[str, dict[str, Any]]], key: str = "success_rate") -> str:
    """A markdown table: one row per (label, results), one column per cycle, in percent."""
    n = max(len(r[key]) for _, r in rows)
    head = "| run | " + " | ".join(f"c{c}" for c in range(n)) + " |"
    sep = "|---|" + "---:|" * n
    body = ["| " + label + " | " + " | ".join(f"{100 * v:.0f}" for v in r[key]) + " |" for label, r in rows]
    return "\n".join([head, sep, *body])


def plot_success(rows: list[tuple[str, dict[str, Any]]], path: str | Path, title: str) -> None:
    """Success rate per cycle, one line per run, written as PNG (atomically)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from negfb_control.io import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(6.0, 3.8), dpi=120)
    for label, r in rows:
        rate = r["success_rate"]
        ax.plot(range(len(rate)), [100 * v for v in rate], marker="o", label=label)
    ax.set_xlabel("feedback cycle")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-3, 103)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
