"""A run's summary: what ``results.json`` and ``timings.json`` hold, and the table printed from it.

:func:`summarise` reads the trials' :class:`negfb_control.feedback.CycleRecord` lists
(success per cycle with its 95 % Wilson interval, solved-by, outcome counts, the
generator's word and, for a simulating executor, how each plan was executed);
:func:`timings` their medians; :func:`format_table` and :func:`execution_note` what the
command line prints.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from negfb_control._version import __version__
from negfb_control.feedback import CycleRecord
from negfb_control.runs.config import CODE_VERSION_FIELD, ExperimentConfig
from negfb_control.stats import wilson_interval

__all__ = [
    "summarise",
    "timings",
    "format_table",
    "EXECUTION_KINDS",
    "execution_kind",
    "execution_note",
]

#: How a simulating executor (Drake in process, the robot process, or the arm through
#: libfranka) dealt with a plan, by its record's ``details["drake"]``: the name each is
#: counted under in ``execution`` (a plan run on the arm counts as simulated).
EXECUTION_KINDS: dict[str, str] = {
    "simulated": "simulated",
    "hil": "simulated",
    "franka": "simulated",
    "skipped": "precheck",
    "refused": "limits",
    "not run": "no_plan",
}


def execution_kind(record: CycleRecord) -> str | None:
    """How a cycle's plan was executed, from its record.

    ``simulated``, stopped by the ``precheck``, refused for the arm's ``limits``, or
    ``no_plan`` (the generator or IK gave none); ``None`` for an executor that does not
    simulate (the point robots' and the Franka's FCL check).
    """
    if record.status == "generator_failed":
        return "no_plan"
    drake = record.details.get("drake")
    return EXECUTION_KINDS.get(drake) if isinstance(drake, str) else None


def summarise(config: ExperimentConfig, per_trial: list[list[CycleRecord]]) -> dict[str, Any]:
    """Summarise a run: success per cycle, its interval, outcomes, and the generator's word.

    success_rate[c] with its 95 % Wilson interval, solved_by[c], outcome counts per cycle,
    and ``plans``: the generator's status over all cycles (``ok``, or IPOPT's word for a
    solve that did not converge, or an error), so a table can say how many solves failed.
    With a simulating executor, ``execution[c]`` counts cycle c's plans by
    :func:`execution_kind` (``simulated``, ``precheck``, ``limits``, ``no_plan``).
    ``lost_successes`` counts the steps from a success to a failure at the next cycle: the
    policy is unchanged between them (a success teaches nothing), so each is a success the
    generator did not repeat (0 when a success is kept, on a deterministic executor).
    """
    n_cycles = config.cycles + 1
    success = np.array([[r.success for r in recs] for recs in per_trial], dtype=bool)
    statuses: list[dict[str, int]] = [{} for _ in range(n_cycles)]
    plans: dict[str, int] = {}  # the generator's word on every plan: "ok", or why there is none
    for recs in per_trial:
        for r in recs:
            statuses[r.cycle][r.status] = statuses[r.cycle].get(r.status, 0) + 1
            status = str(r.generator.get("status", "ok"))
            plans[status] = plans.get(status, 0) + 1
    solved = np.logical_or.accumulate(success, axis=1)
    n = len(per_trial)
    kinds = [[execution_kind(r) for r in recs] for recs in per_trial]
    execution = None
    if any(k is not None and k != "no_plan" for ks in kinds for k in ks):
        execution = [
            {name: 0 for name in ("simulated", "precheck", "limits", "no_plan")}
            for _ in range(n_cycles)
        ]
        for recs, ks in zip(per_trial, kinds, strict=True):
            for r, k in zip(recs, ks, strict=True):
                if k is not None:
                    execution[r.cycle][k] += 1
    extra = {"execution": execution} if execution is not None else {}
    return {
        "config": dict(config.to_json(), **{CODE_VERSION_FIELD: __version__}),
        "n_trials": n,
        **extra,
        "success_rate": success.mean(axis=0).round(6).tolist(),
        "success_interval": [
            [round(v, 6) for v in wilson_interval(int(k), n)] for k in success.sum(axis=0)
        ],
        "solved_by": solved.mean(axis=0).round(6).tolist(),
        "lost_successes": int((success[:, :-1] & ~success[:, 1:]).sum()),
        "outcomes": statuses,
        "plans": dict(sorted(plans.items())),
        "policy_bytes_final": int(np.median([recs[-1].policy_bytes for recs in per_trial])),
    }


def timings(per_trial: list[list[CycleRecord]]) -> dict[str, Any]:
    """What ``timings.json`` holds: the medians of the cycles' steps (s), None where none ran.

    A plan the generator gave again without solving (a kept success's, its record's
    ``generator["reused"]``) is not a plan's time: the generate median is of the others.
    """
    out: dict[str, Any] = {}
    for key in ("generate", "execute", "feedback"):
        values = [
            r.timings[key]
            for recs in per_trial
            for r in recs
            if not (key == "generate" and r.generator.get("reused"))
        ]
        out[f"{key}_median_s"] = float(np.median(values)) if values else None
    fb = [r.feedback["seconds"] for recs in per_trial for r in recs if r.feedback.get("seconds")]
    out["feedback_step_median_s"] = float(np.median(fb)) if fb else None
    return out


def format_table(results: dict[str, Any]) -> str:
    """A markdown table of success rate (with its 95 % Wilson interval) and solved-by per cycle."""
    rate, solved = results["success_rate"], results["solved_by"]
    head = "| cycle | " + " | ".join(str(c) for c in range(len(rate))) + " |"
    sep = "|---|" + "---|" * len(rate)
    row1 = "| success rate | " + " | ".join(f"{100 * r:.0f} %" for r in rate) + " |"
    rows = [head, sep, row1]
    if "success_interval" in results:
        rows.append(
            f"| 95 % interval ({results['n_trials']} trials) | "
            + " | ".join(
                f"{100 * lo:.0f} to {100 * hi:.0f}" for lo, hi in results["success_interval"]
            )
            + " |"
        )
    rows.append("| solved by then | " + " | ".join(f"{100 * s:.0f} %" for s in solved) + " |")
    for key, label in (
        ("simulated", "plans simulated"),
        ("precheck", "stopped by the pre-check"),
        ("limits", "refused for the arm's limits"),
        ("no_plan", "no plan"),
    ):
        if results.get("execution"):
            rows.append(
                f"| {label} | " + " | ".join(str(c[key]) for c in results["execution"]) + " |"
            )
    return "\n".join(rows)


def execution_note(results: dict[str, Any]) -> str | None:
    """One line when a simulating executor simulated none of the run's plans, saying why; else None."""
    execution = results.get("execution")
    if not execution or any(c["simulated"] for c in execution):
        return None
    labels = {
        "precheck": "stopped by the FCL pre-check",
        "limits": "refused for the arm's limits",
        "no_plan": "without a plan",
    }
    counts = {k: sum(c[k] for c in execution) for k in labels}
    why = ", ".join(f"{n} {labels[k]}" for k, n in counts.items() if n)
    return f"no plan of this run was simulated ({why})"
