"""``sweep --address`` against a real Ray cluster started with ``ray start --head`` on 127.0.0.1.

The cluster gets free ports and a temporary folder of its own, and is stopped by its own
process ids (``ray stop`` would also end any other Ray work on the machine).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import make_dataset

RAY = Path(sys.executable).parent / "ray"
DRONEOFFLINE = Path(sys.executable).parent / "droneoffline"


def _free_ports(n: int) -> list[int]:
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def _processes_with(text: str) -> list[tuple[int, str]]:
    """(pid, command line) of the processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline and int(entry.name) != os.getpid():
            found.append((int(entry.name), cmdline))
    return found


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


@dataclass
class Cluster:
    gcs: str
    client: str
    temp_dir: Path

    def pids(self) -> list[int]:
        return [pid for pid, _ in _processes_with(str(self.temp_dir))]

    def raylet(self) -> int:
        (pid,) = [
            pid
            for pid, cmd in _processes_with(str(self.temp_dir))
            if "/raylet " in cmd or "raylet/raylet" in cmd
        ]
        return pid


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    gcs, client, manager, objects = _free_ports(4)
    temp_dir = Path(tempfile.mkdtemp(prefix="dro-ray-", dir="/tmp"))  # short: Ray's socket paths
    started = subprocess.run(
        [
            *(str(RAY), "start", "--head", "--node-ip-address", "127.0.0.1"),
            *("--port", str(gcs), "--ray-client-server-port", str(client)),
            *("--node-manager-port", str(manager), "--object-manager-port", str(objects)),
            *("--num-cpus", "1", "--object-store-memory", str(100 * 2**20)),
            *("--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", str(temp_dir)),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
        env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
    )
    assert started.returncode == 0, started.stdout + started.stderr
    cluster = Cluster(f"127.0.0.1:{gcs}", f"ray://127.0.0.1:{client}", temp_dir)
    try:
        yield cluster
    finally:
        for attempt in range(3):  # its own processes only, by pid
            pids = cluster.pids()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM if attempt == 0 else signal.SIGKILL)
            if not pids:
                break
            time.sleep(2)
        assert cluster.pids() == []
        shutil.rmtree(temp_dir, ignore_errors=True)


def _sweep(address: str, out: Path, seeds: str, steps: int, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            *(str(DRONEOFFLINE), "sweep", "--algos", "bc", "--datasets", "hover-expert-v0"),
            *("--seeds", seeds, "--steps", str(steps), "--eval-every", "100", "--eval-episodes", "1"),
            *("--final-episodes", "2", "--out", str(out), "--address", address),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


@pytest.mark.slow  # 75-85 s, and Ray's client server start is not yet reliable inside a full run
def test_a_sweep_runs_on_an_existing_cluster_by_both_addresses_and_a_killed_worker_resumes(
    cluster: Cluster, tmp_path: Path, datasets_dir: Path
) -> None:
    make_dataset("hover-expert-v0", episodes=2)
    env = {**os.environ, "MINARI_DATASETS_PATH": str(datasets_dir), "RAY_USAGE_STATS_ENABLED": "0"}
    out = tmp_path / "sweep"
    for address, seed in ((cluster.gcs, "0"), (cluster.client, "1")):
        proc = _sweep(address, out, seed, 200, env)
        stdout, stderr = proc.communicate(timeout=300)
        if proc.returncode != 0 and "Initialization failure from server" in stderr:
            # Ray's client proxy starts a server process per client; that start failed twice in
            # full test runs on a loaded machine (the process exited at once), never when this
            # test ran alone. The sweep said so in one line and started nothing; the same
            # command again is what a user does.
            proc = _sweep(address, out, seed, 200, env)
            stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stdout + stderr
        run = out / "hover-expert-v0" / "bc" / f"seed-{seed}"
        assert f"hover-expert-v0/bc/seed-{seed}: finished, normalised score" in stdout
        assert json.loads((run / "state.json").read_text())["step"] == 200
        assert (run / "evaluations.json").is_file()

    # a worker killed in the middle of a run: Ray runs the task again and it resumes
    proc = _sweep(cluster.gcs, out, "2", 3000, env)
    run = out / "hover-expert-v0" / "bc" / "seed-2"
    deadline = time.time() + 240
    while time.time() < deadline:
        state = run / "state.json"
        if state.exists() and json.loads(state.read_text())["step"] >= 300:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.5)
    workers = [
        pid
        for pid in _children(cluster.raylet())
        if "ray::_train_one" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    ]
    assert len(workers) == 1, workers
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stdout + stderr
    assert "hover-expert-v0/bc/seed-2: finished, normalised score" in stdout
    assert "(resumed from update" in stdout
    assert json.loads((run / "state.json").read_text())["step"] == 3000
    steps = [int(line.split(",")[0]) for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == list(range(100, 3001, 100))  # every evaluation once: none lost, none twice
