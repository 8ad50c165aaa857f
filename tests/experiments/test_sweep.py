"""Sweeps on a real local Ray instance: every run, resumption, and the messages around it."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import make_dataset
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.keep import SMALL_FILES, KeepError, conflict, keep
from droneoffline.experiments.sweep import PlannedRun, SweepError, _report_progress, parse_seeds, plan
from droneoffline.runs import load_run, saved_step

runner = CliRunner()


def test_parse_seeds() -> None:
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5,1,2-3") == [1, 2, 3, 5]
    with pytest.raises(SweepError, match="malformed seeds 'a-b'"):
        parse_seeds("a-b")
    with pytest.raises(SweepError, match="a seed is not negative"):
        parse_seeds("-1,2")
    with pytest.raises(SweepError, match="more than 10,000 seeds in one sweep"):
        parse_seeds("0-99999999999")  # refused before a list of that length is made


def test_a_two_task_two_algo_two_seed_sweep_on_local_ray_and_its_resumption(tmp_path: Path) -> None:
    for alias in ("hover-medium-v0", "hover-expert-v0", "zigzag-medium-v0", "zigzag-expert-v0"):
        make_dataset(alias, episodes=2)
    out = tmp_path / "sweep"
    args = [
        "sweep",
        "--dataset-kind",
        "medium",
        "--tasks",
        "hover,zigzag",
        "--algos",
        "bc,exp-cql",
        "--seeds",
        "0-1",
        "--steps",
        "4",
        "--eval-every",
        "2",
        "--eval-episodes",
        "1",
        "--final-episodes",
        "1",
        "--num-cpus",
        "2",
        "--out",
        str(out),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "done: 8 runs trained, 0 already finished" in result.stdout
    for task in ("hover", "zigzag"):
        for algo in ("bc", "exp-cql"):
            for seed in (0, 1):
                assert (out / task / algo / f"seed-{seed}" / "model.d3").exists()
    table = runner.invoke(app, ["results", str(out), "--json"])
    assert table.stdout.count('"seeds": 2') == 4
    assert '"dataset": "zigzag-expert-v0", "algo": "exp-cql"' in table.stdout  # EXP-CQL: expert data

    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert "done: 0 runs trained, 8 already finished" in again.stdout

    at = args.index("--steps") + 1
    longer = runner.invoke(app, [*args[:at], "6", *args[at + 1 :]])  # the same out folder, --steps 6
    assert longer.exit_code == 2
    assert "was made with steps=4 (this sweep: 6): remove it or use another --out" in longer.stderr
    other = runner.invoke(app, [*args, "--preset", "long"])  # the same runs at another preset
    errors = [line for line in other.stderr.splitlines() if not line.startswith("note: ")]
    assert other.exit_code == 2 and len(errors) == 1 and errors[0].startswith("error: ")
    assert "preset='cpu' (this sweep: 'long')" in other.stderr
    unknown = runner.invoke(app, [*args[:-1], str(tmp_path / "new"), "--preset", "lng"])
    assert unknown.exit_code == 2 and "unknown preset 'lng'; valid: cpu, long, paper" in unknown.stderr
    assert not (tmp_path / "new").exists()


def test_a_sweep_passes_the_algorithm_settings_to_every_run_and_checks_them(tmp_path: Path) -> None:
    make_dataset("hover-medium-v0", episodes=2)
    out = tmp_path / "sweep"
    base = [
        "sweep",
        "--tasks",
        "hover",
        "--dataset-kind",
        "medium",
        "--algos",
        "cql,adv-cql",
        "--seeds",
        "0",
        "--steps",
        "2",
    ]
    base += ["--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1", "--num-cpus", "1"]
    base += ["--out", str(out)]
    typo = runner.invoke(app, [*base, "--aggregate-from", "teachr"])
    assert typo.exit_code == 2 and "--aggregate-from 'teachr' is not one of: teacher, dataset" in typo.stderr
    assert not out.exists()  # refused before any run started
    settings = ["--initial-temperature", "0.5", "--temp-learning-rate", "0", "--advice-weight", "0.2"]
    settings += ["--aggregate-every", "0", "--aggregate-from", "dataset", "--action-samples", "3"]
    result = runner.invoke(app, [*base, *settings])
    assert result.exit_code == 0, result.output
    for algo in ("cql", "adv-cql"):
        cfg = json.loads((out / "hover" / algo / "seed-0" / "config.json").read_text())
        assert (cfg["initial_temperature"], cfg["temp_learning_rate"], cfg["action_samples"]) == (0.5, 0.0, 3)
        if algo == "adv-cql":
            assert (cfg["advice_weight"], cfg["aggregate_every"], cfg["aggregate_from"]) == (
                0.2,
                0,
                "dataset",
            )
        else:  # a run records only the settings its algorithm uses; CQL aggregates only if asked
            assert "advice_weight" not in cfg and cfg["aggregate_every"] == 0 and cfg["teacher"] == ""
        with (out / "hover" / algo / "seed-0" / "metrics.csv").open() as f:
            assert [float(row["temp"]) for row in csv.DictReader(f)] == [pytest.approx(0.5)]  # rate 0
    plain = runner.invoke(app, base)  # the same folder without the settings: refused, not mixed in
    assert plain.exit_code == 2
    assert "initial_temperature=0.5 (this sweep: 1.0)" in plain.stderr
    assert "temp_learning_rate=0.0 (this sweep: 0.0001)" in plain.stderr
    assert "action_samples=3 (this sweep: 4)" in plain.stderr


def test_a_sweep_checks_every_dataset_before_it_starts(tmp_path: Path) -> None:
    make_dataset("hover-medium-v0", episodes=1)
    result = runner.invoke(
        app,
        [
            "sweep",
            "--tasks",
            "hover",
            "--dataset-kind",
            "medium",
            "--algos",
            "bc,exp-cql",
            "--seeds",
            "0",
            "--out",
            str(tmp_path),
        ],
    )
    assert result.exit_code == 2 and "no dataset 'hover-expert-v0'" in result.stderr
    bad = runner.invoke(
        app,
        ["sweep", "--tasks", "hover", "--dataset-kind", "medium", "--algos", "dqn", "--out", str(tmp_path)],
    )
    assert bad.exit_code == 2 and "unknown algo 'dqn'" in bad.stderr
    # --dataset-version picks the version of the --dataset-kind data; EXP-CQL keeps expert-v0
    make_dataset("hover-expert-v0", episodes=1)
    v1 = runner.invoke(
        app,
        [
            "sweep",
            "--dataset-kind",
            "medium",
            "--tasks",
            "hover",
            "--algos",
            "bc,exp-cql",
            "--dataset-version",
            "1",
            "--out",
            str(tmp_path),
        ],
    )
    assert v1.exit_code == 2 and "no dataset 'hover-medium-v1'" in v1.stderr
    planned = plan(["hover"], ["bc", "exp-cql"], [0], "medium", tmp_path, version=1)
    assert [r.dataset for r in planned] == ["hover-medium-v1", "hover-expert-v0"]


def test_without_ray_the_sweep_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make_dataset("hover-medium-v0", episodes=1)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails as if it were not installed
    result = runner.invoke(
        app,
        [
            "sweep",
            "--dataset-kind",
            "medium",
            "--tasks",
            "hover",
            "--algos",
            "bc",
            "--seeds",
            "0",
            "--steps",
            "2",
            "--out",
            str(tmp_path),
        ],
    )
    assert result.exit_code == 2
    assert "pip install 'droneoffline[ray]'" in result.stderr


def test_a_sweep_over_datasets_evaluates_every_final_model_keeps_it_and_never_overwrites_a_kept_run(
    tmp_path: Path,
) -> None:
    make_dataset("hover-medium-v0", episodes=1)
    make_dataset("hover-expert-v0", episodes=1)
    out, kept = tmp_path / "sweep", tmp_path / "kept"
    args = ["sweep", "--datasets", "hover-medium-v0,hover-expert-v0", "--algos", "bc", "--seeds", "0"]
    args += ["--steps", "2", "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "2"]
    args += ["--num-cpus", "1", "--keep", str(kept)]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    for alias in ("hover-medium-v0", "hover-expert-v0"):
        saved = json.loads((out / alias / "bc" / "seed-0" / "evaluations.json").read_text())
        assert [(e["episodes"], e["step"]) for e in saved] == [(2, 2)]
    assert result.stdout.count("      kept ") == 2
    copies = {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()}
    assert {p.name for p in copies} == set(SMALL_FILES)
    log = (out / "sweep.log").read_text().splitlines()
    assert log[0].endswith(f"sweep: 2 runs (hover-medium-v0,hover-expert-v0 x bc x seeds 0) into {out}")
    assert sum(line.endswith("hover-expert-v0/bc/seed-0: queued") for line in log) == 1
    assert sum("finished, normalised score" in line for line in log) == 2 and "done: 2 runs" in log[-1]
    assert all(re.match(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d ", line) for line in log)  # each timestamped

    # a fresh out folder: the kept runs are not trained again, and nothing kept changes
    fresh = runner.invoke(app, [*args, "--out", str(tmp_path / "two")])
    assert fresh.exit_code == 0 and "done: 0 runs trained, 2 already finished" in fresh.stdout, fresh.output
    assert not (tmp_path / "two" / "hover-expert-v0").exists()
    assert {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()} == copies
    # kept runs without the final evaluation a sweep asks for, and nothing to finish them from
    unevaluated = runner.invoke(app, [*args[:14], "3", *args[15:], "--out", str(tmp_path / "four")])
    assert unevaluated.exit_code == 2
    assert "without an evaluation of its final model on 3 episodes" in unevaluated.stderr
    assert not (tmp_path / "four").exists()
    # kept runs made with other settings stop the sweep before anything runs
    other = runner.invoke(app, [*args[:8], "3", *args[9:], "--out", str(tmp_path / "three")])
    assert other.exit_code == 2
    assert "was made with steps=2 (this sweep: 3): remove it or keep into another folder" in other.stderr
    assert not (tmp_path / "three").exists()  # no folder, no log: nothing started
    # a run finished in the out folder but never kept (the sweep stopped before it) is kept now
    medium = kept / "hover-medium-v0" / "bc" / "seed-0"
    for path in medium.iterdir():
        path.unlink()
    later = runner.invoke(app, [*args, "--out", str(out)])
    assert later.exit_code == 0 and "(finished earlier)" in later.stdout, later.output
    assert {p: p.read_bytes() for p in kept.rglob("*") if p.is_file()} == copies
    # another run's files under the same name are never overwritten, by `keep` or by a sweep
    expert = kept / "hover-expert-v0" / "bc" / "seed-0"
    metrics, evaluations = expert / "metrics.csv", expert / "evaluations.json"
    metrics.write_bytes(copies[metrics] + b"9,9\n")
    (medium / "metrics.csv").unlink()
    command = runner.invoke(app, ["keep", str(out), "--into", str(kept)])
    assert command.exit_code == 2 and "nothing was copied" in command.stderr
    assert metrics.read_bytes() == copies[metrics] + b"9,9\n" and not (medium / "metrics.csv").exists()
    # a sweep takes a finished copy for the run, whatever the out folder holds: nothing to
    # train or copy there; a copy without its metrics is unfinished: the run is kept again
    skipped = runner.invoke(app, [*args, "--out", str(out)])
    assert skipped.exit_code == 0 and "done: 0 runs trained, 2 already finished" in skipped.stdout
    assert "hover-medium-v0/bc/seed-0 (finished earlier)" in skipped.stdout
    assert metrics.read_bytes() == copies[metrics] + b"9,9\n"
    assert (medium / "metrics.csv").read_bytes() == copies[medium / "metrics.csv"]
    evaluations.unlink()  # an unfinished copy of another run: finishing the run there would mix them
    clash = runner.invoke(app, [*args, "--out", str(out)])
    assert clash.exit_code == 2 and "holds another run (metrics.csv differs" in clash.stderr
    evaluations.write_bytes(copies[evaluations])
    # a sweep over tasks looks for its kept runs where a sweep over datasets keeps them
    by_task = runner.invoke(
        app,
        ["sweep", "--tasks", "hover", "--dataset-kind", "medium", *args[3:], "--out", str(tmp_path / "five")],
    )
    assert by_task.exit_code == 0, by_task.output
    assert "done: 0 runs trained, 1 already finished" in by_task.stdout
    assert not (tmp_path / "five" / "hover").exists()
    # an --out or --keep that is a file: one line, before anything starts
    plain = tmp_path / "a-file"
    plain.write_text("not a folder")
    for flag in ("--out", "--keep"):
        refused = runner.invoke(app, [*args[:-2], "--keep", str(kept), "--out", str(out), flag, str(plain)])
        assert refused.exit_code == 2 and f"{flag} {plain} is a file: give a folder" in refused.stderr
    assert plain.read_text() == "not a folder"

    # a run whose evaluation was lost (killed during it) is evaluated again, not trained again,
    # and its copy keeps the evaluation only it still holds beside the new one
    metrics.write_bytes(copies[metrics])
    shutil.copy(out / "hover-medium-v0" / "bc" / "seed-0" / "metrics.csv", medium / "metrics.csv")
    (out / "hover-expert-v0" / "bc" / "seed-0" / "evaluations.json").unlink()
    trained = (out / "hover-expert-v0" / "bc" / "seed-0" / "metrics.csv").read_bytes()
    again = runner.invoke(app, [*args[:14], "3", *args[15:], "--out", str(out)])
    assert again.exit_code == 0 and "done: 2 runs trained, 0 already finished" in again.stdout, again.output
    assert "hover-expert-v0/bc/seed-0: finished, normalised score" in again.stdout
    assert again.stdout.count("(resumed from update 2)") == 2  # from the last checkpoint: no update again
    assert (out / "hover-expert-v0" / "bc" / "seed-0" / "metrics.csv").read_bytes() == trained
    saved = json.loads((kept / "hover-expert-v0" / "bc" / "seed-0" / "evaluations.json").read_text())
    assert sorted(e["episodes"] for e in saved) == [2, 3]
    both = runner.invoke(app, [*args, "--tasks", "hover"])
    assert both.exit_code == 2 and "give --tasks or --datasets" in both.stderr
    exp = runner.invoke(app, [*args[:4], "exp-cql", *args[5:]])
    assert exp.exit_code == 2 and "exp-cql with --datasets" in exp.stderr


def test_progress_reports_each_new_evaluation_row_once_and_never_a_row_being_written(tmp_path: Path) -> None:
    run = PlannedRun("hover", "cql", 0, "hover-expert-v0", tmp_path / "run")
    run.run_dir.mkdir()
    metrics = run.run_dir / "metrics.csv"
    heard: list[tuple[int, int, float | None]] = []

    def look() -> None:
        _report_progress({"ref": run}, seen, {"ref": 10000}, lambda r, s, n, x: heard.append((s, n, x)))

    seen = {"ref": 0}
    look()  # no metrics.csv yet
    metrics.write_text("step,seconds,normalized_score\r\n1000,9.5,41.25\r\n")
    look()
    look()  # the same row again: nothing new
    with metrics.open("a") as f:
        f.write("2000,19.1,4")  # a row still being written
    look()
    with metrics.open("a") as f:
        f.write("7.5\r\n3000,28.0,50.0\r\n4000,37.2,52.5\r\n")  # three rows between two looks
    look()
    assert heard == [(1000, 10000, 41.25), (2000, 10000, 47.5), (3000, 10000, 50.0), (4000, 10000, 52.5)]
    seen = {"ref": 4000}  # a resumed run is heard from after the update it resumed from
    look()
    assert len(heard) == 4


def test_keep_refuses_a_run_folder_that_is_not_here_and_makes_nothing(tmp_path: Path) -> None:
    """A cluster's run on another node leaves an empty folder on this one: nothing to keep."""
    run_dir = tmp_path / "runs" / "hover-expert-v0" / "bc" / "seed-0"
    run_dir.mkdir(parents=True)
    with pytest.raises(KeepError, match=r"no config\.json or metrics\.csv there"):
        keep(run_dir, tmp_path / "kept" / "hover-expert-v0" / "bc" / "seed-0")
    assert not (tmp_path / "kept").exists()


