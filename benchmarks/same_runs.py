"""Do two runs of the same settings under different code give the same outcomes? Cycle by cycle.

    python -m benchmarks.same_runs BEFORE AFTER [--out FILE]

``BEFORE`` and ``AFTER`` are run folders (``negfb feedback --out``) or folders of them
(``negfb benchmark scenes --out``, ``negfb experiment --out``): every ``cycles.jsonl``
under ``BEFORE`` is matched with the one at the same place under ``AFTER``, and their
records by (trial, cycle). For a change that should alter a plan only at rounding (a
derivative computed another way, compiled code), this counts the records with the same
outcome, lists those without, and gives the largest difference of the minimum clearance
(scene units) and the largest relative difference of the kept path's cost. A folder or a
record present on one side only is an error, named: the runs are not the same runs.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

__all__ = ["compare_runs", "main"]


def _records(path: Path) -> dict[tuple[int, int], dict[str, Any]]:
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            out[int(r["trial"]), int(r["cycle"])] = r
    return out


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


def compare_runs(before: Path, after: Path) -> dict[str, Any]:
    """The cycle records of two run trees side by side (see the module docstring).

    Raises
    ------
    ValueError
        When the trees do not hold the same runs, or the same records.
    """
    logs = sorted(before.rglob("cycles.jsonl"))
    if not logs:
        raise ValueError(f"{before}: holds no cycles.jsonl")
    theirs = {p.relative_to(after) for p in after.rglob("cycles.jsonl")}
    ours = {p.relative_to(before) for p in logs}
    if ours != theirs:
        only = sorted(str(p) for p in ours ^ theirs)
        raise ValueError(f"{before} and {after} hold other runs: {', '.join(only[:5])}")
    n = same = 0
    clearance = cost = 0.0
    differ = []
    for log in logs:
        where = log.relative_to(before)
        a, b = _records(log), _records(after / where)
        if a.keys() != b.keys():
            raise ValueError(f"{where}: the runs hold other (trial, cycle) records")
        for key in sorted(a):
            x, y = a[key], b[key]
            n += 1
            if x["outcome"] == y["outcome"]:
                same += 1
            else:
                differ.append(
                    {
                        "run": str(where.parent),
                        "trial": key[0],
                        "cycle": key[1],
                        "before": x["outcome"],
                        "after": y["outcome"],
                    }
                )
            ca, cb = _number(x.get("min_clearance")), _number(y.get("min_clearance"))
            if ca is not None and cb is not None:
                clearance = max(clearance, abs(ca - cb))
            ka = _number((x.get("generator") or {}).get("cost"))
            kb = _number((y.get("generator") or {}).get("cost"))
            if ka is not None and kb is not None and ka != kb:
                cost = max(cost, abs(ka - kb) / max(abs(ka), abs(kb)))
    return {
        "runs": len(logs),
        "records": n,
        "same_outcome": same,
        "different": differ,
        "max_clearance_difference": clearance,
        "max_relative_cost_difference": cost,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="also write the result as JSON")
    args = parser.parse_args(argv)
    try:
        r = compare_runs(args.before, args.after)
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"same_runs: error: {exc}")
        return 2
    print(
        f"{r['runs']} runs, {r['records']} cycle records, the same outcome in "
        f"{r['same_outcome']}; largest clearance difference {r['max_clearance_difference']:.2g}, "
        f"largest relative cost difference {r['max_relative_cost_difference']:.2g}"
    )
    for d in r["different"]:
        print(f"  differs: {d}")
    if args.out is not None:
        from negfb_control.io import atomic_write_text

        atomic_write_text(args.out, json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
