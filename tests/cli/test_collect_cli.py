"""``droneoffline collect`` and ``droneoffline datasets``, as a user runs them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import minari
import numpy as np
import pytest
from typer.testing import CliRunner

from droneoffline import teachers
from droneoffline.cli import app

runner = CliRunner()


def test_collect_then_list_and_show() -> None:
    result = runner.invoke(app, ["collect", "--task", "zigzag", "--episodes", "4", "--workers", "2"])
    assert result.exit_code == 0, result.output
    # a user's collection is the user's: local/, never the suite's zigzag-expert-v0
    assert "local/zigzag/expert-v0" in result.stdout and "steps 1536" in result.stdout
    long_id = ["--dataset-id", "local/hover_downfall-offset-payload-expert-v0"]
    long_id += ["--scenario", "offset-payload"]
    made = runner.invoke(app, ["collect", "--task", "hover_downfall", "--episodes", "1", *long_id])
    assert made.exit_code == 0, made.output
    listing = runner.invoke(app, ["datasets", "list"])
    assert "local/zigzag-expert-v0" in listing.stdout
    # every row's alias starts where the header's does, after a space, however long the ids
    head, *rows = listing.stdout.splitlines()
    at = head.index("alias")
    assert rows and all(r[at - 1] == " " and r[at] != " " for r in rows)
    shown = runner.invoke(app, ["datasets", "show", "local/zigzag-expert-v0", "--json"])
    summary = json.loads(shown.stdout)
    assert summary["episodes"] == 4 and summary["steps"] == 1536
    assert summary["normalized_score"] > 90  # the expert teacher, scored against itself
    again = runner.invoke(app, ["collect", "--task", "zigzag", "--episodes", "2", "--json"])
    assert again.exit_code == 0, again.output
    made = json.loads(again.stdout)
    assert made["id"] == "local/zigzag/expert-v1" and made["episodes"] == 2 and made["steps"] == 768
    suite_id = runner.invoke(app, ["datasets", "show", "zigzag-expert-v0"])
    assert suite_id.exit_code == 2
    assert "get it with `droneoffline datasets get zigzag-expert-v0`" in suite_id.stderr
    explicit = runner.invoke(app, ["collect", "--task", "zigzag", "--dataset-id", "local/zigzag-expert-v1"])
    assert explicit.exit_code == 2 and "next free version is 'local/zigzag-expert-v2'" in explicit.stderr


def test_random_kind_scores_near_zero() -> None:
    result = runner.invoke(app, ["collect", "--task", "hover", "--kind", "random", "--episodes", "10"])
    assert result.exit_code == 0, result.output
    summary = json.loads(runner.invoke(app, ["datasets", "show", "local/hover-random-v0", "--json"]).stdout)
    assert summary["teacher"] == "random" and abs(summary["normalized_score"]) < 10


def test_collect_with_truncated_noise_puts_no_action_on_a_bound() -> None:
    args = ["collect", "--task", "hover", "--kind", "medium", "--episodes", "2", "--workers", "1"]
    for mode, alias in (("clip", "hover-medium-v0"), ("truncate", "hover-medium-v1")):
        result = runner.invoke(app, [*args, "--noise-mode", mode, "--dataset-id", alias])
        assert result.exit_code == 0, result.output
    clipped, truncated = (
        np.concatenate(
            [e.actions for e in minari.load_dataset(f"local/hover/medium-v{v}").iterate_episodes()]
        )
        for v in (0, 1)
    )
    assert np.mean(np.abs(clipped) == 1.0) > 0.2 and np.abs(truncated).max() < 1.0
    meta = json.loads(runner.invoke(app, ["datasets", "show", "local/hover-medium-v1", "--json"]).stdout)
    assert "truncated to the action box" in meta["description"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["collect", "--task", "hovr"], "unknown task 'hovr'"),
        (["collect", "--task", "hover", "--teacher", "pid:std=x"], "std must be a number"),
        (["collect", "--task", "hover", "--dataset-id", "zigzag-expert-v0"], "is for task 'zigzag'"),
        (["datasets", "show", "hover-expert-v0"], "no dataset 'hover-expert-v0'"),
        (["datasets", "show", "nonsense"], "malformed dataset id"),
        (["collect", "--task", "hover", "--noise-mode", "fold"], "unknown noise mode 'fold'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_bench_collect_prints_the_spec_keys_and_leaves_nothing_behind(datasets_dir) -> None:
    result = runner.invoke(app, ["bench", "collect", "--episodes", "4", "--workers", "2"])
    assert result.exit_code == 0, result.output
    row = json.loads(result.stdout)
    assert row["bench"] == "collect" and row["workers"] == 2 and row["transitions"] == 960
    assert row["transitions_per_s"] > 0
    assert not datasets_dir.exists() or not any(datasets_dir.iterdir())


class _DiesInWorkers:
    """A teacher that kills the (forked) worker process it runs in, like an OOM kill would."""

    spec = "dies"

    def __init__(self) -> None:
        self.parent = os.getpid()

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if os.getpid() != self.parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return np.zeros((np.atleast_2d(obs).shape[0], 4)), np.zeros((np.atleast_2d(obs).shape[0], 4))

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        return self.distribution(obs)[0][0]


def test_a_killed_worker_leaves_no_dataset_and_no_temp_files(
    datasets_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    parent_teacher = _DiesInWorkers()
    monkeypatch.setattr(teachers, "_FACTORIES", dict(teachers._FACTORIES))  # unregistered afterwards
    teachers.register_teacher("dies", lambda spec, args: parent_teacher)
    result = runner.invoke(
        app,
        [
            "collect",
            "--task",
            "hover",
            "--teacher",
            "dies",
            "--episodes",
            "8",
            "--workers",
            "2",
            "--noise",
            "0",
        ],
    )
    assert result.exit_code == 2, result.output
    assert "a collection worker died; no dataset was written" in result.stderr
    assert not (datasets_dir / "droneoffline" / "hover").exists()
    assert not datasets_dir.exists() or not any(
        p.name.startswith(".droneoffline-tmp-") for p in datasets_dir.iterdir()
    )


# SIGTERM is how a background job (which ignores SIGINT) is stopped: the same clean end
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_during_collect_leaves_no_dataset_and_no_temp_files(
    datasets_dir: Path, stop: signal.Signals
) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from droneoffline.cli import main; main()",
            "collect",
            "--task",
            "hover",
            "--episodes",
            "1000",
            "--workers",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MINARI_DATASETS_PATH": str(datasets_dir)},
        # Ctrl-C as from a terminal: a background job of a non-interactive shell ignores SIGINT
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )
    # Ctrl-C once it is collecting (its first progress line, at 100 of the 1000 episodes, which
    # take a quarter of a minute here): on a loaded machine the imports alone can take seconds
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr or ()), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while not any("episodes" in line for line in lines):
        assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
        time.sleep(0.1)
    proc.send_signal(stop)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    err = "".join(lines)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted: no dataset was written"
    assert "Traceback" not in err
    assert not (datasets_dir / "local" / "hover" / "expert-v0").exists()
    assert not datasets_dir.exists() or not any(
        p.name.startswith(".droneoffline-tmp-") for p in datasets_dir.iterdir()
    )
