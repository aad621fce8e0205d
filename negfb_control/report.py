"""Tables and plots of runs: success rate against feedback cycles, several runs side by side."""

from __future__ import annotations

import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "comparison_table",
    "plot_success",
    "success_figure",
    "plot_planar_trial",
    "plot_trials",
    "plot_run",
    "plot_run_trials",
    "draw_obstacles",
    "save_png",
    "save_svg",
    "OUTCOME_COLOURS",
]


def save_png(fig, path: str | Path, root: str | Path | None = None) -> None:  # noqa: ANN001 (a matplotlib Figure)
    """Write ``fig`` as PNG atomically (a reader never sees half a plot), then close it.

    ``root``: the output folder ``path`` must resolve inside (:mod:`negfb_control.io`); None: not checked.

    Every text but the tick labels is drawn plain (:func:`negfb_control.plotting.plain_text`:
    a ``$`` in a name is a ``$``), and the file is cropped to everything drawn
    (``bbox_inches="tight"``), so a legend or title placed beyond the axes is never cut.
    """
    import io

    from negfb_control.io import atomic_write_bytes
    from negfb_control.plotting import plain_text, style

    buf = io.BytesIO()
    with style() as plt:
        plain_text(fig)
        try:
            fig.savefig(buf, format="png", bbox_inches="tight", pad_inches=0.08)
        finally:
            plt.close(fig)
    atomic_write_bytes(path, buf.getvalue(), root)


def _cell(results: dict[str, Any], key: str, c: int) -> str:
    if key == "success_rate" and results.get("success_interval") is not None:
        return rate_with_interval(results, c)
    return f"{100 * results[key][c]:.0f}"


def rate_with_interval(results: dict[str, Any], c: int) -> str:
    """The success rate after ``c`` cycles of a run's ``results.json``, in percent, with its 95 % interval."""
    value = f"{100 * results['success_rate'][c]:.0f}"
    if results.get("success_interval") is None:
        return value
    lo, hi = results["success_interval"][c]
    return f"{value} ({100 * lo:.0f}-{100 * hi:.0f})"


def comparison_table(rows: list[tuple[str, dict[str, Any]]], key: str = "success_rate") -> str:
    """A markdown table: one row per (label, results), one column per cycle, in percent.

    Success rates carry their 95 % Wilson interval in parentheses where the results hold it.
    """
    n = max(len(r[key]) for _, r in rows)
    head = "| run | " + " | ".join(f"c{c}" for c in range(n)) + " |"
    sep = "|---|" + "---:|" * n
    body = [
        "| " + label + " | " + " | ".join(_cell(r, key, c) for c in range(len(r[key]))) + " |"
        for label, r in rows
    ]
    return "\n".join([head, sep, *body])


def _split_label(label: str) -> tuple[str, str]:
    """``"method, variant"`` -> (method, variant); a label without a comma has no variant."""
    method, _, variant = label.partition(",")
    return method.strip(), variant.strip()


def plot_success(
    rows: list[tuple[str, dict[str, Any]]],
    path: str | Path,
    title: str,
    root: str | Path | None = None,
) -> None:
    """Success rate per cycle with its 95 % interval as a band: one panel per variant.

    Labels ``"method, variant"`` (``"PoE, 2 demos"``) give one panel per variant with a
    line per method, so no panel holds more than a handful of lines; labels without a
    comma share one panel. Every method keeps its colour and marker across panels, and the
    hollow markers shrink from the first method to the last, so lines on top of one
    another (all at 0 %, say) show as nested markers. The trial count and what the band is
    are added to ``title`` here (callers give neither). Written as PNG, and as SVG beside
    it for print (:func:`success_figure`), both inside ``root`` if given.
    """
    from negfb_control.plotting import style

    with style():
        fig = success_figure(rows, title)
        save_svg(fig, Path(path).with_suffix(".svg"), root)
        save_png(fig, path, root)


