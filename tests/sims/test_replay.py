"""Recordings and the meshcat replay: the round trip, the ``negfb replay`` command, and a
headless Chromium screenshot of the standalone HTML that shows the robot was drawn."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from negfb_control.interfaces import Plan

pytestmark = pytest.mark.drake

CHROMIUM = next(
    (p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p),
    None,
)


@pytest.fixture(scope="module")
def rejected_recording(scene, demo_paths, tmp_path_factory):
    """A plan the FCL pre-check rejects (a demonstration pushed 5 cm into the box's side)
    recorded without simulation: cheap, and it carries a contact point."""
    from sims.drake_executor import DrakeExecutorConfig, make_drake_executor

    out = tmp_path_factory.mktemp("recordings")
    ex = make_drake_executor(scene, DrakeExecutorConfig(simulate_all=False), record_dir=out)
    from models.franka.ik import solve_ik_path
    from models.franka.robot import load_panda

    x = np.linspace(scene.start, scene.goal, 40)
    x[:, 2] += 0.06 * np.sin(np.linspace(0, np.pi, 40))
    model = load_panda()[0]
    ik = solve_ik_path(
        model,
        x,
        ex.arm.task.R_WT,
        q_start=demo_paths.joint_paths[0][0],
        finger_opening=ex.arm.task.finger_opening,
    )
    assert ik.success
    outcome = ex.execute(Plan(None, joint_path=ik.q_path, times=np.linspace(0, 4, 40)))
    assert outcome.status == "collision" and outcome.details["drake"] == "skipped"
    return Path(outcome.details["recording"]), outcome


def test_recording_round_trip(rejected_recording, tmp_path):
    from sims.replay import load_recording, save_recording

    path, outcome = rejected_recording
    rec = load_recording(path)
    assert (
        rec.status == "collision" and rec.outcome["where"]["obstacle"] == outcome.where["obstacle"]
    )
    assert rec.q.shape == (len(rec.t), 9) and np.all(np.isfinite(rec.contact_point))
    again = load_recording(save_recording(rec, tmp_path / "again.npz"))
    assert_array_equal(again.q, rec.q)
    assert again.outcome == rec.outcome


def test_replay_command_writes_html(rejected_recording, tmp_path, capsys):
    from negfb import main

    path, _ = rejected_recording
    html = tmp_path / "replay.html"
    assert main(["replay", str(path), "--html", str(html)]) == 0
    out = capsys.readouterr().out
    assert "meshcat: http://localhost:" in out and "collision" in out
    text = html.read_text()
    assert "<html" in text.lower() and len(text) > 1_000_000  # the scene's meshes are inlined
    # the title and the overlay name what is shown: task, outcome with its contact, unsimulated
    import re

    title = re.search(r"<title>(.*?)</title>", text, re.S).group(1)
    info = re.search(r'<div id="negfb-info"[^>]*>(.*?)</div></div>', text, re.S).group(1)
    obstacle = load_recording_outcome(path)["where"]["obstacle"]
    for piece in (
        "franka_pick_place",
        path.name,
        "executor drake",
        "collision",
        obstacle,
        "not simulated",
    ):
        assert piece in title, (piece, title)
        assert piece in info, (piece, info)
    assert (
        "planned path only" in info and "executed tool path" not in text
    )  # no executed path in the key


def load_recording_outcome(path: Path) -> dict:
    from sims.replay import load_recording

    return load_recording(path).outcome


def test_an_unsimulated_plan_gets_its_planned_path_only(rejected_recording, tmp_path):
    """The FCL pre-check rejected the fixture's plan (drake skipped): its planned path, no executed one."""
    import dataclasses

    from sims.replay import load_recording, replay

    rec = load_recording(rejected_recording[0])
    assert rec.outcome["details"]["drake"] == "skipped"
    shown = replay(rec, tmp_path / "skipped.html").meshcat
    assert shown.HasPath("/paths/planned") and not shown.HasPath("/paths/executed")
    simulated = dataclasses.replace(
        rec, outcome=dict(rec.outcome, details=dict(rec.outcome["details"], drake="simulated"))
    )
    result = replay(simulated, tmp_path / "simulated.html", meshcat=shown)
    assert result.meshcat.HasPath("/paths/executed")
    text = result.html.read_text()
    assert "executed tool path" in text and "not simulated" not in text


def test_replay_of_a_run_folder(rejected_recording, tmp_path, capsys):
    import json

    from negfb import main

    path, _ = rejected_recording
    run = tmp_path / "run"
    run.mkdir()
    (run / "recordings").mkdir()
    shutil.copy(path, run / "recordings" / "first.npz")
    shutil.copy(path, run / "recordings" / "second.npz")
    from negfb_control.feedback import CycleRecord

    lines = [
        CycleRecord(
            c,
            "poe",
            "collision",
            {},
            0.0,
            {},
            10,
            {},
            details={"recording": f"recordings/{name}.npz"},
            trial=0,
        ).to_json()
        for c, name in enumerate(("first", "second"))
    ]
    (run / "cycles.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    (run / "config.json").write_text(
        json.dumps({"task": "franka", "executor": "drake", "method": "poe"})
    )
    assert main(["replay", str(run), "--trial", "0", "--cycle", "1"]) == 0
    assert (run / "replay_trial0_cycle1.html").is_file()
    assert "1 failed path(s)" in capsys.readouterr().out
    text = (run / "replay_trial0_cycle1.html").read_text()
    title = text[text.index("<title>") + 7 : text.index("</title>")]
    for piece in ("franka", "trial 0, cycle 1", "poe", "executor drake", "collision"):
        assert piece in title, (piece, title)
    assert main(["replay", str(run), "--cycle", "7"]) == 2


def _drawn(image: np.ndarray) -> bool:
    """Whether meshcat had drawn the scene: the table's tan covers a tenth of the view."""
    import matplotlib.colors

    hsv = matplotlib.colors.rgb_to_hsv(image)
    tan = (
        (hsv[..., 0] * 360 > 20)
        & (hsv[..., 0] * 360 < 40)
        & (hsv[..., 1] > 0.25)
        & (hsv[..., 2] > 0.4)
    )
    return tan.mean() > 0.1


def _screenshot(
    html: Path, png: Path, attempts: int = 8, ready: Callable[[np.ndarray], bool] | None = None
) -> np.ndarray:
    """Screenshot ``html`` with headless Chromium, once meshcat has drawn the scene.

    Chromium 156 here, on this file's fixture. With ``--virtual-time-budget=15000`` the shot
    is of a settled scene, but runs often hang: 2 of 6 wrote it (in 5 and 6 s), and one
    fresh-clone CI run saw 10 attempts of 25 s all hang. With ``--timeout`` (real time) no
    run hung (7 s for ``--timeout=10000``, 3 of 3), but at 10 s a loaded machine had once
    not yet loaded the robot's meshes nor settled the camera. So the attempts alternate: the
    virtual budget (25 s at most), then 20 s of real time (45 s at most); a shot is kept only
    if the scene is in it (:func:`_drawn`, or ``ready``: a test that needs more of the scene
    drawn says what). Each attempt runs in its own process group, killed whole on timeout
    (its own, or the test's), with a fresh profile.
    """
    import os
    import signal

    import matplotlib.image

    for attempt in range(attempts):
        profile = png.parent / f"chromium-profile-{attempt}"
        png.unlink(missing_ok=True)
        virtual = attempt % 2 == 0
        wait, limit = (
            ("--virtual-time-budget=15000", 25.0) if virtual else ("--timeout=20000", 45.0)
        )
        # no network here: without the background-networking flags Chromium keeps retrying Google's hosts
        cmd = [
            CHROMIUM,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-quic",
            "--no-first-run",
            f"--user-data-dir={profile}",
            "--window-size=800,600",
            wait,
            f"--screenshot={png}",
            html.resolve().as_uri(),
        ]
        proc = subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        try:
            proc.wait(timeout=limit)
        except BaseException as stop:  # this attempt's limit, or pytest-timeout's for the test
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            if not isinstance(stop, subprocess.TimeoutExpired):
                raise
            continue
        if proc.returncode == 0 and png.exists():
            image = matplotlib.image.imread(png)[..., :3]
            if (ready or _drawn)(image):
                return image
    raise AssertionError(
        f"Chromium did not produce a screenshot of the drawn scene in {attempts} attempts"
    )


@pytest.mark.slow
@pytest.mark.browser
def test_headless_chromium_draws_the_robot(rejected_recording, tmp_path):
    """Render the replay with and without the robot: the robot's pixels must differ, and
    they must be its light grey (the Panda's visual meshes are white).

    Skipped without a Chromium, unless ``NEGFB_REQUIRE_BROWSER=1`` (set by ``.ci/run``)."""
    import os

    if CHROMIUM is None:
        if os.environ.get("NEGFB_REQUIRE_BROWSER") == "1":
            pytest.fail(
                "NEGFB_REQUIRE_BROWSER=1 but no chromium on PATH (apt-get install chromium)"
            )
        pytest.skip("needs Debian's chromium (installed by .ci/run)")
    from sims.replay import load_recording, replay

    rec = load_recording(rejected_recording[0])
    with_robot = replay(rec, tmp_path / "robot.html").html
    without = replay(rec, tmp_path / "empty.html", hide=("panda",)).html

    def robot_drawn(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        changed = np.abs(a - b).max(axis=2) > 0.1
        grey = (a.min(axis=2) > 0.55) & (a.max(axis=2) - a.min(axis=2) < 0.08)
        return changed.mean(), (changed & grey).sum() / max(changed.sum(), 1)

    # a shot taken before the meshes loaded or the camera settled (see _screenshot) differs
    # from its pair by more than the robot: the pair is taken again, three times at most
    for _ in range(3):
        b = _screenshot(without, tmp_path / "empty.png", attempts=4)
        a = _screenshot(with_robot, tmp_path / "robot.png", attempts=4)
        share, grey_share = robot_drawn(a, b)
        if share > 0.01 and grey_share > 0.3:
            break
    assert a.shape == b.shape == (600, 800, 3)
    assert share > 0.01, "the robot changed fewer than 1 % of the pixels"
    assert grey_share > 0.3, "the changed pixels are not the robot's light grey"


#: Hue windows (degrees) of the path colours, between the scene's hues: the box's
#: orange-red about 10, the table's tan 30, the cube's blue 217.
_HUES = {"planned": (100, 150), "executed": (175, 200), "failed": (255, 290), "contact": (45, 62)}


@pytest.mark.slow
@pytest.mark.browser
def test_headless_chromium_shows_the_paths_and_key(rejected_recording, tmp_path):
    """Each path colour covers enough pixels outside the key, which is drawn and named.

    The planned and executed paths of this recording coincide (it was not simulated), the
    worst case: the executed tube shows only between the planned beads. The 1-pixel lines
    drawn before covered 0.015 % (planned) and 0.009 % (executed) of this view.
    Skipped without a Chromium, unless ``NEGFB_REQUIRE_BROWSER=1``."""
    import dataclasses
    import os

    import matplotlib.colors

    if CHROMIUM is None:
        if os.environ.get("NEGFB_REQUIRE_BROWSER") == "1":
            pytest.fail(
                "NEGFB_REQUIRE_BROWSER=1 but no chromium on PATH (apt-get install chromium)"
            )
        pytest.skip("needs Debian's chromium (installed by .ci/run)")
    from sims.replay import KEY, load_recording, replay

    rec = load_recording(rejected_recording[0])
    # drawn as if simulated: an unsimulated plan (the fixture's) gets no executed path
    rec = dataclasses.replace(
        rec, outcome=dict(rec.outcome, details=dict(rec.outcome["details"], drake="simulated"))
    )
    other = dataclasses.replace(
        rec, plan_p=rec.plan_p + [0.0, 0.0, 0.1], contact_point=rec.contact_point + [0.0, 0.0, 0.1]
    )
    # the robot hidden: its pose when the shot is taken varies and would hide parts of the paths
    html = replay(rec, tmp_path / "paths.html", failed=[other], hide=("panda",)).html
    text = html.read_text()
    assert 'id="negfb-key"' in text and all(meaning in text for _, meaning in KEY)

    def hues(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        hsv = matplotlib.colors.rgb_to_hsv(image)
        key = np.zeros(hsv.shape[:2], dtype=bool)
        key[:160, :345] = (
            True  # the key's corner (top left): the run's description, then the colours, about 330 x 145 pixels
        )
        return hsv, hsv[..., 0] * 360, (hsv[..., 1] > 0.5) & (hsv[..., 2] > 0.25), key

    def paths_drawn(image: np.ndarray) -> bool:
        """The scene, and 50 pixels of every path colour outside the key (the assertion below asks
        about 190): a shot taken before meshcat drew the lines, with none of the planned or failed
        paths' colours (seen in a fresh-clone CI run and once here), is taken again."""
        _, hue, vivid, key = hues(image)
        return _drawn(image) and all(
            ((vivid & (hue > lo) & (hue < hi)) & ~key).sum() >= 50 for lo, hi in _HUES.values()
        )

    hsv, hue, vivid, key = hues(_screenshot(html, tmp_path / "paths.png", ready=paths_drawn))
    fraction = {}
    for name, (lo, hi) in _HUES.items():
        pixels = vivid & (hue > lo) & (hue < hi)
        assert pixels[key].sum() >= 100, f"the key's {name} swatch is missing"
        fraction[name] = pixels[~key].sum() / pixels.size
    # the run's description is drawn above the colours: dark text on the key's white (7 % of
    # that band measured; the scene below the key, 0.5 %)
    assert 'id="negfb-info"' in text and "outcome: collision" in text
    assert (hsv[12:72, 12:335, 2] < 0.35).mean() > 0.02, "the key's description is not drawn"
    print({name: f"{100 * f:.3f} %" for name, f in fraction.items()})
    assert fraction["planned"] > 4e-4 and fraction["executed"] > 4e-4, fraction
    assert fraction["failed"] > 4e-4 and fraction["contact"] > 2e-4, fraction
