"""Performance targets of SPEC section 7, run with ``make test-slow`` (benchmarks, not timed tests)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from droneoffline.bench import bench_collect, bench_env
from droneoffline.cli import app
from droneoffline.data.suite import read_checksums


@pytest.mark.slow
def test_hover_env_reaches_twelve_thousand_control_steps_per_second() -> None:
    result = bench_env("hover", steps=20_000)
    assert result["control_steps_per_s"] >= 12_000, result


@pytest.mark.slow
def test_collection_into_minari_reaches_ten_thousand_transitions_per_second() -> None:
    result = bench_collect("hover", episodes=200, workers=2)
    assert result["transitions_per_s"] >= 10_000, result


@pytest.mark.slow
def test_the_whole_suite_rebuilds_to_the_committed_checksums(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`datasets build --all` on a fresh datasets root reproduces every recorded content hash."""
    recipes = tmp_path / "recipes"
    shutil.copytree(Path(__file__).resolve().parents[1] / "datasets", recipes)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "suite"))
    result = CliRunner().invoke(app, ["datasets", "build", "--all", "--recipes", str(recipes)])
    assert result.exit_code == 0, result.output
    recorded = read_checksums(recipes)
    assert len(recorded) == len(list(recipes.glob("*.toml")))  # every recipe has its checksum
    assert result.stdout.count("matches checksums") == len(recorded), result.stdout
