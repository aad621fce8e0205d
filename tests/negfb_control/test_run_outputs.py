"""What a run with ``--out`` leaves to look at: every cycle's generated path, kept in the
trial's state (so it survives a kill and a resume as the state does), and the plots
``success.png`` and ``trial.png``; and ``--n-demos`` using a user's whole file by default."""

from __future__ import annotations

import json

import numpy as np
import pytest

from negfb import main
from negfb.wiring import load_task, make_executor, make_generator
from negfb_control.data import DemoSet, Trajectory, save_demos
from negfb_control.errors import InputError
from negfb_control.feedback import TEACHING_OUTCOMES, draw_cycle, run_cycle
from negfb_control.persist import load_state, save_policy
from negfb_control.policies import PolicyConfig, build_policy
from negfb_control.runs.config import ExperimentConfig
from negfb_control.runs.draw import balance_note, trial_draw
from negfb_control.runs.execute import run_experiment
from negfb_control.runs.folder import RunFolder

TINY = ["--trials", "2", "--cycles", "2", "--cells", "24", "--quiet"]
PNG = b"\x89PNG\r\n\x1a\n"


def _config(out, **settings) -> ExperimentConfig:
    """The identified settings of the run in ``out``, as it recorded them."""
    saved = json.loads((out / "config.json").read_text())
    saved.pop("code_version")  # the code's record, not a setting
    return ExperimentConfig(
        **{**saved, "policy": PolicyConfig(**saved["policy"]), "sample": None, **settings}
    )


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "tiny"
    assert main(["feedback", "--task", "planar_simple", *TINY, "--out", str(out)]) == 0
    return out


def test_every_cycle_path_is_kept_and_is_the_generators(tiny_run):
    """The kept paths are exactly what the generator draws for each (seed, trial, cycle)."""
    out = tiny_run
    scene, pool, _ = load_task("planar_simple", None, None, 0)
    saved = json.loads((out / "config.json").read_text())
    config = ExperimentConfig(
        method="poe",
        n_demos=2,
        cycles=2,
        trials=2,
        seed=0,
        task="planar_simple",
        policy=PolicyConfig(**saved["policy"]),
    ).identified(pool, scene)
    for trial in range(2):
        state = RunFolder(out).load_trial(config, trial)
        assert len(state.paths) == len(state.records) == 3
        _, _, arrays = load_state(out / "state" / f"trial_{trial:05d}.npz")
        assert sorted(arrays) == sorted(f"cycle_{c}{s}" for c in range(3) for s in ("", "_phase"))
        # the trial again, by hand, from its seeds
        demos, fit_seed = trial_draw(config, pool, trial)
        policy = build_policy("poe", demos, config.policy, fit_seed)
        generator, executor = make_generator("sample", scene)(), make_executor("check", scene)()
        for cycle in range(3):
            # a success is kept: the cycle after it draws with the success's stream
            draw = draw_cycle(state.records[:cycle], cycle, config.keep_success)
            rng = np.random.default_rng([0, trial, draw, 1])
            _, plan, outcome = run_cycle(policy, generator, executor, rng, cycle, learn=cycle < 2)
            kept = state.paths[cycle]
            assert arrays[f"cycle_{cycle}"].shape == (plan.trajectory.n_steps, 2)
            np.testing.assert_array_equal(kept.x, plan.trajectory.x)
            np.testing.assert_array_equal(kept.t, plan.trajectory.t)
            assert state.records[cycle].status == outcome.status


def test_the_latest_policy_is_the_fit_plus_the_kept_failures(tiny_run):
    """What the state module docstring promises: earlier policies need not be kept."""
    scene, pool, _ = load_task("planar_simple", None, None, 0)
    config = _config(tiny_run).identified(pool, scene)
    for trial in range(2):
        state = RunFolder(tiny_run).load_trial(config, trial)
        demos, fit_seed = trial_draw(config, pool, trial)
        rebuilt = build_policy("poe", demos, config.policy, fit_seed)
        for path, record in zip(
            state.paths[:-1], state.records[:-1], strict=True
        ):  # the last cycle learns nothing
            if record.status in TEACHING_OUTCOMES:
                rebuilt.add_failure(path)
        kept, again = state.policy.state(), rebuilt.state()
        assert sorted(kept) == sorted(again)
        for key in kept:
            np.testing.assert_array_equal(kept[key], again[key])


