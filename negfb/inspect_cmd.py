"""``negfb inspect``: the demonstrations, the GMR mean and the mask, before anything runs.

It plots the demonstrations, the GMR mean with its spread and the mask, and flags where the
mean runs between behaviours (a collision predictable before anything runs).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from negfb.help import DefaultsHelpFormatter
from negfb.wiring import TASKS
from negfb_control.errors import InputError
from negfb_control.masks import MASK_THRESHOLD

__all__ = ["register"]


def _plot(scene, demos, policy, profile, segments, path: Path) -> None:  # noqa: ANN001
    import numpy as np

    from negfb_control.plotting import plain_text, pyplot
    from negfb_control.report import save_png

    plt = pyplot()  # Agg, whatever MPLBACKEND holds (before any other matplotlib import)
    from matplotlib.patches import Circle, Rectangle

    pairs = [(0, 1)] if scene.dim == 2 else [(0, 1), (0, 2)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(6.5 * len(pairs), 4.2), dpi=120, squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        if policy.mask is not None and scene.dim == 2:
            g = policy.mask.grid
            ax.imshow(
                (~policy.mask.protected).T.astype(float),
                origin="lower",
                cmap="Blues",
                alpha=0.25,
                extent=(g.lower[0], g.upper[0], g.lower[1], g.upper[1]),
                vmin=0,
                vmax=1.6,
                aspect="auto",
            )
        for o in scene.obstacles:
            if o.shape == "box":
                lo = o.center[[i, j]] - o.size[[i, j]] / 2
                ax.add_patch(Rectangle(lo, o.size[i], o.size[j], color="tab:red", alpha=0.4))
            else:
                ax.add_patch(Circle(o.center[[i, j]], o.radius, color="tab:red", alpha=0.4))
        for k, d in enumerate(demos.demos):
            ax.plot(
                d.x[:, i],
                d.x[:, j],
                color="tab:blue",
                lw=0.8,
                alpha=0.7,
                label="demonstrations" if k == 0 else None,
            )
        m, s = profile.mean, np.sqrt(profile.covariance[:, j, j])
        ax.plot(m[:, i], m[:, j], color="black", lw=1.5, label="GMR mean")
        ax.fill_between(
            m[:, i], m[:, j] - 2 * s, m[:, j] + 2 * s, color="grey", alpha=0.2, label="mean ± 2 sd"
        )
        for n, (a, b) in enumerate(segments):
            ax.plot(
                m[a:b, i],
                m[a:b, j],
                color="tab:red",
                lw=3,
                label="mean between behaviours" if n == 0 else None,
            )
        ax.set_xlabel(f"{'xyz'[i]} ({scene.units})")
        ax.set_ylabel(f"{'xyz'[j]} ({scene.units})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
    fig.suptitle(
        f"{scene.name}: {len(demos)} demonstrations; {len(segments)} ambiguous segment(s) flagged",
        fontsize=9,
    )
    plain_text(fig)  # the scene's name is drawn as given, never as mathtext
    fig.tight_layout()
    save_png(fig, path)


def _cmd(args: argparse.Namespace) -> int:
    import numpy as np

    from negfb.wiring import load_task
    from negfb_control.ambiguity import ambiguity_profile, flag_segments
    from negfb_control.policies import PolicyConfig, SettingError, build_policy

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(out, None, "the plot must be a .png file")
    if args.components < 1:
        raise InputError("--components", None, f"must be at least 1, got {args.components}")
    if not 0.0 < args.valley <= 1.0:
        raise InputError("--valley", None, f"is a fraction in (0, 1], got {args.valley}")
    if args.separation < 0.0:
        raise InputError("--separation", None, f"must be non-negative, got {args.separation}")
    try:
        config = PolicyConfig(n_components=args.components, threshold=args.threshold)
    except SettingError as exc:
        option = {"n_components": "--components", "threshold": "--threshold"}.get(
            exc.setting, "options"
        )
        raise InputError(option, None, str(exc)) from None
    scene, demos, task = load_task(args.task, args.scene, args.demos, args.seed)
    try:
        policy = build_policy("none", demos, config, 0)
    except ValueError as exc:  # e.g. more components than samples
        raise InputError(
            args.demos or task, None, f"cannot fit {args.components} components: {exc}"
        ) from None
    t = np.linspace(0, 1, 200)
    profile = ambiguity_profile(policy.positive.gmm, t)
    extent = np.ptp(np.vstack([d.x for d in demos.demos]), axis=0).max()
    segments = flag_segments(profile, args.valley, args.separation * extent)
    clearance = scene.clearance(profile.mean) - scene.robot_radius if scene.obstacles else None
    print(f"{task}: {len(demos)} demonstrations, K = {args.components}")
    if not segments:
        print("no ambiguity flagged: the GMR mean stays in the demonstrations' density")
    for a, b in segments:
        lo, hi = profile.mean[a:b].min(axis=0), profile.mean[a:b].max(axis=0)
        note = ""
        if clearance is not None and clearance[a:b].min() < 0:
            note = "  <- the mean collides here"
        print(
            f"  phase {t[a]:.2f}-{t[b - 1]:.2f}: mean from {np.round(lo, 3).tolist()} to {np.round(hi, 3).tolist()}, "
            f"valley ratio down to {profile.valley[a:b].min():.3f}{note}"
        )
    _plot(scene, demos, policy, profile, segments, out)
    print(f"plot: {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``inspect`` subcommand to ``sub``, the ``negfb`` parser's subcommands."""
    p = sub.add_parser(
        "inspect",
        help="plot demonstrations, GMR mean and mask; flag where the mean runs between behaviours",
        description="Before anything runs: fit the positive model to the demonstrations, plot them "
        "with the GMR mean, its spread and the mask, and list the phases where the mean "
        "runs between behaviours (where it collides, if it does).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--task", choices=TASKS, help="a bundled task; give --task or --scene")
    p.add_argument("--scene", metavar="FILE", help="a scene TOML file instead of --task")
    p.add_argument(
        "--demos", metavar="FILE", help="demonstrations (CSV or NPZ); default: the bundled pool"
    )
    p.add_argument("--out", metavar="FILE", default="inspect.png", help="the plot (PNG)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing plot, or write one inside a run's folder",
    )
    p.add_argument("--components", type=int, default=8, help="components of the positive GMM")
    p.add_argument(
        "--threshold", type=float, default=MASK_THRESHOLD, help="mask threshold in percent"
    )
    p.add_argument(
        "--valley",
        type=float,
        default=0.25,
        help="flag phases where the density at the mean is below this fraction of that at the best mode",
    )
    p.add_argument(
        "--separation",
        type=float,
        default=0.05,
        help="ignore modes closer than this fraction of the demonstrations' extent",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the bundled demonstration generator"
    )
    p.set_defaults(func=_cmd)
