"""A run's settings and its identity: what ``config.json`` holds and how a resume is checked.

:class:`ExperimentConfig` is every option that changes results (method, ``n_demos``,
cycles, trials, seed, task, generator and its ``sample`` settings, executor, judge,
policy) and the content hashes of the scene and of the demonstration pool
(:mod:`negfb_control.identity`: of the data as loaded, not of the file's bytes). Where
trials run (``n_jobs``, ``scheduler``) changes nothing and is not recorded.
:func:`run_sha256` is the run's identity, kept in every trial's state;
:func:`check_same_run` refuses a resume whose settings, inputs or code version differ.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from negfb_control._version import __version__
from negfb_control.data import DemoSet
from negfb_control.errors import InputError
from negfb_control.identity import demos_sha256, json_sha256, scene_sha256, short
from negfb_control.interfaces import OPTIMISE_STARTS
from negfb_control.io import to_jsonable
from negfb_control.persist import LEARNERS
from negfb_control.policies import PolicyConfig, SettingError
from negfb_control.sampling import SampleConfig
from negfb_control.scene import Scene

__all__ = [
    "ExperimentConfig",
    "IDENTITY_FIELDS",
    "CODE_VERSION_FIELD",
    "run_sha256",
    "check_same_run",
    "MAX_TRIALS",
    "MAX_CYCLES",
    "MAX_CYCLE_RECORDS",
    "check_run_size",
]

#: The largest run a config may ask for, checked in :class:`ExperimentConfig` before anything is
#: allocated or written. A cycle record is about 0.5 KB in ``cycles.jsonl`` and a few KB as the
#: record that :func:`~negfb_control.runs.summary.summarise` holds, and a cycle takes 0.05 to 1 s; so
#: :data:`MAX_CYCLE_RECORDS` (trials x (cycles + 1)) bounds a run to about 0.5 GB of log, a few GB
#: of memory and a day or more of one core, some 2,000 times the paper's 100 trials x 6 cycles.
#: :data:`MAX_TRIALS` bounds the state files of one folder; :data:`MAX_CYCLES` a state file's
#: header, which holds every cycle's record and path (the paper runs 5 cycles, 10 at most).
MAX_TRIALS = 100_000
MAX_CYCLES = 1_000
MAX_CYCLE_RECORDS = 1_000_000
#: The content hashes in ``config.json`` (absent from runs written before they were recorded).
IDENTITY_FIELDS: tuple[str, ...] = ("scene_sha256", "demos_sha256")


def check_run_size(trials: int, cycles: int) -> None:
    """Refuse a run larger than :data:`MAX_TRIALS`, :data:`MAX_CYCLES` or :data:`MAX_CYCLE_RECORDS`.

    Raises a ``SettingError`` naming ``trials`` or ``cycles`` (the command line names the
    option); :class:`ExperimentConfig` calls it, and the commands call it before loading
    anything.
    """
    if trials > MAX_TRIALS:
        raise SettingError(
            "trials",
            f"trials must be at most {MAX_TRIALS:,} (runs.config.MAX_TRIALS), got {trials:,}",
        )
    if cycles > MAX_CYCLES:
        raise SettingError(
            "cycles",
            f"cycles must be at most {MAX_CYCLES:,} (runs.config.MAX_CYCLES), got {cycles:,}",
        )
    if trials * (cycles + 1) > MAX_CYCLE_RECORDS:
        raise SettingError(
            "trials",
            f"trials x (cycles + 1) = {trials:,} x {cycles + 1:,} = {trials * (cycles + 1):,} "
            f"cycle records, over the {MAX_CYCLE_RECORDS:,} a run may hold "
            "(runs.config.MAX_CYCLE_RECORDS); use fewer trials or cycles",
        )


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run; ``task`` and ``generator``/``executor``/``judge`` are names for the record.

    ``sample`` holds the ``sample`` generator's settings, part of the run's identity; it is
    None for every other generator (the ``optimise`` generator draws its initial guess with
    its own, fixed settings) and then left out of ``config.json``. ``starts`` is the
    ``optimise`` generator's number of starts per plan (default
    :data:`negfb_control.interfaces.OPTIMISE_STARTS`), None for every other generator. ``scene_sha256`` and
    ``demos_sha256`` identify the inputs (:meth:`identified` fills them in;
    ``run_experiment`` does so itself).

    ``keep_success`` (default) plans a success again while the policy is unchanged
    (:func:`negfb_control.feedback.draw_cycle`); False is the paper's protocol, where every
    cycle draws afresh, and is left out of ``config.json`` (runs written before the setting
    existed are runs of the paper's protocol, with the same identity).

    ``arm`` (``"fr3"``; None: the Panda), ``robot_address`` (the franka executor's arm) and
    ``approach`` (the franka executor brings the arm to each plan's start instead of refusing
    a mismatch) are part of the identity, written only when set, so that runs written before
    them keep theirs and a resume on another arm, address or start policy is refused.

    ``method`` is one of the policies' :data:`negfb_control.policies.METHODS` or a baseline
    of :data:`negfb_control.baselines.BASELINES` (a positive-only model of another package).
    ``trials``, ``cycles`` and trials x (cycles + 1) are bounded by :data:`MAX_TRIALS`,
    :data:`MAX_CYCLES` and :data:`MAX_CYCLE_RECORDS` (a ``SettingError`` naming the field).
    """

    method: str = "poe"
    n_demos: int = 2
    cycles: int = 5
    trials: int = 100
    seed: int = 0
    task: str = ""
    generator: str = "sample"
    executor: str = "check"
    judge: str = "auto"
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    sample: SampleConfig | None = None
    starts: int | None = None
    keep_success: bool = True
    arm: str | None = None
    robot_address: str | None = None
    approach: bool = False
    scene_sha256: str | None = None
    demos_sha256: str | None = None

    def __post_init__(self) -> None:
        if self.method not in LEARNERS:
            raise ValueError(f"method must be one of {', '.join(LEARNERS)}, got {self.method!r}")
        for name in ("n_demos", "trials", "cycles"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise SettingError(name, f"{name} must be a whole number, got {value!r}")
        for name in ("n_demos", "trials"):
            if getattr(self, name) < 1:
                raise SettingError(name, f"{name} must be at least 1")
        if self.cycles < 0:
            raise SettingError("cycles", "cycles must be non-negative")
        # run sizes bounded here, before a state name, a progress bar or a record is allocated
        check_run_size(self.trials, self.cycles)
        if self.generator == "sample" and self.sample is None:
            object.__setattr__(self, "sample", SampleConfig())
        elif self.generator != "sample" and self.sample is not None:
            raise ValueError(
                f"sample settings belong to the sample generator, not to {self.generator!r}"
            )
        if self.generator == "optimise" and self.starts is None:
            object.__setattr__(self, "starts", OPTIMISE_STARTS)
        elif self.generator != "optimise" and self.starts is not None:
            raise ValueError(f"starts belong to the optimise generator, not to {self.generator!r}")
        if not isinstance(self.keep_success, bool):
            raise SettingError(
                "keep_success", f"keep_success must be true or false, got {self.keep_success!r}"
            )
        for name in ("arm", "robot_address"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value.strip()):
                raise SettingError(name, f"{name} must be a name or None, got {value!r}")
        if self.robot_address is not None and self.executor != "franka":
            raise SettingError(
                "robot_address",
                f"only the franka executor runs on an arm's address, not {self.executor!r}",
            )
        if self.starts is not None and (not isinstance(self.starts, int) or self.starts < 1):
            raise SettingError(
                "starts", f"starts must be a whole number, at least 1, got {self.starts!r}"
            )
        if not isinstance(self.approach, bool):
            raise SettingError("approach", f"approach must be true or false, got {self.approach!r}")
        if self.approach and self.executor != "franka":
            raise SettingError(
                "approach",
                f"only the franka executor brings an arm to a plan's start, not {self.executor!r}",
            )

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (the policy's settings nested), for ``config.json``."""
        settings = asdict(self)
        for name in ("sample", "starts", "arm", "robot_address"):
            if settings[name] is None:
                del settings[name]
        if not self.keep_success:  # the paper's protocol: as written before the setting existed
            del settings["keep_success"]
        if not self.approach:  # a run that refuses a start mismatch: as written before it existed
            del settings["approach"]
        return settings

    def identified(self, pool: DemoSet, scene: Scene | None = None) -> ExperimentConfig:
        """These settings with the content hashes of ``pool`` and ``scene`` (if given) filled in.

        Parameters
        ----------
        pool
            The demonstrations the trials draw from.
        scene
            The task's scene; ``None`` keeps ``scene_sha256`` as it is.

        Returns
        -------
        ExperimentConfig
            A copy; raises ``ValueError`` if a hash already set is not that of the input given.
        """
        hashes = {"demos_sha256": demos_sha256(pool)}
        if scene is not None:
            hashes["scene_sha256"] = scene_sha256(scene)
        for name, value in hashes.items():
            if getattr(self, name) not in (None, value):
                raise ValueError(
                    f"{name} is {getattr(self, name)}, not that of the input given ({value})"
                )
        return replace(
            self,
            demos_sha256=hashes["demos_sha256"],
            scene_sha256=hashes.get("scene_sha256", self.scene_sha256),
        )


def _saved_form(config: ExperimentConfig) -> dict[str, Any]:
    """The settings as ``config.json`` holds them once read back."""
    return json.loads(json.dumps(to_jsonable(config.to_json())))


def run_sha256(config: ExperimentConfig) -> str:
    """The run's identity: SHA-256 of ``config.json``'s contents (canonical JSON), kept in every state."""
    return json_sha256(_saved_form(config))


def _flat(settings: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in settings.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


_THESE = {"scene_sha256": "this scene is", "demos_sha256": "these demonstrations are"}
#: What a setting left out of ``config.json`` when None stands for, in a resume's refusal.
_ABSENT_MEANS = {
    "arm": "the Panda",
    "robot_address": "no arm (a simulation or check)",
    "approach": "false (a start mismatch refused)",
}
#: ``config.json``'s record of the code that wrote the run (``negfb_control.__version__``): not a
#: setting and not part of the run's identity, but a resume by another version is refused.
#: Runs written before it was recorded have none, and are resumed as before.
CODE_VERSION_FIELD = "code_version"


def check_same_run(
    saved: Any, config: ExperimentConfig, where: str | Path, kept: str = "the run being resumed"
) -> None:
    """Refuse (``InputError`` on ``where``) settings ``saved`` by a run unless they are ``config``'s.

    Parameters
    ----------
    saved
        What the run recorded (``config.json``, or ``results.json``'s ``config``).
    config
        This run's settings, identified (:meth:`ExperimentConfig.identified`).
    where
        The file ``saved`` was read from, for the message.
    kept
        What the folder holds, for the message.

    Raises
    ------
    InputError
        Naming every field that differs with both values, or saying that ``saved`` predates
        run identities (it has no ``scene_sha256``/``demos_sha256``), or naming the version
        of the code that wrote it (:data:`CODE_VERSION_FIELD`) if it is not this one.
    """
    recorded = None
    if isinstance(saved, dict):
        saved = dict(saved)
        recorded = saved.pop(CODE_VERSION_FIELD, None)
    if not isinstance(saved, dict) or any(name not in saved for name in IDENTITY_FIELDS):
        raise InputError(
            where,
            None,
            f"{kept} predates run identities (no {' or '.join(IDENTITY_FIELDS)}), so "
            "these inputs cannot be checked against it; start a new run in another --out",
        )
    old, new = _flat(saved), _flat(_saved_form(config))
    differ = []
    for name in sorted(set(old) | set(new)):
        # compared as JSON text, so that a type counts too: 2.0 is not 2, true is not 1
        if json.dumps(old.get(name, "absent")) == json.dumps(new.get(name, "absent")):
            continue
        if name in _THESE:
            differ.append(
                f"{name} differs: the run used {short(old.get(name))}, {_THESE[name]} {short(new.get(name))}"
            )
        elif name == "keep_success":  # written only when true
            protocol = {True: "a kept success", False: "the paper's protocol"}
            differ.append(
                f"keep_success differs: the run used {protocol[name in old]}, these settings "
                f"give {protocol[name in new]} (--paper-protocol chooses the paper's)"
            )
        else:
            absent = _ABSENT_MEANS.get(name, "absent")
            used, given = (json.dumps(d[name]) if name in d else absent for d in (old, new))
            differ.append(f"{name} differs: the run used {used}, these settings give {given}")
    if differ:
        raise InputError(where, None, f"the settings differ from {kept}: " + "; ".join(differ))
    if recorded is not None and recorded != __version__:
        raise InputError(
            where,
            CODE_VERSION_FIELD,
            f"{kept} was written by negfb_control {json.dumps(recorded)}, this "
            f"is {__version__}: its trials would mix two versions of the code; continue it with "
            f"{json.dumps(recorded)}, or start a new run in another --out",
        )