def test_a_copy_where_the_run_has_nothing_is_named_as_such(tmp_path: Path) -> None:
    run_dir, target = tmp_path / "run", tmp_path / "kept"
    run_dir.mkdir()
    target.mkdir()
    assert conflict(run_dir, target) is None  # nothing on either side: nothing to overwrite
    (target / "config.json").write_text("{}")
    assert f"{target} holds a run (config.json) where {run_dir} has none" in str(conflict(run_dir, target))
    (run_dir / "config.json").write_text("{}")
    assert conflict(run_dir, target) is None  # the same run's config
    (target / "metrics.csv").write_text("step\n1\n")
    (run_dir / "metrics.csv").write_text("step\n2\n")
    assert "holds another run (metrics.csv differs" in str(conflict(run_dir, target))


def test_sigterm_stops_a_local_ray_sweep_like_ctrl_c_and_leaves_the_checkpoint(tmp_path: Path) -> None:
    # a sweep started in the background ignores SIGINT, so `kill` (SIGTERM) is how it is stopped;
    # Ray's own SIGTERM handler would abort the process without a word or a last log line
    make_dataset("hover-expert-v0", episodes=1)
    out = tmp_path / "sweep"
    run = out / "hover-expert-v0" / "cql" / "seed-0"
    args = ["sweep", "--datasets", "hover-expert-v0", "--algos", "cql", "--seeds", "0", "--steps", "100000"]
    args += ["--eval-every", "20", "--eval-episodes", "1", "--num-cpus", "1", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-c", "from droneoffline.cli import main; main()", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while saved_step(run) == 0 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.5)
    assert proc.poll() is None and saved_step(run) >= 20, "no checkpoint within 240 s"
    proc.terminate()
    out_text, err = proc.communicate(timeout=120)
    stopped = "interrupted: finished runs are kept; start the same sweep again to go on"
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == stopped and "SIGTERM received" not in out_text + err
    assert (out / "sweep.log").read_text().splitlines()[-1].endswith(stopped)
    assert 20 <= saved_step(run) < 100_000
    load_run(run)  # the checkpoint left behind loads


def test_a_run_kept_under_a_renamed_ids_old_name_is_not_trained_again(tmp_path: Path) -> None:
    # hover-medium-v1 was renamed hover-noisy-expert-v1 at release 1.0 (the same episodes)
    for alias in ("hover-medium-v1", "hover-noisy-expert-v1"):
        make_dataset(alias, episodes=2)
    keep = tmp_path / "kept"
    args = ["--algos", "bc", "--seeds", "0", "--steps", "4", "--eval-every", "4", "--eval-episodes", "1"]
    args += ["--final-episodes", "1", "--num-cpus", "1", "--keep", str(keep)]
    old = runner.invoke(app, ["sweep", "--datasets", "hover-medium-v1", "--out", str(tmp_path / "a"), *args])
    assert old.exit_code == 0, old.output
    assert (keep / "hover-medium-v1" / "bc" / "seed-0" / "metrics.csv").exists()
    new = runner.invoke(
        app, ["sweep", "--datasets", "hover-noisy-expert-v1", "--out", str(tmp_path / "b"), *args]
    )
    assert new.exit_code == 0, new.output
    assert not (tmp_path / "b" / "hover-noisy-expert-v1").exists()  # nothing trained
    assert not (keep / "hover-noisy-expert-v1").exists()  # nor kept twice
    other = runner.invoke(
        app, ["sweep", "--datasets", "hover-noisy-expert-v1", "--out", str(tmp_path / "c"), *args[:-2]]
    )
    assert other.exit_code == 0 and (tmp_path / "c" / "hover-noisy-expert-v1" / "bc" / "seed-0").exists()
