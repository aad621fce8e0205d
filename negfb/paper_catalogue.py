"""The paper's experiments as data: the groups of runs, and the paper's figures beside ours.

``negfb experiment`` (:mod:`negfb.experiment_cmd`) runs what this module
lists and writes the report; nothing here runs anything or writes a file.

- :data:`GROUPS`: each group of runs (:class:`Group`) is one of the paper's figures; each
  run (:class:`RunSpec`) is an ordinary ``negfb feedback`` run, or a positive-only
  baseline, in the folder ``OUT/GROUP/RUN_NAME``. Labels are the rows of the group's table
  and name the run folders, so a label once used must not change (finished runs are found
  by it, ``--resume``).
- :data:`PAPER_FIGURES`: each figure the paper reports (:class:`PaperFigure`): what it is,
  the paper's value, and how ours is read from the finished runs (a :class:`RunReader`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Protocol

from negfb.wiring import EXECUTORS, GENERATORS, TASKS
from negfb_control.masks import MASK_THRESHOLD, SELECTIONS
from negfb_control.settings import METHODS, READOUTS

if TYPE_CHECKING:
    from negfb_control.feedback import CycleRecord

__all__ = [
    "RunSpec",
    "Group",
    "GROUPS",
    "METHOD_NAMES",
    "method_label",
    "run_name",
    "RunReader",
    "PaperFigure",
    "PAPER_FIGURES",
    "MISSION_ROWS",
    "PAPER_ROBOT_DATASET_BYTES",
    "PAPER_ROBOT_POE_BYTES",
    "EFFICIENCY_GROUP",
    "EFFICIENCY_DEMOS",
]

#: The table label of each feedback method (the paper's names, and TLFSD's); the methods the groups compare.
METHOD_NAMES: Mapping[str, str] = MappingProxyType(
    {"poe": "PoE", "moe": "MoE", "nw": "neg. weighting", "none": "no feedback", "tlfsd": "TLFSD"}
)

#: The paper's four methods, in every methods group.
_PAPER_METHODS: tuple[str, ...] = ("poe", "moe", "nw", "none")
#: The planar methods groups add TLFSD (Hertel & Ahmadzadeh 2021), learning from failures by optimisation.
_PLANAR_METHODS: tuple[str, ...] = (*_PAPER_METHODS, "tlfsd")

#: The paper's robot memory figure: bytes of stored demonstrations (which negative weighting
#: keeps) against bytes of PoE state after feedback.
PAPER_ROBOT_DATASET_BYTES = 8768
PAPER_ROBOT_POE_BYTES = 512

#: The report's efficiency section compares PoE with negative weighting in this group's
#: runs with these numbers of demonstrations.
EFFICIENCY_GROUP = "simple_methods"
EFFICIENCY_DEMOS: tuple[int, ...] = (2, 8)


def run_name(label: str) -> str:
    """Return the folder of a run inside its group's folder, made from its label (never from user input).

    Parameters
    ----------
    label
        The run's row label, e.g. ``"mask 50 %"``.

    Returns
    -------
    str
        The label with spaces as ``_``, ``%`` as ``pct``, commas and full stops dropped
        (``"mask_50_pct"``).
    """
    return label.replace(" ", "_").replace(",", "").replace("%", "pct").replace(".", "")


def method_label(method: str, n_demos: int | None = None) -> str:
    """Return the row label of a method's run: ``"PoE"``, or ``"PoE, 2 demos"`` in a group that varies them."""
    return METHOD_NAMES[method] if n_demos is None else f"{METHOD_NAMES[method]}, {n_demos} demos"


@dataclass(frozen=True)
class RunSpec:
    """One run of a group: a task and the settings of ``negfb feedback`` that differ from its defaults.

    The policy is the scene's (``wiring.scene_policy_config``) with ``selection``,
    ``threshold`` and ``readout`` set here. With ``baseline`` set, the run is that positive-only baseline
    of :mod:`negfb_control.baselines` (with ``method`` ``"none"``) instead of a feedback run.
    """

    label: str
    task: str
    method: str
    n_demos: int
    selection: str = "mask"
    threshold: float = MASK_THRESHOLD
    generator: str = "sample"
    executor: str = "check"
    baseline: str | None = None
    readout: str = "moment"

    def __post_init__(self) -> None:
        for field, value, known in (
            ("task", self.task, TASKS),
            ("method", self.method, METHODS),
            ("selection", self.selection, SELECTIONS),
            ("generator", self.generator, GENERATORS),
            ("executor", self.executor, EXECUTORS),
            ("readout", self.readout, READOUTS),
        ):
            if value not in known:
                raise ValueError(
                    f"run {self.label!r}: {field} must be one of {', '.join(known)}, got {value!r}"
                )
        if not self.label or not run_name(self.label):
            raise ValueError("a run needs a label (it names the run's folder)")
        if self.n_demos < 1:
            raise ValueError(f"run {self.label!r}: n_demos must be at least 1, got {self.n_demos}")
        if self.baseline is not None:
            from negfb_control.baselines import BASELINES

            if self.baseline not in BASELINES:
                raise ValueError(
                    f"run {self.label!r}: baseline must be one of {', '.join(BASELINES)}, "
                    f"got {self.baseline!r}"
                )
            if self.method != "none":
                raise ValueError(
                    f"run {self.label!r}: a baseline learns nothing from failures; method must be 'none'"
                )

    @property
    def run_name(self) -> str:
        """The run's folder inside its group's folder (:func:`run_name` of the label)."""
        return run_name(self.label)


