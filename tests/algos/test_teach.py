"""Online SAC (``droneoffline teach``): exact resume, the replay record, the ``sac:PATH`` teacher."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from droneoffline import teach as teach_module
from droneoffline.algos.registry import command_line
from droneoffline.cli import app
from droneoffline.experiments.plots import find_runs
from droneoffline.runs import METRICS_FIELDS, RunConfig, TrainingError, checkpoint_dir, load_pickle
from droneoffline.teach import TeachConfig, _TeachRun, episode_seed, teach
from droneoffline.teachers import TeacherSpecError, make_teacher
from droneoffline.teachers.sac import squashed_sample

runner = CliRunner()


def _small(**kwargs: object) -> TeachConfig:
    base: dict[str, object] = dict(
        steps=700, eval_every=300, eval_episodes=1, checkpoint_every=300, random_steps=200, update_start=200
    )
    return TeachConfig.resolve("hover", **{**base, **kwargs})  # type: ignore[arg-type]


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]


def test_a_run_interrupted_mid_episode_resumes_to_the_unbroken_runs_weights_buffer_and_metrics(
    tmp_path: Path,
) -> None:
    cfg = _small()
    whole = tmp_path / "whole"
    teach(cfg, whole)

    broken = tmp_path / "broken"

    def stop(step: int) -> None:
        if step == 450:  # mid-episode (240-step episodes), between two checkpoints
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        teach(cfg, broken, on_step=stop)
    assert json.loads((broken / "state.json").read_text())["step"] == 450
    assert not (broken / "teacher.d3").exists()
    # the step-300 row says the run had trained a million seconds: the resumed clock starts there
    with (broken / "metrics.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        fields, kept = reader.fieldnames or [], [{**r, "seconds": "1000000.0"} for r in reader]
    with (broken / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(kept)
    teach(cfg, broken, resume=True)

    a = torch.load(whole / "policies" / "step-0000600.pt", weights_only=True)
    b = torch.load(broken / "policies" / "step-0000600.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with (
        np.load(whole / "checkpoint" / "buffer.npz") as x,
        np.load(broken / "checkpoint" / "buffer.npz") as y,
    ):
        assert set(x.files) == set(y.files)
        for name in x.files:
            np.testing.assert_array_equal(x[name], y[name], err_msg=name)
        assert x["seeds"].tolist() == [episode_seed(0, k) for k in range(len(x["seeds"]))]
        assert int(x["lengths"].sum()) + len(x["current_actions"]) == 700
    assert _rows(whole) == _rows(broken)
    assert [r["step"] for r in _rows(whole)] == ["300", "600"]
    with (broken / "metrics.csv").open(newline="") as f:
        seconds = [float(r["seconds"]) for r in csv.DictReader(f)]
    assert seconds[0] == 1e6 and seconds[1] > 1e6  # the clock goes on across the resume
    teachers = [make_teacher(f"sac:{run / 'teacher.d3'}") for run in (whole, broken)]
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (5, 24)).astype(np.float32)
    np.testing.assert_array_equal(
        teachers[0].act(obs, deterministic=True), teachers[1].act(obs, deterministic=True)
    )


def test_teach_writes_offline_metrics_columns_and_refuses_a_folder_that_holds_a_run(tmp_path: Path) -> None:
    out = tmp_path / "teacher"
    result = runner.invoke(
        app,
        [
            "teach",
            "--task",
            "hover",
            "--steps",
            "300",
            "--eval-every",
            "150",
            "--eval-episodes",
            "1",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "use --teacher sac:" in result.stdout
    with (out / "metrics.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == METRICS_FIELDS
        assert [r["step"] for r in reader] == ["150", "300"]
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == "sac" and config["dataset"] == "droneoffline/Hover-v0"
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = runner.invoke(app, ["teach", "--task", "hover", "--steps", "300", "--out", str(out)])
    assert again.exit_code == 2 and "already holds a run" in again.output
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "teacher.d3").write_text("my own file")
    mixed = runner.invoke(app, ["teach", "--task", "hover", "--steps", "300", "--out", str(mine)])
    assert mixed.exit_code == 2 and "holds files but no run" in mixed.output
    assert [p.name for p in mine.iterdir()] == ["teacher.d3"] and (
        mine / "teacher.d3"
    ).read_text() == "my own file"


def test_sac_teacher_samples_its_own_squashed_gaussian_from_a_policy_snapshot(tmp_path: Path) -> None:
    cfg = _small(steps=300, eval_every=0, checkpoint_every=300)
    run = tmp_path / "run"
    teach(cfg, run)
    whole = make_teacher(f"sac:{run / 'teacher.d3'}")
    snap = make_teacher(f"sac:{run / 'policies' / 'step-0000300.pt'}")
    obs = np.zeros((6, 24), np.float32)
    obs[:, 6] = 1.0
    mean, std = snap.distribution(obs)
    np.testing.assert_array_equal(mean, whole.distribution(obs)[0])
    assert (np.abs(mean) < 1).all() and (std > 0).all()
    sampled = snap.act(obs, rng=np.random.default_rng(3))
    # tanh(mu + sigma * eps): inside the open box, never clipped onto a bound
    assert (np.abs(sampled) < 1).all()
    expected = squashed_sample(np.arctanh(mean), np.log(std), np.random.default_rng(3))
    np.testing.assert_allclose(sampled, expected, atol=1e-5)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("sac", "expected sac:NAME or sac:PATH"),
        ("sac:gate", "no shipped SAC teacher 'gate'"),
        ("sac:/nowhere/teacher.d3", "does not load: no SAC checkpoint at /nowhere/teacher.d3"),
    ],
)
def test_sac_specs_that_do_not_load_are_clear_errors(spec: str, message: str) -> None:
    with pytest.raises(TeacherSpecError, match=message):
        make_teacher(spec)


def test_sigterm_stops_teach_at_a_step_and_resume_goes_on_from_it(tmp_path: Path) -> None:
    import subprocess  # noqa: PLC0415  (only this test)
    import sys  # noqa: PLC0415
    import time  # noqa: PLC0415

    run = tmp_path / "run"
    args = ["teach", "--task", "hover", "--steps", "100000", "--eval-every", "500", "--eval-episodes", "1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "droneoffline.cli", *args, "--out", str(run)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while not (run / "checkpoint").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None and (run / "checkpoint").exists(), "no checkpoint within 240 s"
    proc.terminate()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "droneoffline teach --resume" in err and "Traceback" not in err
    step = json.loads((run / "state.json").read_text())["step"]
    assert 500 <= step < 100_000
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "steps": step + 300}))  # a short rest of the run
    again = runner.invoke(app, ["teach", "--resume", str(run)])
    assert again.exit_code == 0, again.output
    assert json.loads((run / "state.json").read_text())["step"] == step + 300
    assert (run / "teacher.d3").exists()


def test_a_learned_temperature_moves_from_its_start_and_the_default_stays_the_papers_fixed_one(
    tmp_path: Path,
) -> None:
    learned = _small(
        steps=400, eval_every=400, checkpoint_every=400, initial_temperature=0.5, temp_learning_rate=1e-2
    )
    teach(learned, tmp_path / "learned")
    fixed = _small(steps=400, eval_every=400, checkpoint_every=400)
    teach(fixed, tmp_path / "fixed")
    temps = {name: float(_rows(tmp_path / name)[-1]["temp"]) for name in ("learned", "fixed")}
    assert abs(temps["fixed"] - 0.001) < 1e-9
    assert abs(temps["learned"] - 0.5) > 0.01  # 200 Adam steps at 1e-2 on log(temperature)
    saved = json.loads((tmp_path / "learned" / "config.json").read_text())
    assert (saved["initial_temperature"], saved["temp_learning_rate"]) == (0.5, 1e-2)
    old = json.loads((tmp_path / "fixed" / "config.json").read_text())
    for key in ("initial_temperature", "temp_learning_rate", "updates_per_step"):
        old.pop(key)  # a run saved before these settings existed
    sac = _TeachRun(TeachConfig(**old), tmp_path / "old").sac.config
    assert (sac.initial_temperature, sac.temp_learning_rate) == (0.001, 0.0)  # the paper's, fixed
    # results keep teach runs that differ in these settings apart, and read the old one as the default
    described = {
        name: RunConfig.from_json(json.loads((tmp_path / name / "config.json").read_text())).describe()
        for name in ("learned", "fixed")
    }
    assert (
        described["learned"]["initial_temperature"] == 0.5
        and described["learned"]["temp_learning_rate"] == 1e-2
    )
    assert RunConfig.from_json(old).describe() == described["fixed"]
    # the command the results page gives for it remakes it: teach, with every setting
    made = command_line(RunConfig.from_json(saved))
    assert made.startswith("droneoffline teach --task hover --seed 0 --steps 400 --preset cpu")
    assert "--initial-temperature 0.5 --temp-learning-rate 0.01 --updates-per-step 1" in made
    assert runner.invoke(app, [*made.split()[1:], "--help"]).exit_code == 0


def test_updates_per_step_does_that_many_sac_updates_after_each_step(tmp_path: Path) -> None:
    counted = {}
    for n in (1, 2):
        run = tmp_path / f"x{n}"
        teach(_small(steps=400, eval_every=0, checkpoint_every=400, updates_per_step=n), run)
        ckpt = checkpoint_dir(run)
        assert ckpt is not None
        counted[n] = load_pickle(ckpt / "state.pkl")["counted"]
        assert json.loads((run / "config.json").read_text())["updates_per_step"] == n
    # updates start once the buffer holds more than a batch (256 transitions): steps 258-400
    assert counted == {1: 143, 2: 286}


def test_a_task_whose_episodes_do_not_replay_alone_resumes_through_its_whole_history(tmp_path: Path) -> None:
    # on hover_downfall the finished episodes are flown again before the one in progress; a
    # record that does not replay is refused instead of resumed into another run
    cfg = TeachConfig.resolve(
        "hover_downfall", steps=500, eval_every=0, checkpoint_every=250, random_steps=500, update_start=400
    )
    run = tmp_path / "run"

    def stop(step: int) -> None:
        if step == 300:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        teach(cfg, run, on_step=stop)
    ckpt = checkpoint_dir(run)
    assert ckpt is not None
    saved = dict(np.load(ckpt / "buffer.npz"))
    assert len(saved["lengths"]) >= 2  # finished episodes to fly again
    shutil.copytree(run, tmp_path / "bad")
    bad = dict(saved)
    bad["observations"] = bad["observations"].copy()
    bad["observations"][int(saved["lengths"][0])] += 1.0  # episode 0's last observation
    bad_ckpt = checkpoint_dir(tmp_path / "bad")
    assert bad_ckpt is not None
    np.savez(bad_ckpt / "buffer.npz", **bad)
    with pytest.raises(TrainingError, match="does not replay"):
        teach(cfg, tmp_path / "bad", resume=True)
    teach(cfg, run, resume=True)
    assert json.loads((run / "finished.json").read_text())["step"] == 500


def test_a_run_that_stops_early_ends_there_and_counts_as_finished_in_results(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the stop rule (three evaluations in a row near the expert) loosened so that a short run meets it
    monkeypatch.setattr(teach_module, "STOP_WITHIN", 1000.0)
    out = tmp_path / "sac"
    teach(_small(steps=3000, eval_every=100, checkpoint_every=100), out)
    assert json.loads((out / "finished.json").read_text()) == {"step": 300, "early_stop": True}
    assert [r["step"] for r in _rows(out)] == ["100", "200", "300"]
    (run,) = find_runs(tmp_path)
    assert (run.done, run.total, run.finished) == (300, 300, True)
