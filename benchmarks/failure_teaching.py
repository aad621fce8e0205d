"""What one failure teaches: each failure and the plan after it, read from finished run folders.

For every failed cycle c whose trial went on to cycle c + 1 under the policy that learned
from it, this reads the trial's state (its paths and its final policy, whose k-th avoidance
factor is the one learned from the trial's k-th taught failure) and measures:

- ``mu_contact``: the mask's value mu at the failed path's contact point (0: a protected
  cell, where the failure cannot teach at all);
- ``factor_failed``: the new factor's value on the failed path at the contact (1 - beta mu
  pi / peak: how strongly the failure itself is pushed away, 0 is fully);
- ``moved`` and ``moved_sigma``: how far the next path lies from the failed one at the
  contact's phase, in metres (scene units) and in standard deviations of the
  demonstrations' spread Sigma+ at that phase along the displacement;
- ``factor_next``: the same factor on the next path at that phase: near 1 means the next
  path has left the factor's reach, low means it still sits where the factor pushes;
- the next cycle's outcome, and whether it touched the same obstacle again.

A repeat contact whose next path left the factor's reach (``factor_next`` near 1, small
``moved_sigma``) says the reach is too short for that obstacle; one whose next path sits
deep in the factor (low ``factor_next``) says the rest of the cost (the positive expert's
pull, the smoothness) outweighs it; a contact at mu near 0 says the mask protected it.

    python -m benchmarks.failure_teaching RUNS_ROOT [RUNS_ROOT ...] --out teaching.json

``RUNS_ROOT`` is any folder holding run folders (``negfb benchmark scenes --out``, or a
``negfb feedback --out``); every ``config.json`` below it with trial states is read.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from negfb_control.data import Trajectory
from negfb_control.experts import AvoidanceExpert
from negfb_control.gmm import logsumexp
from negfb_control.io import atomic_write_json
from negfb_control.runs.folder import RunFolder, TrialState

#: A factor value above this on the next path counts as "out of the factor's reach".
OUT_OF_REACH = 0.9


def paired_factor(
    expert: AvoidanceExpert, t: NDArray[np.float64], x: NDArray[np.float64], mu: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The factor clip(1 - beta mu pi / peak, 0, 1) at paired phases and points: shape (n,)."""
    terms, _ = expert.paired_log_terms(t, x)
    ratio = np.exp(logsumexp(terms, axis=1))
    return np.clip(expert.raw_factor(ratio, mu), 0.0, 1.0)


def _at_phase(path: Trajectory, phase: float) -> NDArray[np.float64]:
    """The path's position at ``phase``, linearly interpolated per axis."""
    return np.array([np.interp(phase, path.t, path.x[:, d]) for d in range(path.x.shape[1])])


def _contact_phase(path: Trajectory, where: dict[str, Any]) -> float | None:
    """The phase of the path's point nearest the contact point ``where["point"]`` (None if none)."""
    point = where.get("point")
    if point is None or len(point) != path.x.shape[1]:
        return None
    return float(path.t[np.argmin(np.linalg.norm(path.x - np.asarray(point, float), axis=1))])


def failure_pairs(state: TrialState) -> Iterator[dict[str, Any]]:
    """One row per taught collision followed by another cycle under the policy that learned it."""
    factors = list(getattr(state.policy, "factors", ()))
    taught = 0
    for c, record in enumerate(state.records):
        if not record.feedback:  # nothing taught: a success, or a failure with no path
            continue
        k, taught = taught, taught + 1
        path = state.paths[c]
        if c + 1 >= len(state.records) or path is None or k >= len(factors):
            continue
        nxt, nxt_path = state.records[c + 1], state.paths[c + 1]
        row: dict[str, Any] = {
            "cycle": c,
            "outcome": record.status,
            "obstacle": record.where.get("obstacle"),
            "body": record.where.get("body"),
            "next_outcome": nxt.status,
            "next_obstacle": nxt.where.get("obstacle"),
            "next_body": nxt.where.get("body"),
            "min_clearance": record.min_clearance,
            "next_min_clearance": nxt.min_clearance,
        }
        row["repeat"] = nxt.status == record.status == "collision" and (
            row["next_obstacle"] == row["obstacle"]
        )
        phase = _contact_phase(path, record.where)
        if phase is None or nxt_path is None:
            yield row
            continue
        expert = factors[k]
        here = _at_phase(path, phase)
        there = _at_phase(nxt_path, phase)
        mu = state.policy.mu(np.stack([here, there]))
        f = paired_factor(expert, np.array([phase, phase]), np.stack([here, there]), mu)
        spread = state.policy.positive.spread(np.array([phase]))[0]
        step = there - here
        norm = float(np.linalg.norm(step))
        along = step / norm if norm > 0 else np.eye(len(step))[0]
        sigma = float(np.sqrt(along @ spread @ along))
        row.update(
            phase=phase,
            mu_contact=float(mu[0]),
            factor_failed=float(f[0]),
            factor_next=float(f[1]),
            moved=norm,
            moved_sigma=norm / sigma if sigma > 0 else None,
            sigma=sigma,
            beta=float(expert.beta),
        )
        yield row


def run_folders(roots: list[Path]) -> Iterator[RunFolder]:
    """Every run folder (a ``config.json`` beside a ``state`` folder) below ``roots``."""
    for root in roots:
        for config in sorted(root.rglob("config.json")):
            folder = RunFolder(config.parent)
            if folder.state_folder.is_dir():
                yield folder


def collect(roots: list[Path]) -> list[dict[str, Any]]:
    """The rows of every trial of every run folder below ``roots``, each naming its run and trial."""
    rows = []
    for folder in run_folders(roots):
        config = json.loads(folder.config_file.read_text())
        for trial in range(int(config["trials"])):
            if not folder.has_state(trial):
                continue
            state = folder.read_trial(trial)
            for row in failure_pairs(state):
                rows.append({"run": str(folder.path), "trial": trial, **row})
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and medians over the rows: how many failures repeat, and why, by the measures above."""
    measured = [r for r in rows if "factor_next" in r]
    repeats = [r for r in measured if r["repeat"]]

    def median(values: list[float | None]) -> float | None:
        kept = [v for v in values if v is not None]
        return float(np.median(kept)) if kept else None

    def part(group: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "n": len(group),
            "masked_at_contact (mu < 0.5)": sum(r["mu_contact"] < 0.5 for r in group),
            "next path out of reach (factor > 0.9)": sum(
                r["factor_next"] > OUT_OF_REACH for r in group
            ),
            "median mu at contact": median([r["mu_contact"] for r in group]),
            "median factor on the failed path": median([r["factor_failed"] for r in group]),
            "median factor on the next path": median([r["factor_next"] for r in group]),
            "median moved (units)": median([r["moved"] for r in group]),
            "median moved (sigma+)": median([r["moved_sigma"] for r in group]),
        }

    escaped = [r for r in measured if r["next_outcome"] == "success"]
    return {
        "failures followed by a cycle": len(rows),
        "measured (contact point on the path)": len(measured),
        "next cycle succeeded": len(escaped),
        "next cycle hit the same obstacle": len(repeats),
        "repeats": part(repeats),
        "escapes": part(escaped),
        "all": part(measured),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", type=Path, help="folders holding run folders")
    parser.add_argument("--out", type=Path, required=True, help="JSON file for rows and summary")
    args = parser.parse_args(argv)
    rows = collect(args.roots)
    if not rows:
        print(f"failure_teaching: no taught failure below {args.roots}", file=sys.stderr)
        return 2
    summary = summarise(rows)
    atomic_write_json(args.out, {"summary": summary, "rows": rows})
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