@dataclass(frozen=True)
class Group:
    """A named group of runs, one of the paper's figures: one table and one plot.

    ``robot`` groups run the Franka in Drake and take their own trial count
    (``negfb experiment --robot-trials``).
    """

    name: str
    title: str
    runs: tuple[RunSpec, ...]
    robot: bool = False

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"group name {self.name!r} must be an identifier (it names a folder)")
        if not self.runs:
            raise ValueError(f"group {self.name!r} has no runs")
        names = [r.run_name for r in self.runs]
        if len(set(names)) != len(names):
            raise ValueError(f"group {self.name!r}: two runs share a folder name ({names})")

    def labels(self) -> tuple[str, ...]:
        """Return the runs' labels, in the group's order (the rows of its table)."""
        return tuple(r.label for r in self.runs)


#: The paper's selections of the part of a failure that is learned from, and our default mask
#: (10 %, docs/tuning.md): (label, selection, threshold %).
_SELECTION_CASES: tuple[tuple[str, str, float], ...] = (
    ("no selection", "none", 50.0),
    ("central", "central", 50.0),
    ("mask 10 %", "mask", 10.0),
    ("mask 25 %", "mask", 25.0),
    ("mask 50 %", "mask", 50.0),
    ("mask 75 %", "mask", 75.0),
)

#: The positive-only tools people use today: (label, name in negfb_control.baselines).
_BASELINE_CASES: tuple[tuple[str, str], ...] = (
    ("gmr package (GMR mean)", "gmr_mean"),
    ("movement_primitives ProMP", "promp"),
)

#: The numbers of demonstrations of the simple task's method and baseline groups.
_SIMPLE_DEMOS: tuple[int, ...] = (2, 4, 6, 8)


def _methods(
    task: str,
    n_demos: int,
    generator: str = "sample",
    executor: str = "check",
    label_demos: bool = False,
    methods: tuple[str, ...] = _PAPER_METHODS,
) -> tuple[RunSpec, ...]:
    """List feedback methods on one task, labelled by method (and by ``n_demos`` if ``label_demos``)."""
    return tuple(
        RunSpec(
            method_label(m, n_demos if label_demos else None),
            task,
            m,
            n_demos,
            generator=generator,
            executor=executor,
        )
        for m in methods
    )


def _selection(task: str, n_demos: int, generator: str = "sample") -> tuple[RunSpec, ...]:
    """PoE with each selection of the part of a failure that is learned from."""
    return tuple(
        RunSpec(label, task, "poe", n_demos, selection=sel, threshold=th, generator=generator)
        for label, sel, th in _SELECTION_CASES
    )


