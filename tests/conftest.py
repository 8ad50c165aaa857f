"""Every test gets its own empty Minari datasets folder; small real datasets for training tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from droneoffline.data import collect_episodes, parse_dataset_id, write_dataset
from droneoffline.experiments import plots


@pytest.fixture(autouse=True)
def datasets_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def make_dataset(
    alias: str, episodes: int = 4, teacher: str = "pid:std=0.1", noise: float | None = 0.1
) -> str:
    """Collect a few teacher episodes and write them as a dataset with fixed reference scores."""
    did = parse_dataset_id(alias)
    eps = collect_episodes(did.task, teacher, episodes, seed=0, noise=noise, workers=1)
    write_dataset(
        did, eps, teacher_spec=teacher, description="test data", ref_min_score=8.0, ref_max_score=194.0
    )
    return alias


def collect_shifted(dataset_id: str, scenario: str = "offset-payload", episodes: int = 2) -> str:
    """``droneoffline collect`` of hover PID episodes flown in ``scenario`` into a local
    dataset; its alias (``local/<dataset_id>``)."""
    from typer.testing import CliRunner  # noqa: PLC0415

    from droneoffline.cli import app  # noqa: PLC0415
    from droneoffline.data import resolve  # noqa: PLC0415

    args = ["collect", "--task", "hover", "--episodes", str(episodes), "--workers", "1"]
    made = CliRunner().invoke(app, [*args, "--scenario", scenario, "--dataset-id", dataset_id])
    assert made.exit_code == 0, made.output
    return resolve(f"local/{dataset_id}").alias


@pytest.fixture(autouse=True)
def fixture_data_are_not_the_suites(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tests' small datasets take suite ids (hover-expert-v0) without the suite's content:
    results read their runs as they read a user's own (no suite hash to hold them to). The test
    of that check sets hashes of its own; the tests of the committed runs put the suite's back."""
    monkeypatch.setattr(plots, "suite_checksums", dict)


@pytest.fixture(autouse=True)
def one_torch_thread() -> None:
    torch.set_num_threads(1)


@pytest.fixture
def hover_expert() -> str:
    return make_dataset("hover-expert-v0")
