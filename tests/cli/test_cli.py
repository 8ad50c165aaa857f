"""The ``droneoffline`` command, as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from droneoffline.cli import app

runner = CliRunner()


def test_help_lists_every_command_group() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for group in ("envs", "teacher", "bench"):
        assert group in result.output


def test_envs_list_shows_ids_and_lengths() -> None:
    result = runner.invoke(app, ["envs", "list"])
    assert result.exit_code == 0
    assert "droneoffline/FlyThruGate-v0" in result.output and "288" in result.output


def test_teacher_check_json_has_the_spec_keys() -> None:
    result = runner.invoke(app, ["teacher", "check", "--task", "takeoff", "--episodes", "2", "--json"])
    assert result.exit_code == 0, result.output
    row = json.loads(result.stdout.strip().splitlines()[-1])
    assert {"task", "episodes", "success_rate", "mean_return"} <= set(row)
    assert row["task"] == "takeoff" and row["episodes"] == 2 and row["success_rate"] == 1.0


def test_teacher_check_table_for_a_random_teacher() -> None:
    result = runner.invoke(
        app, ["teacher", "check", "--task", "hover", "--episodes", "2", "--teacher", "random"]
    )
    assert result.exit_code == 0
    assert "hover" in result.stdout and "0%" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["teacher", "check", "--task", "hovr"], "unknown task 'hovr'"),
        (["teacher", "check", "--teacher", "pid:std=abc"], "std must be a number"),
        (["teacher", "check", "--teacher", "sack"], "unknown teacher 'sack'"),
        (["bench", "env", "--task", "nope"], "unknown task 'nope'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_installed_command_prints_no_traceback() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from droneoffline.cli import main; main()",
            "teacher",
            "check",
            "--task",
            "x",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: unknown task 'x'; valid: takeoff, hover, zigzag, flythrugate, hover_downfall"
    ]


def test_bench_env_prints_the_spec_keys() -> None:
    result = runner.invoke(app, ["bench", "env", "--task", "hover", "--steps", "500"])
    assert result.exit_code == 0
    row = json.loads(result.stdout)
    assert row["bench"] == "env" and row["task"] == "hover" and row["steps"] == 500
    assert row["control_steps_per_s"] > 0 and row["bare_pybullet_control_steps_per_s"] > 0


def test_bench_train_times_every_offline_baseline_and_sac() -> None:
    result = runner.invoke(app, ["bench", "train", "--preset", "cpu", "--scale", "0.05"])
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    timed = {(r["algo"], r.get("update"), r.get("advice")): r for r in rows if "algo" in r}
    assert {algo for algo, _, _ in timed} == {"bc", "cql", "adv-cql", "td3+bc", "iql", "sac"}
    # both CQL-family update paths, timed in the same rounds (ADV-CQL's compared at the advice
    # d3rlpy's path runs, its default timed on the fused path beside them)
    assert {
        ("cql", "fused", None),
        ("cql", "d3rlpy", None),
        ("adv-cql", "fused", "default"),
        ("adv-cql", "fused", "state, 0.1"),
        ("adv-cql", "d3rlpy", "state, 0.1"),
    } <= set(timed)
    assert all(r["updates_per_s"] > 0 and r["preset"] == "cpu" for r in timed.values())
    ratios = next(r for r in rows if "adv_cql_over_cql" in r)
    assert ratios["adv_cql_over_cql"] > 0 and ratios["cql_fused_over_d3rlpy"] > 0
    assert ratios["adv_cql_fused_over_d3rlpy"] > 0
    assert rows[-1]["bench"] == "sample" and rows[-1]["ratio"] > 0


def test_bench_profile_shows_the_fused_update_makes_fewer_larger_products() -> None:
    result = runner.invoke(app, ["bench", "profile", "--algo", "adv-cql", "--updates", "3", "--top", "4"])
    assert result.exit_code == 0, result.output
    rows = {r["update"]: r for r in map(json.loads, result.stdout.splitlines())}
    assert set(rows) == {"d3rlpy", "fused"}
    for row in rows.values():
        assert row["algo"] == "adv-cql" and row["updates"] == 3 and len(row["top"]) == 4
        shares = [op["share"] for op in row["top"]]
        assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1
    # the point of the fused path: both critics and every action group in fewer matrix products
    products = {
        path: sum(op["calls_per_update"] for op in row["top"] if op["op"] in ("aten::mm", "aten::addmm"))
        for path, row in rows.items()
    }
    assert 0 < products["fused"] < products["d3rlpy"]
    assert rows["fused"]["calls_per_update"] < rows["d3rlpy"]["calls_per_update"]


def test_bench_profile_refuses_an_algorithm_it_does_not_profile() -> None:
    result = runner.invoke(app, ["bench", "profile", "--algo", "bc"])
    assert result.exit_code == 2 and "bench profile profiles cql, adv-cql; not bc" in result.stderr


@pytest.mark.slow
def test_bench_train_times_the_compiled_critic_pass_beside_the_fused_one() -> None:
    result = runner.invoke(
        app, ["bench", "train", "--preset", "cpu", "--scale", "0.1", "--algos", "cql", "--compiled"]
    )
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    timed = {r.get("update") for r in rows if r.get("algo") == "cql"}
    assert timed == {"fused", "d3rlpy", "fused-compiled"}
    ratios = next(r for r in rows if "cql_compiled_over_fused" in r)
    assert ratios["cql_compiled_over_fused"] > 0


_WITHOUT_PYBULLET = """
import sys
from importlib.abc import MetaPathFinder