_GROUPS: tuple[Group, ...] = (
    Group(
        "simple_methods",
        "Simple task: the four methods, 2 to 8 demonstrations, and TLFSD with 2",
        tuple(
            r
            for n in _SIMPLE_DEMOS
            for r in _methods(
                "planar_simple",
                n,
                label_demos=True,
                methods=_PLANAR_METHODS if n == 2 else _PAPER_METHODS,
            )
        ),
    ),
    Group(
        "simple_selection",
        "Simple task: selection methods (PoE, 2 demonstrations)",
        _selection("planar_simple", 2),
    ),
    Group(
        "simple_optimise_methods",
        "Simple task, optimise generator: the four methods and TLFSD (2 demonstrations)",
        _methods("planar_simple", 2, "optimise", methods=_PLANAR_METHODS),
    ),
    Group(
        "simple_optimise_selection",
        "Simple task, optimise generator: selection methods (PoE, 2 demonstrations)",
        _selection("planar_simple", 2, "optimise"),
    ),
    Group(
        "slalom_methods",
        "Slalom: the feedback methods and TLFSD (4 demonstrations)",
        _methods("planar_slalom", 4, methods=_PLANAR_METHODS),
    ),
    Group(
        "slalom_selection",
        "Slalom: selection methods (PoE, 4 demonstrations)",
        _selection("planar_slalom", 4),
    ),
    # the smooth CasADi generator: sampled paths wander about a grid cell per step, which the
    # slalom's 2.7-cell corridors do not forgive
    Group(
        "slalom_optimise_methods",
        "Slalom, optimise generator: the feedback methods and TLFSD (4 demonstrations)",
        _methods("planar_slalom", 4, "optimise", methods=_PLANAR_METHODS),
    ),
    Group(
        "slalom_optimise_selection",
        "Slalom, optimise generator: selection methods (PoE, 4 demonstrations)",
        _selection("planar_slalom", 4, "optimise"),
    ),
    Group(
        "franka_methods",
        "Franka pick-and-place in Drake: the feedback methods (3 demonstrations)",
        _methods("franka_pick_place", 3, "optimise", "drake"),
        robot=True,
    ),
    Group(
        "simple_baselines",
        "Simple task: what people use today (no feedback), beside PoE",
        tuple(
            RunSpec(f"{label}, {n} demos", "planar_simple", "none", n, baseline=b)
            for n in _SIMPLE_DEMOS
            for label, b in _BASELINE_CASES
        ),
    ),
    Group(
        "slalom_baselines",
        "Slalom: what people use today (no feedback; 4 demonstrations)",
        tuple(
            RunSpec(label, "planar_slalom", "none", 4, baseline=b) for label, b in _BASELINE_CASES
        ),
    ),
    # where the ambiguity lives: read out as one Gaussian (the paper's moment readout), the
    # policy runs between the behaviours; drawn from the whole mixture, it picks one
    Group(
        "simple_readouts",
        "Simple task: every method under both GMR readouts (2 demonstrations)",
        tuple(
            RunSpec(f"{METHOD_NAMES[m]}, {readout}", "planar_simple", m, 2, readout=readout)
            for readout in READOUTS
            for m in _PLANAR_METHODS
        ),
    ),
)

#: The mission table's rows: (label, method or baseline, (group, label) of its runs on the
#: simple task with sample / optimise, the slalom with sample / optimise; None where not run).
_RunKey = tuple[str, str]  # (group, label)
MISSION_ROWS: tuple[
    tuple[str, str, tuple[_RunKey, _RunKey | None, _RunKey | None, _RunKey | None]], ...
] = (
    *(
        (
            METHOD_NAMES[m],
            m,
            (
                ("simple_methods", method_label(m, 2)),
                ("simple_optimise_methods", method_label(m)),
                ("slalom_methods", method_label(m)),
                ("slalom_optimise_methods", method_label(m)),
            ),
        )
        for m in ("poe", "moe", "nw", "tlfsd", "none")
    ),
    (
        "gmr package (GMR mean)",
        "gmr_mean",
        (
            ("simple_baselines", "gmr package (GMR mean), 2 demos"),
            None,
            ("slalom_baselines", "gmr package (GMR mean)"),
            None,
        ),
    ),
    (
        "movement_primitives ProMP",
        "promp",
        (
            ("simple_baselines", "movement_primitives ProMP, 2 demos"),
            None,
            ("slalom_baselines", "movement_primitives ProMP"),
            None,
        ),
    ),
)


#: Every group by name, in the order ``negfb experiment paper`` runs them and the report lists them.
GROUPS: Mapping[str, Group] = MappingProxyType({g.name: g for g in _GROUPS})


class RunReader(Protocol):
    """What a figure reads of the finished runs (``experiment_cmd`` reads them from the run folders)."""

    def results(self, group: str, label: str) -> dict[str, Any] | None:
        """Return the run's ``results.json``, or None if it has not finished."""

    def cycles(self, group: str, label: str) -> list[CycleRecord]:
        """Return the run's cycle records (``cycles.jsonl``), empty if there are none."""


@dataclass(frozen=True)
class PaperFigure:
    """One figure the paper reports: what it is, the paper's value, and how ours is read from the runs.

    ``ours`` returns the text of our figure, or ``"not run"`` when a run it needs has not
    finished (a figure is never made up from fewer runs).
    """

    what: str
    paper: str
    ours: Callable[[RunReader], str]


def _pct(results: dict[str, Any] | None, cycle: int) -> str:
    if results is None:
        return "not run"
    if cycle >= len(results["success_rate"]):
        return f"(no c{cycle})"
    return f"{100 * results['success_rate'][cycle]:.0f} %"


def _rate(group: str, label: str, cycle: int) -> Callable[[RunReader], str]:
    """Measure the success rate of one run after ``cycle`` feedback cycles."""
    return lambda runs: _pct(runs.results(group, label), cycle)


