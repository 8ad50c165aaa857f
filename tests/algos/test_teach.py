"""The online SAC teacher: ``droneoffline teach`` and the ``sac:PATH`` spec."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.teachers import TeacherSpecError, make_teacher

runner = CliRunner()


def test_teach_saves_an_evaluated_checkpoint_that_sac_specs_load(tmp_path: Path) -> None:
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
    record = json.loads((out / "teacher.json").read_text())
    assert [e["step"] for e in record["evaluations"]] == [150, 300]
    assert {"mean_return", "success_rate", "normalized_score"} <= set(record["evaluations"][-1])

    teacher = make_teacher(f"sac:{out / 'teacher.d3'}")
    obs = np.zeros((7, 24), np.float32)
    obs[:, 6] = 1.0
    mean, std = teacher.distribution(obs)
    assert mean.shape == std.shape == (7, 4) and (np.abs(mean) <= 1).all() and (std > 0).all()
    np.testing.assert_array_equal(teacher.act(obs, deterministic=True), mean.astype(np.float32))

    collected = runner.invoke(
        app,
        [
            "collect",
            "--task",
            "hover",
            "--episodes",
            "2",
            "--workers",
            "1",
            "--teacher",
            f"sac:{out / 'teacher.d3'}",
            "--dataset-id",
            "hover-sac-v0",
        ],
    )
    assert collected.exit_code == 0, collected.output
    shown = json.loads(runner.invoke(app, ["datasets", "show", "hover-sac-v0", "--json"]).stdout)
    assert shown["teacher"] == f"sac:{out / 'teacher.d3'}"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("sac", "expected sac:PATH"),
        ("sac:/nowhere/teacher.d3", "does not load: no SAC checkpoint at /nowhere/teacher.d3"),
    ],
)
def test_sac_specs_that_do_not_load_are_clear_errors(spec: str, message: str) -> None:
    with pytest.raises(TeacherSpecError, match=message):
        make_teacher(spec)