class NotInstalled(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("pybullet", "pybullet_data", "pybullet_utils", "minari", "ray"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, NotInstalled())
sys.argv = ["droneoffline", *sys.argv[1:]]
from droneoffline.cli import main

main()
"""


def test_bench_train_times_from_a_saved_buffer_where_pybullet_minari_and_ray_are_not_installed(
    tmp_path: Path,
) -> None:
    """What a GPU machine without PyBullet runs: the batches come from a file made here."""
    saved = tmp_path / "bench-buffer.npz"
    made = runner.invoke(app, ["bench", "train", "--save-buffer", str(saved)])
    assert made.exit_code == 0, made.output
    assert json.loads(made.stdout)["transitions"] == 4800 and saved.is_file()
    again = runner.invoke(app, ["bench", "train", "--save-buffer", str(saved)])
    assert again.exit_code == 2 and "exists" in again.stderr
    script = tmp_path / "without.py"
    script.write_text(_WITHOUT_PYBULLET)
    args = [
        "bench",
        "train",
        "--preset",
        "cpu",
        "--scale",
        "0.05",
        "--algos",
        "bc,adv-cql",
        "--buffer",
        str(saved),
    ]
    done = subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    assert "Gym has been unmaintained" not in done.stderr  # d3rlpy's old-gym banner stays quiet
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    timed = [r for r in rows if r.get("bench") == "train" and "algo" in r]
    # ADV-CQL at its default on the fused update, and at the advice d3rlpy's update runs on both
    assert [(r["algo"], r.get("update"), r.get("advice")) for r in timed] == [
        ("bc", None, None),
        ("adv-cql", "fused", "default"),
        ("adv-cql", "d3rlpy", "state, 0.1"),
        ("adv-cql", "fused", "state, 0.1"),
    ]
    assert all(r["device"] == "cpu:0" and r["updates_per_s"] > 0 for r in timed)
    assert not any("adv_cql_over_cql" in r for r in rows)  # no CQL was timed: no ratio to it


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algos", "bc,dqn"], "not dqn"),
        (["--device", "cuda:x"], "unknown device"),
        (["--device", "tpu"], "unknown device"),
        (["--device", "cpu:x"], "unknown device"),
        (["--device", "cuda:\u00b2"], "unknown device"),  # a digit to str.isdigit, not to int()
        (["--buffer", "nowhere.npz"], "bench buffer nowhere.npz is unreadable"),
        (["--save-buffer", "nowhere/b.npz"], "no folder nowhere for --save-buffer"),
    ],
)
def test_bench_train_bad_input_is_one_line(args: list[str], message: str) -> None:
    result = runner.invoke(app, ["bench", "train", "--preset", "cpu", *args])
    assert result.exit_code == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_bench_buffer_of_pickled_objects_is_refused_without_numpys_hint(tmp_path: Path) -> None:
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, observations=np.array([{"a": 1}], dtype=object))
    result = runner.invoke(app, ["bench", "train", "--preset", "cpu", "--buffer", str(pickled)])
    assert result.exit_code == 2 and "it holds pickled objects" in result.stderr
    assert "allow_pickle" not in result.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["show", "hover-medium-v1"],
        ["verify", "hover-medium-v1"],
        ["card", "hover-medium-v1"],
        ["gap", "hover-medium-v1", "--states", "2", "--draws", "1"],
        ["pack", "hover-medium-v1"],
        ["combine", "hover-medium-v1", "hover-expert-v0", "--dataset-id", "hover-both-v0"],
        ["aggregate", "hover-medium-v1", "--episodes", "1"],
        ["publish", "hover-medium-v1", "--remote", "hf://nobody"],
        ["delete", "hover-medium-v1", "--yes"],
    ],
)
def test_every_datasets_command_names_a_renamed_ids_new_id(args: list[str]) -> None:
    # nothing is built here, so each then stops at its own check; the note comes first
    result = runner.invoke(app, ["datasets", *args])
    assert "hover-medium-v1 is deprecated; the same episodes are hover-noisy-expert-v1" in result.stderr
    assert result.exit_code != 0


def test_the_evaluation_options_help_gives_each_presets_default() -> None:
    from droneoffline.algos.registry import PRESETS, run_preset  # noqa: PLC0415
    from droneoffline.cli._common import EvalEpisodes, EvalEvery  # noqa: PLC0415

    for option, field in ((EvalEvery, "eval_every"), (EvalEpisodes, "eval_episodes")):
        words = ", ".join(f"{p} {getattr(run_preset(p), field)}" for p in PRESETS)
        assert f"(default: the preset's, {words})." in option.__metadata__[0].help


def test_algos_show_prints_the_setting_header_only_over_settings() -> None:
    plain = runner.invoke(app, ["algos", "show", "td3+bc"])
    assert plain.exit_code == 0 and "  setting " not in plain.stdout
    assert plain.stdout.count("preset value") == 1
    advice = runner.invoke(app, ["algos", "show", "adv-cql"])
    assert advice.exit_code == 0 and "  setting " in advice.stdout