def test_the_run_is_plotted(tiny_run):
    for name in ("success.png", "trial.png"):
        data = (tiny_run / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name


def test_no_plots_writes_the_run_and_a_resume_draws_them(tmp_path, capsys):
    """``--no-plots`` leaves the figures out and says how to draw them; the run is the same run."""
    out = tmp_path / "quiet"
    assert (
        main(["feedback", "--task", "planar_simple", *TINY, "--out", str(out), "--no-plots"]) == 0
    )
    assert "--resume on this run draws them" in capsys.readouterr().out
    assert (out / "results.json").is_file()
    assert not any((out / name).exists() for name in ("success.png", "success.svg", "trial.png"))
    results = (out / "results.json").read_bytes()
    assert main(["feedback", "--task", "planar_simple", *TINY, "--out", str(out), "--resume"]) == 0
    assert (out / "results.json").read_bytes() == results  # nothing run again
    for name in ("success.png", "trial.png"):
        assert (out / name).read_bytes().startswith(PNG), name


def test_no_plots_without_out_is_refused(capsys):
    assert main(["feedback", "--task", "planar_simple", *TINY, "--no-plots"]) == 2
    assert "--no-plots: needs --out DIR" in capsys.readouterr().err


def test_a_resumed_run_keeps_every_path_once(tmp_path):
    """Interrupted after four cycles (each saved), then resumed: the paths of an uninterrupted run."""
    scene, pool, _ = load_task("planar_simple", None, None, 0)
    config = ExperimentConfig(
        cycles=2, trials=2, task="planar_simple", policy=PolicyConfig(n_cells=24)
    )
    gen, exe = make_generator("sample", scene), make_executor("check", scene)
    run_experiment(config, pool, gen, exe, tmp_path / "reference", scene=scene)
    done = []

    def stop_after_four(n: int) -> None:
        done.append(n)
        if len(done) == 4:
            raise KeyboardInterrupt  # as a kill would, after the fourth cycle's state was written

    with pytest.raises(KeyboardInterrupt):
        run_experiment(
            config, pool, gen, exe, tmp_path / "run", progress=stop_after_four, scene=scene
        )
    identified = config.identified(pool, scene)
    assert (
        len(RunFolder(tmp_path / "run").load_trial(identified, 1).paths) == 1
    )  # trial 1 stopped after its first cycle
    run_experiment(config, pool, gen, exe, tmp_path / "run", resume=True, scene=scene)
    for trial in range(2):
        ref, back = (
            RunFolder(tmp_path / name).load_trial(identified, trial)
            for name in ("reference", "run")
        )
        assert len(back.paths) == 3 and all(p is not None for p in back.paths)
        for a, b in zip(ref.paths, back.paths, strict=True):
            np.testing.assert_array_equal(a.x, b.x)
            np.testing.assert_array_equal(a.t, b.t)


def test_a_state_with_a_path_beyond_its_records_is_refused(tiny_run, tmp_path):
    scene, pool, _ = load_task("planar_simple", None, None, 0)
    config = _config(tiny_run).identified(pool, scene)
    state = RunFolder(tiny_run).load_trial(config, 0)
    policy, extra, arrays = load_state(tiny_run / "state" / "trial_00000.npz")
    (tmp_path / "state").mkdir()
    save_policy(
        policy,
        tmp_path / "state" / "trial_00000.npz",
        extra,
        {**arrays, "cycle_7": state.paths[0].x, "cycle_7_phase": state.paths[0].t},
    )
    with pytest.raises(InputError, match="cycle_7"):
        RunFolder(tmp_path).load_trial(config, 0)


def _user_demos(tmp_path, n: int, labels: bool) -> str:
    t = np.linspace(0.0, 1.0, 40)
    demos = []
    for k in range(n):
        side = 1.0 if k % 2 == 0 else -1.0
        x = np.column_stack([0.5 + 9.0 * t, 3.0 + side * (2.0 + 0.05 * k) * np.sin(np.pi * t)])
        demos.append(Trajectory(t, x, ("over" if side > 0 else "under") if labels else None))
    path = tmp_path / f"demos_{n}_{labels}.csv"
    save_demos(DemoSet(tuple(demos)), path)
    return str(path)


def test_a_users_demonstrations_are_all_used_by_default(tmp_path, capsys):
    demos = _user_demos(tmp_path, 6, labels=True)
    out = tmp_path / "run"
    assert (
        main(["feedback", "--task", "planar_simple", "--demos", demos, *TINY, "--out", str(out)])
        == 0
    )
    captured = capsys.readouterr()
    assert json.loads((out / "config.json").read_text())["n_demos"] == 6
    assert "6 demos" in captured.out and "note" not in captured.err
    bundled = tmp_path / "bundled"
    assert main(["feedback", "--task", "planar_simple", *TINY, "--out", str(bundled)]) == 0
    assert (
        json.loads((bundled / "config.json").read_text())["n_demos"] == 2
    )  # a bundled pool: as before


def test_a_subsample_the_labels_cannot_balance_is_said(tmp_path, capsys):
    unlabelled = _user_demos(tmp_path, 6, labels=False)
    assert (
        main(
            ["feedback", "--task", "planar_simple", "--demos", unlabelled, "--n-demos", "2", *TINY]
        )
        == 0
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("negfb: note: ") and "not balanced" in err[0], err


def test_balance_note_names_what_cannot_be_balanced():
    t = np.linspace(0.0, 1.0, 5)

    def pool(*labels: str | None) -> DemoSet:
        return DemoSet(
            tuple(Trajectory(t, np.column_stack([t, t * k]), lab) for k, lab in enumerate(labels))
        )

    assert balance_note(pool("a", "b", "a", "b"), 2) is None
    assert balance_note(pool(None, None, None), 3) is None  # the whole pool: no subsample
    assert "at random" in balance_note(pool(None, None, None), 2)
    assert "one behaviour" in balance_note(pool("a", "a", "a"), 2)
    assert "b (1)" in balance_note(pool("a", "a", "a", "a", "b"), 4)
