"""Bad input a user could give: one line and exit 2 before any work, and nothing that exists
written over. Each case was a traceback, or a silent overwrite, before."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import make_dataset
from typer.testing import CliRunner

from droneoffline.cli import app

runner = CliRunner()


def _one_line(result: object, message: str) -> None:
    assert result.exit_code == 2, result.output  # type: ignore[attr-defined]
    lines = result.stderr.strip().splitlines()  # type: ignore[attr-defined]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines


def _trained(dataset: str, out: Path) -> Path:
    args = ["train", "--algo", "bc", "--dataset", dataset, "--steps", "2", "--eval-every", "2"]
    made = runner.invoke(app, [*args, "--eval-episodes", "1", "--out", str(out)])
    assert made.exit_code == 0, made.output
    evaluated = runner.invoke(app, ["evaluate", str(out), "--episodes", "1"])  # finished: it can be kept
    assert evaluated.exit_code == 0, evaluated.output
    return out


def test_paths_the_system_refuses_are_one_line(hover_expert: str, tmp_path: Path) -> None:
    plain = tmp_path / "a-file"
    plain.write_text("mine")
    args = ["train", "--algo", "bc", "--dataset", hover_expert, "--steps", "2", "--out", str(plain / "run")]
    _one_line(runner.invoke(app, args), f"{plain / 'run'}: Not a directory")
    run = _trained(hover_expert, tmp_path / "runs" / "bc")
    _one_line(runner.invoke(app, ["keep", str(tmp_path / "runs"), "--into", str(plain)]), "Not a directory")
    assert plain.read_text() == "mine"
    # report writes over a page it made before, and over nothing else
    page = tmp_path / "page.md"
    assert runner.invoke(app, ["report", str(tmp_path / "runs"), "--out", str(page)]).exit_code == 0
    assert runner.invoke(app, ["report", str(tmp_path / "runs"), "--out", str(page)]).exit_code == 0
    refused = runner.invoke(app, ["report", str(tmp_path / "runs"), "--out", str(plain)])
    _one_line(refused, f"{plain} exists and is not a page `report` made")
    _one_line(runner.invoke(app, ["report", str(tmp_path / "runs"), "--out", str(tmp_path)]), "is a folder")
    # nor over a figure of the user's that has a name it draws, where its page does not show it
    drawn = sorted(p.name for p in (tmp_path / "figures").iterdir())
    theirs = tmp_path / "theirs"
    (theirs / "figures").mkdir(parents=True)
    (theirs / "figures" / drawn[0]).write_text("my own figure")
    clash = runner.invoke(app, ["report", str(tmp_path / "runs"), "--out", str(theirs / "page.md")])
    _one_line(clash, f"holds {drawn[0]}, which no page `report` made in {theirs} shows")
    assert [p.name for p in theirs.iterdir()] == ["figures"]  # no page, no hidden folder left
    assert [p.read_text() for p in (theirs / "figures").iterdir()] == ["my own figure"]
    # a README to put the summary in that is not there: refused before the page is written
    fresh = tmp_path / "fresh" / "page.md"
    missing = [
        "report",
        str(tmp_path / "runs"),
        "--out",
        str(fresh),
        "--summary-into",
        str(tmp_path / "no.md"),
    ]
    _one_line(runner.invoke(app, missing), f"cannot read {tmp_path / 'no.md'}")
    assert not fresh.parent.exists()
    # a file asked for in a folder that is not there is named as asked, not as its temporary twin
    nowhere = tmp_path / "no-such" / "card.md"
    _one_line(
        runner.invoke(app, ["datasets", "card", hover_expert, "--out", str(nowhere)]),
        f"{nowhere}: no folder {nowhere.parent}",
    )
    # a card is never written over what is there
    _one_line(
        runner.invoke(app, ["datasets", "card", hover_expert, "--out", str(plain)]), "exists: remove it"
    )
    assert plain.read_text() == "mine"
    # an evaluations file that cannot take one more: refused before the episodes, left as it was
    good = (run / "evaluations.json").read_text()
    good_config = (run / "config.json").read_text()
    (run / "evaluations.json").write_text("{not json")
    _one_line(runner.invoke(app, ["evaluate", str(run), "--episodes", "1"]), "is not a list of evaluations")
    assert (run / "evaluations.json").read_text() == "{not json"
    # ... and a kept copy's likewise, by `keep`
    (run / "evaluations.json").write_text(good)
    kept = tmp_path / "kept"
    assert runner.invoke(app, ["keep", str(tmp_path / "runs"), "--into", str(kept)]).exit_code == 0
    (kept / "bc" / "evaluations.json").write_text("[1, 2]")
    _one_line(runner.invoke(app, ["keep", str(tmp_path / "runs"), "--into", str(kept)]), "nothing was copied")
    assert (kept / "bc" / "evaluations.json").read_text() == "[1, 2]"
    # a run whose config is broken is named, not passed over in silence
    (run / "config.json").write_text("[]")
    skipped = runner.invoke(app, ["keep", str(tmp_path / "runs"), "--into", str(tmp_path / "kept-2")])
    assert skipped.exit_code == 0 and "kept 0 finished runs" in skipped.stdout
    assert f"skipped {run}: " in skipped.stderr
    (run / "config.json").write_text(good_config)
    for inside in (tmp_path / "runs", tmp_path / "runs" / "kept"):
        _one_line(runner.invoke(app, ["keep", str(tmp_path / "runs"), "--into", str(inside)]), "is inside")
    assert not (tmp_path / "runs" / "kept").exists()
    # verify against a recipes folder without checksums is bad input, not "nothing to verify"
    _one_line(
        runner.invoke(app, ["datasets", "verify", "--recipes", str(tmp_path / "nope")]), "no checksums file"
    )
    # a metrics.csv that is not text
    (run / "metrics.csv").write_bytes(b"\xff\xfe\x00garbage")
    _one_line(runner.invoke(app, ["results", str(tmp_path / "runs")]), "metrics.csv is unreadable")
    # a model file that is not a model
    (run / "metrics.csv").unlink()
    (run / "model.d3").write_bytes(b"not a model")
    _one_line(
        runner.invoke(app, ["evaluate", str(run), "--episodes", "1", "--no-save"]), "does not load as a model"
    )


def test_bad_settings_and_names_stop_before_any_run(
    hover_expert: str, datasets_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    train = ["train", "--algo", "bc", "--dataset", hover_expert, "--steps", "2", "--out", str(out)]
    _one_line(runner.invoke(app, [*train, "--teacher", "pid:std=abc"]), "pid:std=abc")
    _one_line(runner.invoke(app, [*train, "--set", "batch_size=0"]), "--set batch_size=0: must be at least 1")
    adv = ["train", "--algo", "adv-cql", *train[3:], "--advice-weight", "nan"]
    _one_line(runner.invoke(app, adv), "--advice-weight must be a finite number, got nan")
    baseline = ["train", "--algo", "adv-cql", *train[3:], "--advice-baseline", "median"]
    _one_line(runner.invoke(app, baseline), "--advice-baseline 'median' is not one of: none, batch-mean")
    variant = ["train", "--algo", "adv-cql", *train[3:], "--advice", "conditional"]
    _one_line(runner.invoke(app, variant), "--advice 'conditional' is not one of: state, marginal")
    weight = ["train", "--algo", "adv-cql", *train[3:], "--advice-weight", "heavy"]
    _one_line(runner.invoke(app, weight), "--advice-weight 'heavy': give a number or temperature")
    assert not out.exists()
    assert runner.invoke(app, [*train[:-1], str(out / "seeded"), "--set", "aggregate_seed=0"]).exit_code == 0
    transfer = [
        "transfer",
        "--out",
        str(out / "transfer"),
        "--source",
        hover_expert,
        "--target",
        hover_expert,
    ]
    _one_line(runner.invoke(app, [*transfer, "--algos", "bc,nosuch"]), "unknown algo 'nosuch'")
    _one_line(runner.invoke(app, [*transfer, "--algos", ""]), "no algorithms")
    assert not (out / "transfer").exists()  # bc was not trained first
    sweep = ["sweep", "--datasets", hover_expert, "--algos", "", "--out", str(out / "sweep")]
    _one_line(runner.invoke(app, sweep), "--algos names no algorithm")
    teach = ["teach", "--task", "hover", "--steps", "100", "--out", str(out / "teach")]
    _one_line(runner.invoke(app, [*teach, "--device", "nosuch"]), "unknown device 'nosuch'")
    bad = tmp_path / "teach-run"
    bad.mkdir()
    for config in ("garbage{", "[]", "{}"):
        (bad / "config.json").write_text(config)
        _one_line(runner.invoke(app, ["teach", "--resume", str(bad)]), "is not a teach run config")
    _one_line(
        runner.invoke(app, ["collect", "--task", "hover", "--episodes", "1", "--kind", "bad kind"]),
        "--kind 'bad kind': lower-case letters",
    )
    # numbers out of what the libraries take, refused before any work
    _one_line(runner.invoke(app, [*train, "--seed", str(2**32)]), "seed 4294967296 is outside 0-4294967295")
    _one_line(runner.invoke(app, [*train, "--set", "batch_size=99999999999"]), "is more than")
    _one_line(
        runner.invoke(app, [*sweep[:4], "bc", "--seeds", "4294967296", *sweep[5:]]), "a seed is at most"
    )
    collect = ["collect", "--task", "hover", "--episodes", "2", "--workers", "1"]
    _one_line(runner.invoke(app, [*collect, "--seed", str(2**32 - 1)]), "are outside 0-4294967295")
    _one_line(runner.invoke(app, [*collect, "--noise", "inf"]), "action noise must be a finite number")
    truncated = [*collect, "--noise", "1000", "--noise-mode", "truncate"]
    _one_line(runner.invoke(app, truncated), "truncated action noise of std 1000 is above 100")
    assert [p.name for p in out.iterdir()] == ["seeded"] and not datasets_dir.joinpath("local").exists()


def test_looking_at_datasets_makes_nothing_and_hides_nothing(
    hover_expert: str, datasets_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a version with a leading zero is not the version it looks like
    _one_line(runner.invoke(app, ["datasets", "show", "hover-expert-v00"]), "malformed dataset id")
    # a selection that matches nothing names only the options given
    none = runner.invoke(app, ["datasets", "get", "--task", "nosuch"])
    _one_line(none, "no dataset of the suite matches --task nosuch;")
    assert "--kind" not in none.stderr
    # an unreadable dataset of ours is named beside the listing, not left out silently
    broken = datasets_dir / "droneoffline" / "hover" / "expert-v1"
    broken.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(datasets_dir / "droneoffline" / "hover" / "expert-v0", broken)
    (broken / "data" / "metadata.json").write_text("{not json")
    listed = runner.invoke(app, ["datasets", "list"])
    assert listed.exit_code == 0 and "hover-expert-v0" in listed.stdout
    assert "hover-expert-v1" not in listed.stdout
    assert (
        f"skipped {broken}" in listed.stderr
        and "datasets delete droneoffline/hover/expert-v1" in listed.stderr
    )
    # listing a datasets folder that is not there leaves none behind
    nowhere = tmp_path / "no-datasets-here"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(nowhere))
    empty = runner.invoke(app, ["datasets", "list"])
    assert empty.exit_code == 0 and "no datasets under" in empty.stdout
    assert not nowhere.exists()


def test_a_listing_says_why_each_folder_is_left_out(
    datasets_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    make_dataset("hover-expert-v0")
    odd = datasets_dir / "local" / "nosuch" / "expert-v0"
    shutil.copytree(datasets_dir / "droneoffline" / "hover" / "expert-v0", odd)
    listed = runner.invoke(app, ["datasets", "list"])
    assert listed.exit_code == 0 and f"skipped {odd}: its path is no droneoffline dataset id" in listed.stderr
    # an empty MINARI_DATASETS_PATH is not the current folder
    monkeypatch.setenv("MINARI_DATASETS_PATH", "")
    _one_line(runner.invoke(app, ["datasets", "list"]), "MINARI_DATASETS_PATH is set but empty")


def test_run_files_that_do_not_read_as_a_run_are_one_line(hover_expert: str, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    run = _trained(hover_expert, runs / "bc")
    good = {name: (run / name).read_text() for name in ("config.json", "state.json", "metrics.csv")}
    reading = [["results", str(runs)], ["plot", str(runs), "--out", str(tmp_path / "fig")]]
    reading.append(["report", str(runs), "--out", str(tmp_path / "page.md")])
    for config in ("[]", "null", "{}", '{"task": "hover"}'):
        (run / "config.json").write_text(config)
        for args in reading:
            _one_line(runner.invoke(app, args), f"{run} does not read as a run")
    (run / "config.json").write_text(good["config.json"])
    for state in ("[]", "{}", '{"step": "x"}', '{"step": null}'):
        (run / "state.json").write_text(state)
        _one_line(runner.invoke(app, ["results", str(runs)]), f"{run} does not read as a run")
        _one_line(runner.invoke(app, ["evaluate", str(run), "--episodes", "1"]), "holds no update count")
    (run / "state.json").write_text(good["state.json"])
    header = good["metrics.csv"].splitlines()[0]
    for metrics in ("step,normalized_score\nabc,def\n", "step,normalized_score\n2,1.0\n"):
        (run / "metrics.csv").write_text(metrics)
        _one_line(runner.invoke(app, ["results", str(runs)]), f"{run} does not read as a run")
    (run / "metrics.csv").write_text(f"{header}\n" + ",".join("abc" for _ in header.split(",")) + "\n")
    _one_line(runner.invoke(app, ["train", "--resume", str(run)]), "does not read as a run's metrics")
    assert (run / "metrics.csv").read_text().startswith(header)  # left as it was
    (run / "metrics.csv").write_text(good["metrics.csv"])
    evaluations = json.loads((run / "evaluations.json").read_text())
    evaluations[0]["normalized_score"] = "abc"
    (run / "evaluations.json").write_text(json.dumps(evaluations))
    _one_line(
        runner.invoke(app, ["results", str(runs), "--evaluation", "1"]), "has no numeric normalized_score"
    )
    (run / "checkpoint" / "state.pkl").write_bytes(b"garbage")
    (run / "state.json").write_text('{"step": 1}')
    _one_line(runner.invoke(app, ["train", "--resume", str(run)]), "does not load as a checkpoint's state")


def test_dataset_metadata_of_the_wrong_shape_is_one_line(hover_expert: str, datasets_dir: Path) -> None:
    meta_path = datasets_dir / "droneoffline" / "hover" / "expert-v0" / "data" / "metadata.json"
    good = json.loads(meta_path.read_text())
    shapes = {
        '"x"': "is not an object",
        "[]": "is not an object",
        json.dumps({**good, "ref_max_score": "abc"}): "ref_max_score is not what a dataset records",
        json.dumps({**good, "droneoffline": None}): "droneoffline is not what a dataset records",
        json.dumps({k: v for k, v in good.items() if k != "ref_max_score"}): "records no reference scores",
    }
    for text, message in shapes.items():
        meta_path.write_text(text)
        for command in ("show", "card"):
            _one_line(runner.invoke(app, ["datasets", command, hover_expert]), message)
