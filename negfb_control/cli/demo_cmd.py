"""``negfb demo``: the main job on built-in defaults (the README's first command).

Runs the simple ambiguous task through PoE negative feedback against no feedback, draws
one trial's demonstrations, mask, failures and success, and writes a short report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from negfb_control.errors import InputError

__all__ = ["register"]


def _cmd(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from negfb_control.cli.wiring import load_task, make_executor, make_generator
    from negfb_control.experiment import ExperimentConfig, draw_demos, run_experiment
    from negfb_control.feedback import run_cycle
    from negfb_control.io import atomic_write_text
    from negfb_control.policies import build_policy
    from negfb_control.report import comparison_table, plot_planar_trial, plot_success

    out = Path(args.out)
    if (out / "report.md").exists() and not args.force:
        raise InputError(out, None, "already holds a demo report; pass --force to replace it or choose another --out")
    scene, pool, task = load_task("planar_simple", None, None, args.seed)
    rows = []
    for method in ("poe", "none"):
        config = ExperimentConfig(method=method, n_demos=2, cycles=5, trials=args.trials, seed=args.seed, task=task)
        run_dir = out / f"planar_simple_{method}"
        bar = tqdm(total=config.trials * 6, desc=f"planar_simple {method}", unit="cycle", file=sys.stderr,
                   disable=args.quiet)
        try:
            results = run_experiment(config, pool, make_generator("sample", scene), make_executor("check", scene),
                                     run_dir, resume=(run_dir / "config.json").exists(), progress=bar.update)
        finally:
            bar.close()
        rows.append(("PoE negative feedback" if method == "poe" else "no feedback", results))
    plot_success(rows, out / "success.png", "planar_simple, 2 demonstrations, mask 50 %")
    # one trial drawn in full
    rng = np.random.default_rng([args.seed, 0])
    demos = draw_demos(pool, 2, rng)
    policy = build_policy("poe", demos, None, int(rng.integers(2**31 - 1)))
    generator, executor = make_generator("sample", scene)(), make_executor("check", scene)()
    paths = []
    for cycle in range(6):
        _, plan, outcome = run_cycle(policy, generator, executor, np.random.default_rng([args.seed, 0, cycle, 1]), cycle)
        paths.append((plan.trajectory, outcome.status))
        if outcome.success:
            break
    plot_planar_trial(scene, demos, policy, paths, out / "trial.png",
                      "one trial: demonstrations (blue), mask-free cells (shaded), failures and the success")
    table = comparison_table(rows)
    report = (f"# negfb demo\n\nTask `planar_simple` (over or under one disk), 2 demonstrations per trial, "
              f"{args.trials} trials, seed {args.seed}. Success rate (%) of the policy after c feedback cycles:\n\n"
              f"{table}\n\n![success](success.png)\n\n![trial](trial.png)\n")
    atomic_write_text(out / "report.md", report)
    print(table)
    print(f"\nwritten: {out / 'report.md'}, {out / 'success.png'}, {out / 'trial.png'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job on built-in defaults: PoE feedback on the simple task, with plots",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", metavar="DIR", default="runs/demo", help="where the report and plots go")
    p.add_argument("--trials", type=int, default=30, help="trials per method")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--force", action="store_true", help="replace an earlier demo in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)