def _rate_span(group: str, label: str, first: int, last: int) -> Callable[[RunReader], str]:
    """Measure the success rates of one run after ``first`` and ``last`` cycles: ``"A to B"``."""
    return lambda runs: (
        f"{_pct(runs.results(group, label), first)} to {_pct(runs.results(group, label), last)}"
    )


def _best_selection(group: str) -> Callable[[RunReader], str]:
    """Measure which selection(s) have the highest success rate at the last cycle, with that rate."""

    def measure(runs: RunReader) -> str:
        found = [(label, runs.results(group, label)) for label in GROUPS[group].labels()]
        rows = [(label, r["success_rate"][-1]) for label, r in found if r is not None]
        if not rows:
            return "not run"
        best = max(rate for _, rate in rows)
        return (
            " and ".join(label for label, rate in rows if rate == best) + f" ({100 * best:.0f} %)"
        )

    return measure


def _poe_leads(runs: RunReader) -> str:
    """At how many (demonstrations, cycle > 0) cells PoE is at or above both MoE and negative weighting."""
    cells = met = 0
    for n in _SIMPLE_DEMOS:
        found = [runs.results("simple_methods", method_label(m, n)) for m in ("poe", "moe", "nw")]
        rates = [r for r in found if r is not None]
        if len(rates) < len(found):
            continue
        for c in range(1, len(rates[0]["success_rate"])):
            cells += 1
            met += rates[0]["success_rate"][c] >= max(
                rates[1]["success_rate"][c], rates[2]["success_rate"][c]
            )
    return f"{met} of {cells} (demonstrations, cycle) cells" if cells else "not run"


def _robot_memory(runs: RunReader) -> str:
    """Franka: the stored dataset (negative weighting keeps it) against PoE's state after the most feedback."""
    poe = runs.cycles("franka_methods", method_label("poe"))
    nw = runs.cycles("franka_methods", method_label("nw"))
    if not poe or not nw:
        return "not run"
    data = sorted({r.policy_parts.get("dataset", 0) for r in nw if r.cycle == 0})
    data_text = f"{data[0]} B" if len(data) == 1 else f"{data[0]} to {data[-1]} B"
    last = max(poe, key=lambda r: r.policy_bytes)
    parts = ", ".join(f"{k} {v}" for k, v in sorted(last.policy_parts.items()))
    return (
        f"{data_text} of demonstrations (the trials' draws differ in length) against "
        f"{last.policy_bytes} B of PoE state at most ({parts})"
    )


#: The paper's figures, in the order of the report's "Beside the paper" table.
PAPER_FIGURES: tuple[PaperFigure, ...] = (
    PaperFigure(
        "simple task, 2 demos, PoE, before feedback (c0)",
        "0 %",
        _rate("simple_methods", method_label("poe", 2), 0),
    ),
    PaperFigure(
        "simple task, 2 demos, PoE, after 5 cycles (c5)",
        "60 %",
        _rate("simple_methods", method_label("poe", 2), 5),
    ),
    PaperFigure(
        "simple task: PoE at or above MoE and neg. weighting after c0", "yes (figure)", _poe_leads
    ),
    PaperFigure(
        "simple task: best selection at the last cycle",
        "mask 50 %",
        _best_selection("simple_selection"),
    ),
    PaperFigure(
        "simple task, optimise generator: best selection at the last cycle",
        "mask 50 %",
        _best_selection("simple_optimise_selection"),
    ),
    PaperFigure(
        "slalom, PoE, after 3 cycles (c3)", "50 %", _rate("slalom_methods", method_label("poe"), 3)
    ),
    PaperFigure(
        "slalom: best selection at the last cycle", "mask 50 %", _best_selection("slalom_selection")
    ),
    PaperFigure(
        "slalom, optimise generator, PoE, after 3 cycles (c3)",
        "50 %",
        _rate("slalom_optimise_methods", method_label("poe"), 3),
    ),
    PaperFigure(
        "slalom, optimise generator: best selection at the last cycle",
        "mask 50 %",
        _best_selection("slalom_optimise_selection"),
    ),
    PaperFigure(
        "robot, 3 demos, PoE, c0 to c5 (ours: Franka in Drake)",
        "10 % to 100 %; 30 % to 80 %",
        _rate_span("franka_methods", method_label("poe"), 0, 5),
    ),
    PaperFigure(
        "robot: stored dataset against the PoE state",
        f"{PAPER_ROBOT_DATASET_BYTES} B against {PAPER_ROBOT_POE_BYTES} B",
        _robot_memory,
    ),
)
