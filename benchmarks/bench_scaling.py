"""How the feedback step and the stored policy scale with the dataset: PoE against negative
weighting, from 10 to 1,000 demonstrations.

    python -m benchmarks.bench_scaling --out docs/bench-scaling.json --plot docs/scaling.png

Demonstrations: planar over/under paths of 100 samples (as ``planar_simple``). For each
size, both policies are fitted, then one failure (straight through the middle) is fed
back; the feedback step is timed (median of ``--repeats``), and the stored bytes are read
part by part from ``policy.nbytes()`` beside the dataset's own bytes.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from negfb_control.data import DemoSet, Trajectory
from negfb_control.io import atomic_write_json
from negfb_control.policies import PolicyConfig, build_policy

SIZES = (10, 30, 100, 300, 1000)


def planar_demos(n: int, rng: np.random.Generator, n_steps: int = 100) -> DemoSet:
    demos = []
    for i in range(n):
        t = np.linspace(0, 1, n_steps)
        side = 1.0 if i % 2 else -1.0
        y = 3.0 + side * rng.uniform(1.7, 2.3) * np.sin(np.pi * t) ** 0.8
        x = np.column_stack([0.5 + 9 * t, y]) + rng.normal(0, 0.02, (n_steps, 2))
        demos.append(Trajectory(t, x))
    return DemoSet(tuple(demos))


def _median_step(
    method: str, demos: DemoSet, failure: Trajectory, repeats: int
) -> tuple[float, dict[str, int]]:
    times, parts = [], {}
    for _ in range(repeats):
        policy = build_policy(method, demos, PolicyConfig(), 0)
        t0 = time.perf_counter()
        policy.add_failure(failure)
        times.append(time.perf_counter() - t0)
        parts = policy.nbytes()
    return statistics.median(times), parts


def run(sizes: tuple[int, ...] = SIZES, repeats: int = 5) -> dict[str, object]:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 100)
    failure = Trajectory(t, np.column_stack([0.5 + 9 * t, 3.0 + 0.1 * np.sin(3 * t)]))
    rows = []
    for n in sizes:
        demos = planar_demos(n, rng)
        poe_s, poe_parts = _median_step("poe", demos, failure, repeats)
        nw_s, nw_parts = _median_step("nw", demos, failure, max(1, repeats if n <= 100 else 2))
        rows.append(
            {
                "n_demos": n,
                "dataset_bytes": demos.nbytes(),
                "poe_step_s": poe_s,
                "nw_step_s": nw_s,
                "poe_bytes": int(sum(poe_parts.values())),
                "nw_bytes": int(sum(nw_parts.values())),
                "poe_parts": poe_parts,
                "nw_parts": nw_parts,
                "speedup": nw_s / poe_s,
            }
        )
        print(
            f"{n:5d} demos: PoE step {1e3 * poe_s:8.2f} ms, {rows[-1]['poe_bytes']:7d} B | "
            f"NW step {1e3 * nw_s:9.1f} ms, {rows[-1]['nw_bytes']:9d} B | dataset {demos.nbytes():9d} B | "
            f"NW/PoE {nw_s / poe_s:7.1f} x",
            flush=True,
        )
    return {"rows": rows, "repeats": repeats}


def plot(results: dict[str, object], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from negfb_control.report import save_png

    rows = results["rows"]
    n = [r["n_demos"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5), dpi=120)
    a.loglog(n, [1e3 * r["poe_step_s"] for r in rows], "o-", label="PoE")
    a.loglog(n, [1e3 * r["nw_step_s"] for r in rows], "s-", label="negative weighting")
    a.set_xlabel("demonstrations")
    a.set_ylabel("feedback step (ms)")
    a.legend()
    a.grid(alpha=0.3, which="both")
    b.loglog(n, [r["poe_bytes"] for r in rows], "o-", label="PoE policy")
    b.loglog(n, [r["nw_bytes"] for r in rows], "s-", label="negative weighting")
    b.loglog(n, [r["dataset_bytes"] for r in rows], "k--", label="the dataset")
    b.set_xlabel("demonstrations")
    b.set_ylabel("stored bytes")
    b.legend()
    b.grid(alpha=0.3, which="both")
    fig.tight_layout()
    save_png(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/bench-scaling.json"))
    parser.add_argument("--plot", type=Path, default=Path("docs/scaling.png"))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    args = parser.parse_args(argv)
    results = run(tuple(args.sizes), args.repeats)
    atomic_write_json(args.out, results)
    plot(results, args.plot)
    print(f"written: {args.out}, {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
