"""The offline-transfer study: pre-train on hover, fine-tune on HoverDownfall from that model."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import d3rlpy
import numpy as np
from conftest import collect_shifted, make_dataset
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.transfer import _zero_shot_scores, plot_transfer

runner = CliRunner()


def _page_with(tmp_path: Path, folder: Path) -> tuple[Path, Path, str]:
    """A results page of one short BC run with ``folder``'s transfer section: the runs folder,
    the page and its text."""
    runs = tmp_path / "runs"
    args = ["train", "--algo", "bc", "--dataset", "hover-expert-v0", "--steps", "2", "--eval-every", "2"]
    assert runner.invoke(app, [*args, "--eval-episodes", "1", "--out", str(runs / "bc")]).exit_code == 0
    page = tmp_path / "page" / "report.md"
    made = runner.invoke(app, ["report", str(runs), "--out", str(page), "--transfer", str(folder)])
    assert made.exit_code == 0, made.output
    return runs, page, page.read_text()


def test_transfer_fine_tunes_from_the_pretrained_model_and_plots_the_policy_loss(tmp_path: Path) -> None:
    make_dataset("hover-expert-v0", episodes=2)
    make_dataset("hover_downfall-expert-v0", episodes=2)
    out = tmp_path / "transfer"
    args = [
        "transfer",
        "--out",
        str(out),
        "--pretrain-steps",
        "6",
        "--steps",
        "6",
        "--eval-every",
        "3",
        "--seeds",
        "0-1",
        "--final-episodes",
        "1",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (out / "transfer_policy_loss.png").stat().st_size > 5000
    # progress shows as it goes, each evaluation of each run, and the same lines go to the log
    for line in (
        "pretrain/cql/seed-0 on hover-expert-v0: starts",
        "pretrain/cql/seed-0: update 3 of 6",
        "finetune/adv-cql/seed-1: update 6 of 6, normalised score",
        "finetune/adv-cql/seed-1: finished, 1 episodes of the final model",
    ):
        assert line in result.output
    logged = (out / "transfer.log").read_text()
    assert logged.count("update 3 of 6") == 12 and "transfer: cql,adv-cql x seeds 0-1" in logged
    # beside each fine-tuning, the same algorithm on the target data from scratch, as many updates
    scratch = json.loads((out / "scratch" / "cql" / "seed-1" / "config.json").read_text())
    assert scratch["dataset"] == "hover_downfall-expert-v0" and not scratch.get("init_from")
    assert scratch["steps"] == 6 and "scratch/cql/seed-1 on hover_downfall-expert-v0: starts" in logged
    fine = out / "finetune" / "adv-cql" / "seed-1"
    cfg = json.loads((fine / "config.json").read_text())
    assert cfg["dataset"] == "hover_downfall-expert-v0" and cfg["init_from"].endswith(
        "pretrain/adv-cql/seed-1"
    )
    rows = (fine / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and "actor_loss" in rows[0]

    # fine-tuning starts from the pre-trained weights, not from scratch: after 0 updates they would
    # be equal; after 6 they differ, but far less than two independent initialisations do
    pre = d3rlpy.load_learnable(str(out / "pretrain" / "cql" / "seed-0" / "model.d3"))
    tuned = d3rlpy.load_learnable(str(out / "finetune" / "cql" / "seed-0" / "model.d3"))
    other = d3rlpy.load_learnable(str(out / "pretrain" / "cql" / "seed-1" / "model.d3"))
    obs = np.zeros((4, 24), np.float32)
    near = np.abs(pre.predict(obs) - tuned.predict(obs)).mean()
    far = np.abs(pre.predict(obs) - other.predict(obs)).mean()
    assert near < far

    again = runner.invoke(app, args)  # finished runs are reused
    assert again.exit_code == 0 and (fine / "metrics.csv").read_text().splitlines() == rows
    assert again.output.count("finished earlier") == 12 and " of 6" not in again.output
    # every run ends with its final model evaluated, so keep takes all twelve; the report draws
    # the figure from their small files (no model)
    for run in sorted(out.glob("*/*/seed-*")):
        (evaluation,) = json.loads((run / "evaluations.json").read_text())
        assert evaluation["episodes"] == 1 and evaluation["step"] == 6
    kept = tmp_path / "kept"
    keeping = runner.invoke(app, ["keep", str(out), "--into", str(kept)])
    assert keeping.exit_code == 0 and "kept 12 finished runs" in keeping.stdout
    assert not list(kept.rglob("model.d3"))
    runs, page, text = _page_with(tmp_path, kept)
    assert "![transfer_policy_loss](figures/transfer_policy_loss.png)" in text
    # beside the figure, the final scores from the kept runs' saved evaluations, and the seeds the
    # study (cql and adv-cql, seeds 0-2) still needs with the command that runs them
    scores = [
        json.loads((kept / "finetune" / "adv-cql" / f"seed-{s}" / "evaluations.json").read_text())[0]
        for s in (0, 1)
    ]
    values = np.array([e["normalized_score"] for e in scores])
    (row,) = [line for line in text.splitlines() if line.startswith("| adv-cql | 0, 1 |")]
    assert row.split(" | ")[4] == f"{values.mean():.1f} +- {values.std():.1f}"
    base = [
        json.loads((kept / "scratch" / "adv-cql" / f"seed-{s}" / "evaluations.json").read_text())[0]
        for s in (0, 1)
    ]
    ends = np.array([e["normalized_score"] for e in base])
    assert row.rstrip(" |").split(" | ")[-1] == f"{ends.mean():.1f} +- {ends.std():.1f}"
    assert "Still to run: cql seeds 2, adv-cql seeds 2" in text
    # paired by seed: fine-tuned minus from scratch, and adv-cql minus cql fine-tuned
    diffs = values - ends
    lines = text.splitlines()
    (paired,) = [line for line in lines if line.startswith("| adv-cql: fine-tuned - from scratch |")]
    assert paired.split(" | ")[2:4] == [f"{diffs.mean():+.1f}", ", ".join(f"{d:+.1f}" for d in diffs)]
    cql = np.array(
        [
            json.loads((kept / "finetune" / "cql" / f"seed-{s}" / "evaluations.json").read_text())[0][
                "normalized_score"
            ]
            for s in (0, 1)
        ]
    )
    (versus,) = [line for line in text.splitlines() if line.startswith("| fine-tuned: adv-cql - cql |")]
    assert versus.split(" | ")[2] == f"{(values - cql).mean():+.1f}"
    assert "from scratch for as many updates as the fine-tuning" in text
    # the commands train into runs/<the kept folder's name>, and keep into it
    # with the options that make its runs again (a command without them would be refused)
    assert (
        "droneoffline transfer --pretrain-steps 6 --steps 6 --eval-every 3 --algos cql,adv-cql --seeds 2 "
        "--out runs/kept" in text
    )
    assert (page.parent / "figures" / "transfer_policy_loss.png").stat().st_size > 5000
    missing = runner.invoke(
        app, ["report", str(runs), "--out", str(page), "--transfer", str(tmp_path / "no")]
    )
    assert missing.exit_code == 2 and "no transfer folder" in missing.stderr


def test_the_from_scratch_arm_runs_alone_and_a_folder_without_it_says_what_to_run(tmp_path: Path) -> None:
    make_dataset("hover-expert-v0", episodes=2)
    make_dataset("hover_downfall-expert-v0", episodes=2)
    out = tmp_path / "transfer"
    common = ["--out", str(out), "--pretrain-steps", "4", "--steps", "4", "--eval-every", "2"]
    common += ["--final-episodes", "1", "--algos", "cql", "--seeds", "0"]
    bad = runner.invoke(app, ["transfer", *common, "--arms", "both"])
    assert bad.exit_code == 2 and "unknown --arms 'both'; valid: all, transfer, scratch" in bad.stderr
    assert not out.exists()
    only = runner.invoke(app, ["transfer", *common, "--arms", "transfer"])
    assert only.exit_code == 0, only.output
    assert not (out / "scratch").exists() and (out / "finetune" / "cql" / "seed-0" / "model.d3").is_file()
    runs, page, text = _page_with(tmp_path, out)
    assert "From scratch still to run: cql seeds 0:" in text
    assert (
        "droneoffline transfer --arms scratch --pretrain-steps 4 --steps 4 --eval-every 2 --algos cql "
        "--seeds 0 --out runs/transfer" in text
    )
    alone = runner.invoke(app, ["transfer", *common, "--arms", "scratch"])
    assert alone.exit_code == 0, alone.output
    assert "scratch/cql/seed-0 on hover_downfall-expert-v0: starts" in alone.output
    assert "pretrain/cql/seed-0" not in alone.output  # the transfer runs are not even looked at
    made = runner.invoke(app, ["report", str(runs), "--out", str(page), "--transfer", str(out)])
    assert made.exit_code == 0 and "From scratch still to run" not in page.read_text()


def test_transfer_to_data_of_a_scenario_flies_the_pretrained_model_there_zero_shot(tmp_path: Path) -> None:

    make_dataset("hover-expert-v0", episodes=2)
    target = collect_shifted("hover-offset-payload-expert-v0", episodes=2)
    out = tmp_path / "transfer-offset-payload"
    args = ["transfer", "--target", target, "--algos", "cql", "--seeds", "0", "--out", str(out)]
    args += ["--pretrain-steps", "4", "--steps", "4", "--eval-every", "2", "--final-episodes", "2"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "pretrain/cql/seed-0: zero-shot in offset-payload, normalised score" in result.output
    saved = json.loads((out / "pretrain" / "cql" / "seed-0" / "evaluations.json").read_text())
    zero = [e for e in saved if e.get("scenario") == "offset-payload"]
    own = [e for e in saved if "scenario" not in e]
    assert len(zero) == 1 and len(own) == 1 and zero[0]["mean_return"] != own[0]["mean_return"]
    fine = json.loads((out / "finetune" / "cql" / "seed-0" / "config.json").read_text())
    assert fine["scenario"] == "offset-payload"  # its evaluations fly in the target's scenario
    again = runner.invoke(app, args)  # the zero-shot evaluation is not made twice
    assert again.exit_code == 0 and "zero-shot" not in again.output
    assert len(json.loads((out / "pretrain" / "cql" / "seed-0" / "evaluations.json").read_text())) == 2

    runs = tmp_path / "runs"
    (runs / "x").mkdir(parents=True)
    for stage in ("pretrain", "finetune"):
        src = out / stage / "cql" / "seed-0"
        dst = runs / "x" / stage
        dst.mkdir()
        for f in src.iterdir():
            if f.is_file():
                (dst / f.name).write_bytes(f.read_bytes())
    page = tmp_path / "page" / "results.md"
    report = runner.invoke(app, ["report", str(runs), "--out", str(page), "--transfer", str(out)])
    assert report.exit_code == 0, report.output
    text = page.read_text()
    assert f"## Transfer to {target}" in text and "| pre-trained, zero-shot |" in text
    figure = f"transfer_policy_loss_{target.replace('/', '-')}"
    assert f"![{figure}](figures/{figure}.png)" in text
    command = (
        f"droneoffline transfer --target {target} --pretrain-steps 4 --steps 4 --eval-every 2 "
        "--algos cql,adv-cql --seeds 0,1,2"
    )
    assert f"{command} --out runs/transfer-offset-payload" in text

    # the figure starts the fine-tuning's score at the zero-shot score: drawn from the saved
    # evaluation, and gone from the figure without it
    fine_run = out / "finetune" / "cql" / "seed-0"
    assert _zero_shot_scores([fine_run]) == [zero[0]["normalized_score"]]
    with_it = plot_transfer([fine_run], tmp_path / "with.png").read_bytes()
    (out / "pretrain" / "cql" / "seed-0" / "evaluations.json").write_text(json.dumps(own))
    assert _zero_shot_scores([fine_run]) == []
    assert plot_transfer([fine_run], tmp_path / "without.png").read_bytes() != with_it


def test_a_folder_of_another_targets_study_is_refused_before_anything_runs(tmp_path: Path) -> None:
    make_dataset("hover-expert-v0", episodes=2)
    make_dataset("hover_downfall-expert-v0", episodes=2)
    target = collect_shifted("hover-offset-payload-expert-v0", episodes=2)
    out = tmp_path / "transfer"
    args = ["transfer", "--algos", "cql", "--seeds", "0", "--out", str(out), "--pretrain-steps", "2"]
    args += ["--steps", "2", "--eval-every", "2", "--final-episodes", "1"]
    assert runner.invoke(app, args).exit_code == 0  # the HoverDownfall study
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    again = runner.invoke(app, [*args, "--target", target])
    assert again.exit_code == 2
    assert "finetune/cql/seed-0 holds a run of cql on hover_downfall-expert-v0" in again.stderr
    assert "give another --out for this study (nothing was run)" in again.stderr
    assert sorted(p.relative_to(out) for p in out.rglob("*") if "transfer.log" not in p.name) == [
        p for p in before if "transfer.log" not in p.name
    ]
    # the same study again reuses its runs
    assert runner.invoke(app, args).exit_code == 0


def test_a_longer_scratch_arm_and_its_schedule_are_kept_and_another_schedule_is_refused(
    tmp_path: Path,
) -> None:
    make_dataset("hover-expert-v0", episodes=2)
    make_dataset("hover_downfall-expert-v0", episodes=2)
    out = tmp_path / "transfer"
    args = ["transfer", "--algos", "cql", "--seeds", "0", "--out", str(out), "--pretrain-steps", "4"]
    args += ["--steps", "2", "--eval-every", "2", "--final-episodes", "1", "--eval-episodes", "2"]
    result = runner.invoke(app, [*args, "--scratch-steps", "6"])
    assert result.exit_code == 0, result.output
    assert "then hover_downfall-expert-v0 (2; scratch 6) into" in result.output
    scratch = json.loads((out / "scratch" / "cql" / "seed-0" / "config.json").read_text())
    fine = json.loads((out / "finetune" / "cql" / "seed-0" / "config.json").read_text())
    assert (scratch["steps"], fine["steps"]) == (6, 2)
    assert scratch["eval_episodes"] == fine["eval_episodes"] == 2
    assert len((out / "scratch" / "cql" / "seed-0" / "metrics.csv").read_text().splitlines()) == 4
    # asked again with another schedule, a finished run would be reused as if it had it: refused
    before = (out / "scratch" / "cql" / "seed-0" / "metrics.csv").read_text()
    for other, said in (
        (["--scratch-steps", "8"], "scratch/cql/seed-0 holds a run of 6 updates evaluated every 2 on 2"),
        (["--scratch-steps", "6", "--eval-episodes", "3"], "pretrain/cql/seed-0 holds a run of 4 updates"),
    ):
        again = runner.invoke(app, [*args, *other])
        assert again.exit_code == 2, again.output
        assert said in again.stderr
        assert "give the same settings, or another --out (nothing was run)" in again.stderr
    assert (out / "scratch" / "cql" / "seed-0" / "metrics.csv").read_text() == before
    assert runner.invoke(app, [*args, "--scratch-steps", "6"]).exit_code == 0  # the same study goes on
    seed_1 = [*args[:4], "1", *args[5:], "--arms", "transfer"]
    assert runner.invoke(app, seed_1).exit_code == 0  # a seed whose scratch arm is still to run
    runs, page, text = _page_with(tmp_path, out)
    assert "from scratch for 6 updates, as many as the pre-trained arm's pre-training and fine-tuning" in text
    # the longer arm is also read at the fine-tuning's length: as many updates on the new data
    header = next(line for line in text.splitlines() if line.startswith("| algorithm | seeds |"))
    columns = [c.strip() for c in header.strip("|").split("|")]
    assert columns[-2:] == ["from scratch, at 2 updates", "from scratch, at the end"]
    with (out / "scratch" / "cql" / "seed-0" / "metrics.csv").open() as f:
        at_2 = next(float(r["normalized_score"]) for r in csv.DictReader(f) if r["step"] == "2")
    (row,) = [line for line in text.splitlines() if line.startswith("| cql | 0, 1 |")]
    assert [c.strip() for c in row.strip("|").split("|")][-2] == f"{at_2:.1f} +- 0.0"
    # the seed still to run from scratch gets the same longer arm
    assert "From scratch still to run: cql seeds 1:" in text
    command = next(line for line in text.splitlines() if line.startswith("droneoffline transfer --arms"))
    assert command == (
        "droneoffline transfer --arms scratch --pretrain-steps 4 --steps 2 --eval-every 2 --eval-episodes 2 "
        "--scratch-steps 6 --algos cql --seeds 1 --out runs/transfer"
    )
    # run as the page gives it (into the study's folder), it is not refused and fills the seed
    given = [*command.split()[1:-1], str(out), "--final-episodes", "1"]
    ran = runner.invoke(app, given)
    assert ran.exit_code == 0, ran.output
    assert "scratch/cql/seed-1 on hover_downfall-expert-v0: starts" in ran.output
    again = runner.invoke(app, ["report", str(runs), "--out", str(page), "--transfer", str(out)])
    assert again.exit_code == 0 and "From scratch still to run" not in page.read_text()


def test_a_second_target_reuses_the_pre_training_copied_into_its_folder(tmp_path: Path) -> None:
    """The scenarios page's recipe for a second shift: the first study's pre-trained runs,
    copied into the second study's folder, are reused as they are (no update trained again)
    and flown zero-shot in the second target's scenario."""
    make_dataset("hover-expert-v0", episodes=2)
    make_dataset("hover_downfall-expert-v0", episodes=2)
    shifted = collect_shifted("hover-offset-payload-expert-v0", episodes=2)
    first, second = tmp_path / "first", tmp_path / "second"
    common = ["--algos", "cql", "--seeds", "0", "--pretrain-steps", "4", "--steps", "2"]
    common += ["--eval-every", "2", "--final-episodes", "1", "--arms", "transfer"]
    assert runner.invoke(app, ["transfer", *common, "--out", str(first)]).exit_code == 0
    pre = first / "pretrain" / "cql" / "seed-0"
    before = (pre / "metrics.csv").read_text()
    second.mkdir()
    shutil.copytree(first / "pretrain", second / "pretrain")
    again = runner.invoke(app, ["transfer", *common, "--target", shifted, "--out", str(second)])
    assert again.exit_code == 0, again.output
    assert "pretrain/cql/seed-0: finished earlier" in again.output
    assert "pretrain/cql/seed-0: zero-shot in offset-payload, normalised score" in again.output
    assert (second / "pretrain" / "cql" / "seed-0" / "metrics.csv").read_text() == before
    fine = json.loads((second / "finetune" / "cql" / "seed-0" / "config.json").read_text())
    assert Path(fine["init_from"]).resolve() == (second / "pretrain" / "cql" / "seed-0").resolve()
