"""Several runs of ``negfb benchmark scenes`` side by side: a table and a figure of the pooled rates.

    python -m benchmarks.compare_scenes "reach 0.6=runs/base" "reach 1.8=runs/r18" --out sweep.png

Each argument is ``LABEL=DIR``, ``DIR`` a folder written by ``negfb benchmark scenes`` (its
``summary.json``). For every kind the runs share, it prints one row per run: the pooled
success per cycle, the 95 % Wilson interval at c3 and at the last cycle, the trial count and
the successes lost, then the seeds whose per-cycle rates differ between the runs. ``--out``
draws the pooled rates with their intervals, one panel per kind and one line per run
(``negfb_control.report.plot_success``). Used to choose a setting on the tuning family (a sweep
of one option, the rest the same) and to set it beside the test family's runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["load_runs", "pooled_rows", "main"]


def load_runs(specs: list[str]) -> list[tuple[str, dict[str, Any]]]:
    """``(label, summary)`` of each ``LABEL=DIR`` (``DIR/summary.json``)."""
    runs = []
    for spec in specs:
        label, sep, folder = spec.partition("=")
        if not sep or not label or not folder:
            raise SystemExit(f"{spec!r}: expected LABEL=DIR")
        path = Path(folder) / "summary.json"
        if not path.is_file():
            raise SystemExit(f"{path}: no summary.json (not a `negfb benchmark scenes` folder?)")
        runs.append((label, json.loads(path.read_text())))
    return runs


def pooled_rows(
    runs: list[tuple[str, dict[str, Any]]], kind: str
) -> list[tuple[str, dict[str, Any]]]:
    """The runs' pooled results of ``kind`` as ``plot_success`` rows (``"label, kind"``)."""
    rows = []
    for label, summary in runs:
        pooled = summary["kinds"][kind]["pooled"]
        rows.append(
            (
                f"{label}, {kind}",
                {
                    "success_rate": pooled["rate"],
                    "success_interval": list(
                        zip(pooled["wilson_low"], pooled["wilson_high"], strict=True)
                    ),
                    "n_trials": pooled["n"][0],
                },
            )
        )
    return rows


def _table(runs: list[tuple[str, dict[str, Any]]], kind: str) -> str:
    """The markdown table of ``kind``: a row per run, then the seeds whose rates differ."""
    last = len(runs[0][1]["kinds"][kind]["pooled"]["rate"]) - 1
    lines = [f"## {kind}", ""]
    lines.append("| run | trials | " + " | ".join(f"c{c}" for c in range(last + 1)) + " | lost |")
    lines.append("|---|---:|" + "---:|" * (last + 2))
    for label, summary in runs:
        result = summary["kinds"][kind]
        p = result["pooled"]
        cells = [f"{100 * rate:.0f}" for rate in p["rate"]]
        for c in (3, last):
            if c <= last:
                cells[c] += f" [{100 * p['wilson_low'][c]:.0f}, {100 * p['wilson_high'][c]:.0f}]"
        lost = result.get("lost_successes", "")
        lines.append(f"| {label} | {p['n'][0]} | " + " | ".join(cells) + f" | {lost} |")
    per_seed = [
        {s["seed"]: s["success_rate"] for s in summary["kinds"][kind]["scenes"]}
        for _, summary in runs
    ]
    differing = [
        seed for seed in per_seed[0] if any(r.get(seed) != per_seed[0][seed] for r in per_seed[1:])
    ]
    lines += [
        "",
        f"seeds whose rates differ between the runs: {differing if differing else 'none'}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Print the comparison table of the runs; ``--out`` draws it."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="LABEL=DIR")
    parser.add_argument("--out", help="the figure (PNG, and SVG beside it)")
    parser.add_argument("--title", default="Pooled success per cycle")
    args = parser.parse_args(argv)
    runs = load_runs(args.runs)
    kinds = [k for k in runs[0][1]["kinds"] if all(k in s["kinds"] for _, s in runs)]
    if not kinds:
        raise SystemExit("the runs share no kind of scene")
    for kind in kinds:
        print(_table(runs, kind))
        print()
    if args.out:
        from negfb_control.report import plot_success

        rows = [row for kind in kinds for row in pooled_rows(runs, kind)]
        plot_success(rows, args.out, args.title)
        print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