def success_figure(rows: list[tuple[str, dict[str, Any]]], title: str) -> Any:
    """The figure of :func:`plot_success`, laid out but not saved (a matplotlib ``Figure``).

    The legend stands right of the panels, inside the figure: its width is measured with
    the renderer and the panels are laid out in what is left (the figure widens for long
    labels), so no label is cut. Every text is plain (a ``$`` in a label is a ``$``).
    """
    from negfb_control.plotting import plain_text, style

    with style() as plt:
        from matplotlib.ticker import MaxNLocator

        methods = list(dict.fromkeys(_split_label(label)[0] for label, _ in rows))
        variants = list(dict.fromkeys(_split_label(label)[1] for label, _ in rows))
        n_panels = len(variants)
        n_cols = min(n_panels, 4)
        n_rows = -(-n_panels // n_cols)
        width = 3.2 * n_cols + 1.6  # inches; the legend's room is set once it is measured
        fig, axes = plt.subplots(
            n_rows,
            n_cols,
            figsize=(max(width, 6.4), 2.9 * n_rows + 0.9),
            dpi=120,
            sharex=True,
            sharey=True,
            squeeze=False,
        )
        markers = ["o", "s", "^", "D", "v", "P", "X", "*"]
        for k, variant in enumerate(variants):
            ax = axes[k // n_cols][k % n_cols]
            for label, r in rows:
                method, v = _split_label(label)
                if v != variant:
                    continue
                m = methods.index(method)
                rate = r["success_rate"]
                cycles = range(len(rate))
                ax.plot(
                    cycles,
                    [100 * x for x in rate],
                    color=f"C{m % 10}",
                    marker=markers[m % len(markers)],
                    ms=8 - 4.5 * m / max(len(methods) - 1, 1),
                    mfc="none",
                    mew=1.3,
                    lw=1.4,
                    label=method,
                    zorder=3 + len(methods) - m,
                )
                if "success_interval" in r:  # the 95 % Wilson interval as a band
                    lo, hi = zip(*r["success_interval"], strict=True)
                    ax.fill_between(
                        cycles,
                        [100 * x for x in lo],
                        [100 * x for x in hi],
                        color=f"C{m % 10}",
                        alpha=0.12,
                        linewidth=0,
                    )
            if variant:
                ax.set_title(variant, fontsize=9)
            ax.set_ylim(-4, 104)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("feedback cycle")
        for row in axes:
            row[0].set_ylabel("success rate (%)")
        for k in range(n_panels, n_rows * n_cols):
            axes[k // n_cols][k % n_cols].set_visible(False)
        trials = sorted({int(r["n_trials"]) for _, r in rows if "n_trials" in r})
        band = "band: 95 % Wilson interval" if len(rows) == 1 else "bands: 95 % Wilson intervals"
        if not trials:
            counts = band
        elif len(rows) == 1:
            counts = f"{trials[0]} trials; {band}"
        elif len(trials) == 1:
            counts = f"{trials[0]} trials per line; {band}"
        else:
            counts = "trials per line: " + ", ".join(map(str, trials)) + f"; {band}"
        handles, labels = [], []
        for ax in axes.flat:  # every method once, whichever panel holds it
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        legend = fig.legend(
            handles,
            labels,
            loc="center right",
            bbox_to_anchor=(1.0, 0.5),
            fontsize=8,
            frameon=False,
        )
        plain_text(fig)
        legend_in = legend.get_window_extent(fig.canvas.get_renderer()).width / fig.dpi + 0.15
        fig.set_figwidth(max(3.2 * n_cols + legend_in, 6.4))
        fig.suptitle(
            textwrap.fill(f"{title} ({counts})", int(14 * fig.get_figwidth())),
            fontsize=10,
            parse_math=False,
        )
        fig.tight_layout(rect=(0, 0, 1.0 - legend_in / fig.get_figwidth(), 1))
    return fig


def save_svg(fig, path: str | Path, root: str | Path | None = None) -> None:  # noqa: ANN001 (a matplotlib Figure)
    """Write ``fig`` as SVG atomically (for print; text stays text), leaving it open; plain text as :func:`save_png`."""
    import io

    from negfb_control.io import atomic_write_bytes
    from negfb_control.plotting import plain_text, style

    buf = io.BytesIO()
    with style():
        plain_text(fig)
        fig.savefig(buf, format="svg", bbox_inches="tight", pad_inches=0.08)
    atomic_write_bytes(path, buf.getvalue(), root)


#: Colour of each outcome in the trial plots (anything else: grey).
OUTCOME_COLOURS = {
    "success": "tab:green",
    "collision": "tab:orange",
    "missed_goal": "tab:purple",
    "execution_failed": "tab:brown",
}


def _unit(scene: Any) -> str:
    """The scene's length unit for axis labels (:attr:`negfb_control.scene.Scene.units`)."""
    return str(getattr(scene, "units", "scene units"))


def _extent(o: Any, k: int, dim: int) -> tuple[float, float]:
    """Where obstacle ``o`` lies along axis ``k``: (lowest, highest)."""
    c = float(o.center[k])
    if o.shape == "box":
        half = float(o.size[k]) / 2
    elif o.shape == "cylinder" and dim == 3 and k == 2:
        half = float(o.height) / 2
    else:
        half = float(o.radius)
    return c - half, c + half


def _beyond(scene: Any, o: Any, k: int) -> bool:
    """Whether ``o`` lies wholly below, or wholly above, both the start and the goal along axis ``k``.

    Such an obstacle (a table under a 3-D scene, seen from above) would cover the panel that
    drops axis ``k``; it is drawn as an outline there.
    """
    lo, hi = _extent(o, k, scene.dim)
    ends = (float(scene.start[k]), float(scene.goal[k]))
    return hi <= min(ends) or lo >= max(ends)


def _patch(o: Any, scene: Any, i: int, j: int, **style: Any) -> Any:
    """``o`` projected onto axes ``i`` and ``j``: a disk or a rectangle."""
    import numpy as np
    from matplotlib.patches import Circle, Rectangle

    round_here = o.shape == "sphere" or (
        o.shape == "cylinder" and (scene.dim == 2 or 2 not in (i, j))
    )
    if round_here:
        return Circle(o.center[[i, j]], o.radius, **style)
    if o.shape == "box":
        size = np.asarray(o.size, float)[[i, j]]
    else:  # a 3-D cylinder from the side
        size = np.array([o.height if k == 2 else 2 * o.radius for k in (i, j)], float)
    return Rectangle(o.center[[i, j]] - size / 2, size[0], size[1], **style)


def draw_obstacles(ax: Any, scene: Any, i: int = 0, j: int = 1, alpha: float = 0.6) -> None:
    """Draw ``scene``'s obstacles on ``ax``, projected onto the axes ``i`` and ``j``.

    A sphere projects to a disk, a box to a rectangle, a 3-D cylinder (along z) to a disk
    seen from above and to a rectangle from the side. In a 3-D scene, an obstacle wholly
    below (or above) both the start and the goal along the axis the panel drops, such as
    the table under the Franka seen from above, is drawn as a dashed outline that neither
    covers the panel nor widens its limits, with its name in the legend.
    """
    dropped = next((k for k in range(scene.dim) if k not in (i, j)), None)
    filled = 0
    for o in scene.obstacles:
        if dropped is not None and _beyond(scene, o, dropped):
            where = (
                "below"
                if _extent(o, dropped, scene.dim)[1]
                <= min(scene.start[dropped], scene.goal[dropped])
                else "above"
            )
            ax.add_artist(
                _patch(
                    o,
                    scene,
                    i,
                    j,
                    fill=False,
                    edgecolor="tab:red",
                    linestyle="--",
                    lw=0.8,
                    alpha=0.7,
                    label=f"{o.name or o.shape} ({where} start and goal; outline)",
                )
            )
            continue
        ax.add_patch(
            _patch(
                o,
                scene,
                i,
                j,
                color="tab:red",
                alpha=alpha,
                label="obstacle" if filled == 0 else None,
            )
        )
        filled += 1


def _cycles(cycles: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"cycles 0-2, 5"``, at most about 40 characters."""
    runs: list[str] = []
    start = prev = cycles[0]
    for c in [*cycles[1:], None]:
        if c is not None and c == prev + 1:
            prev = c
            continue
        runs.append(f"{start}" if start == prev else f"{start}-{prev}")
        if c is not None:
            start = prev = c
    text = ", ".join(runs)
    if len(text) > 40:
        text = text[: text.rfind(",", 0, 40)] + ", ..."
    return ("cycle " if len(cycles) == 1 else f"{len(cycles)} cycles: ") + text


def _draw_trial(
    ax: Any, scene: Any, demos: Any, policy: Any, paths: list[tuple[Any, str]], i: int, j: int
) -> None:
    """One panel of a trial: mask, obstacles, demonstrations, paths by outcome, start and goal.

    The mask is shaded where feedback may act (mu = 1, the cells too few demonstrations
    cross) and left white where it is protected (mu = 0, :mod:`negfb_control.masks`); the
    legend says which is which. Paths are coloured by outcome, one legend entry per
    outcome naming its cycles, so a run of many cycles keeps a short legend.
    """
    import numpy as np
    from matplotlib.patches import Patch

    unit = _unit(scene)
    mask = getattr(policy, "mask", None)
    proxies = []  # legend entries without an artist of their own
    if mask is not None and scene.dim == 2:
        g = mask.grid
        ax.imshow(
            (~mask.protected).T.astype(float),
            origin="lower",
            extent=(g.lower[0], g.upper[0], g.lower[1], g.upper[1]),
            cmap="Blues",
            alpha=0.25,
            vmin=0,
            vmax=1.6,
            aspect="auto",
        )
        proxies.append(
            Patch(
                facecolor="tab:blue",
                alpha=0.25,
                edgecolor="none",
                label="shaded: feedback may act here",
            )
        )
        proxies.append(
            Patch(
                facecolor="white",
                edgecolor="0.6",
                lw=0.6,
                label="white: protected (the demonstrations' cells)",
            )
        )
    draw_obstacles(ax, scene, i, j)
    for k, d in enumerate(demos.demos):
        ax.plot(
            d.x[:, i],
            d.x[:, j],
            color="tab:blue",
            lw=1.2,
            label="demonstration" if k == 0 else None,
        )
    by_outcome: dict[tuple[str, bool], list[int]] = {}
    for c, (traj, status) in enumerate(paths):
        by_outcome.setdefault((status, traj is None), []).append(c)
        if traj is None:  # the generator gave no path: nothing to draw, but the legend says so
            continue
        ax.plot(
            traj.x[:, i],
            traj.x[:, j],
            color=OUTCOME_COLOURS.get(status, "grey"),
            lw=2.0 if status == "success" else 1.0,
            alpha=0.9,
        )
    for (status, no_path), cycles in by_outcome.items():
        colour = "grey" if no_path else OUTCOME_COLOURS.get(status, "grey")
        ax.plot(
            [],
            [],
            color=colour,
            lw=2.0 if status == "success" and not no_path else 1.0,
            label=f"{status}{' (no path)' if no_path else ''}, {_cycles(cycles)}",
        )
    ax.plot(scene.start[i], scene.start[j], "ko", ms=4, label="start")
    ax.plot(scene.goal[i], scene.goal[j], "k*", ms=8, label="goal")
    ax.set_xlabel(f"{'xyz'[i]} ({unit})")
    ax.set_ylabel(f"{'xyz'[j]} ({unit})")
    grid = getattr(policy, "grid", None)
    if scene.dim == 2 and grid is not None:
        lo = np.minimum(grid.lower, np.minimum(scene.start, scene.goal))
        hi = np.maximum(grid.upper, np.maximum(scene.start, scene.goal))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
    else:
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(
        handles=handles + proxies, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0)
    )  # beside the paths


def plot_trials(
    scene: Any,
    trials: list[tuple[str, Any, Any, list[tuple[Any, str]]]],
    path: str | Path,
    title: str,
    root: str | Path | None = None,
) -> None:
    """Trials drawn in full, one row each, written as PNG (inside ``root`` if given).

    Parameters
    ----------
    scene
        The task's scene (a planar scene is drawn as it is, a 3-D one projected onto x-y and
        x-z, without the mask: a projection of 3-D cells would shade cells at every depth).
        Axes are labelled in its ``units``.
    trials
        Per trial: its title, its demonstrations, its policy (for the mask and the grid),
        and its paths as (Trajectory or None, outcome) in cycle order.
    path
        The PNG file.
    title
        Of the whole figure, drawn as plain text (names may hold ``$``).
    """
    from negfb_control.plotting import plain_text, style

    with style() as plt:
        pairs = [(0, 1)] if scene.dim == 2 else [(0, 1), (0, 2)]
        fig, axes = plt.subplots(
            len(trials),
            len(pairs),
            figsize=(9.0 * len(pairs), 4.2 * len(trials)),
            dpi=120,
            squeeze=False,
        )
        for row, (label, demos, policy, paths) in zip(axes, trials, strict=True):
            for ax, (i, j) in zip(row, pairs, strict=True):
                _draw_trial(ax, scene, demos, policy, paths, i, j)
                ax.set_title(label, fontsize=9)
        if title:
            fig.suptitle(textwrap.fill(title, 100), fontsize=10)
        plain_text(fig)
        fig.tight_layout()
        save_png(fig, path, root)


def plot_planar_trial(scene, demos, policy, paths, path: str | Path, title: str) -> None:  # noqa: ANN001
    """One trial: mask cells, obstacles, demonstrations, each generated path by outcome.

    ``paths`` is a list of (Trajectory, status) in cycle order (:func:`plot_trials` of one trial).
    """
    plot_trials(scene, [(title, demos, policy, paths)], path, "")


def plot_run(
    out: str | Path, config: Any, pool: Any, scene: Any, results: dict[str, Any], n_trials: int = 3
) -> list[Path]:
    """Write a finished run's ``success.png`` and ``trial.png`` into its folder ``out`` (confined to it).

    Parameters
    ----------
    out
        The run folder (its state files hold every cycle's path).
    config
        The run's settings with its hashes (:class:`negfb_control.runs.config.ExperimentConfig`).
    pool
        The demonstrations the trials drew from (each trial's are drawn again from its seed).
    scene
        The task's scene.
    results
        What :func:`negfb_control.runs.execute.run_experiment` returned.
    n_trials
        How many trials, from the first, ``trial.png`` draws.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out)
    what = f"{config.task}: {config.method}, selection {config.policy.selection}, {config.n_demos} demonstrations"
    plot_success(
        [(config.method, results)], out / "success.png", f"{what}; seed {config.seed}", out
    )
    shown = min(n_trials, config.trials)
    plot_run_trials(
        out,
        config,
        pool,
        scene,
        out / "trial.png",
        f"{what}: the first {shown} trial(s), every cycle's path",
        range(shown),
        out,
    )
    return [out / "success.png", out / "trial.png"]


def plot_run_trials(
    out: str | Path,
    config: Any,
    pool: Any,
    scene: Any,
    path: str | Path,
    title: str,
    trials: Iterable[int],
    root: str | Path | None = None,
) -> None:
    """Draw trials of the run in ``out`` in full (:func:`plot_trials`), from their state files.

    Each trial's paths are those its state file kept, and its demonstrations are drawn
    again from the pool with the trial's seed (:func:`negfb_control.runs.draw.trial_draw`),
    so the plot shows the run as it ran, without generating anything again. The PNG is
    written inside ``root`` if given.
    """
    from negfb_control.runs.draw import trial_draw
    from negfb_control.runs.folder import RunFolder

    panels = []
    for trial in trials:
        state = RunFolder(Path(out)).load_trial(config, trial)
        demos, _ = trial_draw(config, pool, trial)
        paths = [(p, r.status) for p, r in zip(state.paths, state.records, strict=True)]
        panels.append((f"trial {trial}", demos, state.policy, paths))
    plot_trials(scene, panels, path, title, root)
