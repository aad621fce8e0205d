"""A person as the judge (the paper's human observer and manual selection).

:class:`HumanJudgeExecutor` wraps an executor (the Drake one): it runs the plan, writes the
replay HTML of the recording (:mod:`sims.replay`) and prints its link, then asks whether
the run succeeded and, optionally, which part failed, as a phase range ``a-b`` in [0, 1]
of the planned trajectory. The person's verdict replaces the automatic one:

- "yes": ``"success"``;
- "no": the automatic failure status if there was one, else ``"execution_failed"``, with
  ``where["judge"] = "human"`` and, if a part was named, ``Outcome.manual_range =
  (start, stop)`` (sample indices ``[start, stop)`` of ``plan.trajectory``) for the
  ``manual`` selection (``policy.add_failure(trajectory, manual_range)``).

The automatic verdict stays in ``details["auto_status"]``.

With no one to answer (standard input closed, or at its end), the run stops with an
:class:`negfb_control.errors.InputError` rather than record a verdict: an outcome nobody
gave would enter the run's data as a person's judgement. :func:`check_stdin_open` refuses
a closed standard input before a run starts; reaching its end mid-run stops after the
last completed cycle, which is kept (``--resume`` continues from it).

Public API: :class:`HumanJudgeExecutor`, :func:`make_judged_executor`,
:func:`parse_phase_range`, :func:`check_stdin_open`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from negfb_control.interfaces import Executor, Outcome, Plan
from negfb_control.scene import Scene

__all__ = [
    "HumanJudgeExecutor",
    "make_judged_executor",
    "parse_phase_range",
    "check_stdin_open",
    "JUDGES",
]

JUDGES = ("auto", "human")


def parse_phase_range(text: str, n_samples: int) -> tuple[int, int] | None:
    """``"a-b"`` (phases in [0, 1]) to a sample range ``[start, stop)``; blank gives None.

    Raises
    ------
    ValueError
        For anything else, or a range outside [0, 1] or empty.
    """
    text = text.strip()
    if not text:
        return None
    parts = text.replace(",", "-").split("-")
    if len(parts) != 2:
        raise ValueError(f"expected a phase range like 0.3-0.6, got {text!r}")
    a, b = (float(p) for p in parts)
    if not (0.0 <= a < b <= 1.0):
        raise ValueError(f"a phase range needs 0 <= a < b <= 1, got {a}-{b}")
    start = int(math.floor(a * (n_samples - 1)))
    stop = min(n_samples, int(math.ceil(b * (n_samples - 1))) + 1)
    return start, max(stop, start + 1)


def check_stdin_open(option: str = "--judge human") -> None:
    """Refuse (``InputError``) to start a human-judged run when standard input is closed."""
    import sys

    from negfb_control.errors import InputError

    if sys.stdin is None or sys.stdin.closed:
        raise InputError(
            option,
            None,
            "asks a person for each verdict, but standard input is closed; "
            "run it at a terminal, or use --judge auto",
        )


def _no_answer(question: str) -> Exception:
    from negfb_control.errors import InputError

    return InputError(
        "--judge human",
        None,
        f"standard input ended while asking {question.strip()!r}: no one "
        "to judge the run; completed cycles are kept, resume with --resume at a terminal",
    )


@dataclass
class HumanJudgeExecutor:
    """Ask a person for the verdict on each run of ``inner`` (see the module docstring)."""

    inner: Executor
    ask: Callable[[str], str] = input
    say: Callable[[str], None] = print
    write_html: bool = True
    replay_kwargs: dict[str, Any] = field(default_factory=dict)

    def _link(self, auto: Outcome) -> str | None:
        rec = auto.details.get("recording")
        if not rec or not self.write_html:
            return None
        from sims.replay import load_recording, replay

        html = Path(rec).with_suffix(".html")
        replay(load_recording(rec), html, **self.replay_kwargs)
        return html.resolve().as_uri()

    def _ask(self, question: str) -> str:
        try:
            return self.ask(question)
        except EOFError:
            raise _no_answer(question) from None

    def execute(self, plan: Plan) -> Outcome:
        """Run ``plan`` on the inner executor, then ask the person for the verdict.

        A plan that failed before it ran (``generator_failed`` or ``execution_failed``
        without a recording) keeps the automatic outcome. Otherwise the person says
        whether the run succeeded and, if not, may name the failed part as a phase range
        (the outcome's ``manual_range``); a failure that the automatic judge called a
        success becomes ``execution_failed``.

        Parameters
        ----------
        plan : Plan
            The plan to execute.

        Returns
        -------
        Outcome
            The person's verdict; ``details`` keep the automatic status (``auto_status``).

        Raises
        ------
        negfb_control.errors.InputError
            If standard input ends before the person answers (no verdict is invented).
        """
        auto = self.inner.execute(plan)
        if (
            auto.status in ("generator_failed", "execution_failed")
            and "recording" not in auto.details
        ):
            return auto  # nothing was run: nothing to judge
        link = self._link(auto)
        self.say(
            f"run finished (automatic verdict: {auto.status}); replay: {link or 'no recording'}"
        )
        while True:
            answer = self._ask("Did the run succeed? [y/n] ").strip().lower()
            if answer in ("y", "yes", "n", "no"):
                break
            self.say("please answer y or n")
        details = dict(auto.details, auto_status=auto.status, judge="human")
        if answer.startswith("y"):
            return Outcome("success", {}, auto.min_clearance, details)
        n = len(plan.trajectory.t) if plan.trajectory is not None else 0
        where = dict(auto.where, judge="human")
        manual: tuple[int, int] | None = None
        while n > 1:
            text = self._ask(
                "Which part failed? phase range a-b in [0, 1], blank to let the selection choose: "
            )
            try:
                manual = parse_phase_range(text, n)
            except ValueError as exc:
                self.say(str(exc))
                continue
            break
        status = auto.status if not auto.success else "execution_failed"
        return Outcome(status, where, auto.min_clearance, details, manual_range=manual)


def make_judged_executor(scene: Scene, judge: str = "auto", **kwargs: Any) -> Executor:
    """The Drake executor, judged by Drake's contacts (``"auto"``) or by a person (``"human"``).

    ``kwargs`` go to :func:`sims.drake_executor.make_drake_executor`.
    """
    from sims.drake_executor import make_drake_executor

    if judge not in JUDGES:
        raise ValueError(f"judge must be one of {', '.join(JUDGES)}, got {judge!r}")
    inner = make_drake_executor(scene, **kwargs)
    return inner if judge == "auto" else HumanJudgeExecutor(inner)
