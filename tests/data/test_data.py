"""Dataset ids, collection, Minari storage and the conversion to d3rlpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from droneoffline.data import (
    DatasetExistsError,
    DatasetFileError,
    DatasetIdError,
    Episode,
    collect_episodes,
    list_local,
    load,
    parse_dataset_id,
    resolve,
    storage,
    to_arrays,
    to_replay_buffer,
    write_dataset,
)
from droneoffline.errors import DroneOfflineError


def test_ids_and_aliases_parse_to_the_same_dataset() -> None:
    full = parse_dataset_id("droneoffline/hover/medium-expert-v2")
    alias = parse_dataset_id("hover_downfall-expert-v0")
    assert full == parse_dataset_id("hover-medium-expert-v2")
    assert (full.task, full.kind, full.version) == ("hover", "medium-expert", 2)
    assert full.alias == "hover-medium-expert-v2" and alias.full == "droneoffline/hover_downfall/expert-v0"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("hover-expert", "malformed dataset id"),
        ("droneoffline/hover/expert", "malformed dataset id"),
        ("hovr-expert-v0", "unknown task 'hovr'"),
    ],
)
def test_bad_ids_are_rejected(text: str, message: str) -> None:
    with pytest.raises(DatasetIdError, match=message):
        parse_dataset_id(text)


def _hand_built(lengths: list[int], terminated: list[bool]) -> list[Episode]:
    """Episodes whose every value is known: observation of episode e, step t is (e + t / 1000)/10."""
    episodes = []
    for e, (n, term) in enumerate(zip(lengths, terminated, strict=True)):
        t = np.arange(n + 1)
        obs = np.repeat(((e + t / 1000) / 10)[:, None], 24, axis=1).astype(np.float32)
        acts = np.repeat((t[:n] / 1000)[:, None], 4, axis=1).astype(np.float32)
        episodes.append(
            Episode(
                seed=e,
                observations=obs,
                actions=acts,
                rewards=(e + t[:n] / 1000).astype(np.float64),
                terminations=np.array([False] * (n - 1) + [term]),
                truncations=np.array([False] * (n - 1) + [not term]),
                infos={
                    "distance": np.zeros(n + 1),
                    "success": np.zeros(n + 1, bool),
                    "crashed": np.zeros(n + 1, bool),
                    "target": np.zeros((n + 1, 3)),
                },
            )
        )
    return episodes


def _write(alias: str, episodes: list[Episode]) -> None:
    write_dataset(
        parse_dataset_id(alias),
        episodes,
        teacher_spec="pid:std=0.1",
        description="test",
        ref_min_score=0.0,
        ref_max_score=100.0,
    )


def test_replay_buffer_aligns_observations_with_actions_and_keeps_terminal_and_timeout_apart() -> None:
    _write("hover-hand-v0", _hand_built([5, 3, 4], [False, True, False]))
    dataset = load("hover-hand-v0")
    arrays = to_arrays(dataset)
    assert arrays["observations"].shape == (12, 24)
    # observation t of episode e is (e + t/1000)/10 and action t is t/1000: they must line up
    expected_obs = np.concatenate([(e + np.arange(n) / 1000) / 10 for e, n in enumerate([5, 3, 4])])
    np.testing.assert_allclose(arrays["observations"][:, 0], expected_obs, rtol=1e-6)
    np.testing.assert_allclose(
        arrays["actions"][:, 0], np.concatenate([np.arange(n) / 1000 for n in [5, 3, 4]]), rtol=1e-6
    )
    np.testing.assert_array_equal(arrays["terminals"], [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(arrays["timeouts"], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1])

    buffer = to_replay_buffer(dataset)
    assert [ep.size() for ep in buffer.episodes] == [5, 3, 4]
    assert [bool(ep.terminated) for ep in buffer.episodes] == [False, True, False]
    second = buffer.episodes[1]
    np.testing.assert_allclose(second.observations[:, 0], (1 + np.arange(3) / 1000) / 10, rtol=1e-6)
    np.testing.assert_allclose(second.rewards[:, 0], 1 + np.arange(3) / 1000, rtol=1e-6)
    assert to_replay_buffer(dataset, observation_slice=slice(0, 20)).episodes[0].observations.shape == (5, 20)


def test_collection_does_not_depend_on_the_number_of_workers() -> None:
    one = collect_episodes("hover", "pid:std=0.3", 4, seed=10, workers=1)
    two = collect_episodes("hover", "pid:std=0.3", 4, seed=10, workers=2)
    assert [e.seed for e in two] == [10, 11, 12, 13]
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
    ep = one[0]
    assert len(ep.observations) == len(ep.actions) + 1 == len(ep.infos["success"])
    assert ep.truncations[-1] != ep.terminations[-1]


def test_hover_downfall_collects_the_same_episodes_on_one_worker_as_on_three() -> None:
    # HoverDownfall-v0's physics depends on the episodes flown before in the same env (its
    # ducks), so the batches must not follow the worker count: with 16 episodes they used to be
    # of 4 on one worker and of 2 on two, and the third episode of a batch came out different
    one = collect_episodes("hover_downfall", "pid:std=0.1", 16, seed=200_000, noise=0.1, workers=1)
    three = collect_episodes("hover_downfall", "pid:std=0.1", 16, seed=200_000, noise=0.1, workers=3)
    for a, b in zip(one, three, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)


def test_existing_ids_are_never_overwritten() -> None:
    _write("hover-hand-v0", _hand_built([3], [True]))
    with pytest.raises(DatasetExistsError, match="next free version is 'hover-hand-v1'"):
        _write("hover-hand-v0", _hand_built([4], [True]))
    assert load("hover-hand-v0").total_steps == 3


def test_episodes_that_do_not_fit_the_env_are_refused() -> None:
    bad = _hand_built([3], [True])
    bad[0].actions = bad[0].actions[:, :3]
    with pytest.raises(DroneOfflineError, match=r"does not match droneoffline/Hover-v0.*actions \(3,\)"):
        _write("hover-hand-v0", bad)
    assert list_local() == []


def test_an_interrupted_write_leaves_no_dataset_and_no_temp_files(
    datasets_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = storage._buffers

    def interrupted(episodes: list[Episode]) -> Iterator[object]:
        buffers = real(episodes)
        yield buffers[0]  # Minari writes the first episode to disk ...
        raise KeyboardInterrupt  # ... and Ctrl-C arrives

    monkeypatch.setattr(storage, "_buffers", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _write("hover-hand-v0", _hand_built([3, 3], [True, True]))
    assert list_local() == []
    assert not (datasets_dir / "droneoffline/hover/hand-v0").exists()
    assert not any(p.name.startswith(".droneoffline-tmp-") for p in datasets_dir.iterdir())


def test_unknown_ids_name_the_closest_local_ones() -> None:
    _write("hover-hand-v0", _hand_built([3], [True]))
    with pytest.raises(DatasetIdError, match="closest: hover-hand-v0"):
        resolve("hover-hnad-v0")


def test_a_truncated_hdf5_file_is_a_clear_error(datasets_dir: Path) -> None:
    _write("hover-hand-v0", _hand_built([30], [True]))
    h5 = datasets_dir / "droneoffline/hover/hand-v0/data/main_data.hdf5"
    h5.write_bytes(h5.read_bytes()[:200])
    with pytest.raises(DatasetFileError, match=r"hand-v0.*unreadable"):
        load("hover-hand-v0")


def _fresh_python(code: str, datasets_dir: Path) -> list[str]:
    env = {**os.environ, "MINARI_DATASETS_PATH": str(datasets_dir)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return out.stdout.split()


def test_minari_alone_reads_the_dataset_in_a_fresh_process(datasets_dir: Path) -> None:
    _write("hover-hand-v0", _hand_built([5, 3], [False, True]))
    read = (
        "import sys, minari; d = minari.load_dataset('droneoffline/hover/hand-v0'); "
        "assert 'droneoffline' not in sys.modules; print(d.total_episodes, d.total_steps)"
    )
    assert _fresh_python(read, datasets_dir) == ["2", "8"]
    recover = (
        "import minari; env = minari.load_dataset('droneoffline/hover/hand-v0').recover_environment(); "
        "print(env.spec.id, env.reset(seed=0)[0].shape)"
    )
    assert _fresh_python(recover, datasets_dir)[:2] == ["droneoffline/Hover-v0", "(24,)"]
    meta = json.loads((datasets_dir / "droneoffline/hover/hand-v0/data/metadata.json").read_text())
    assert meta["algorithm_name"] == "pid:std=0.1" and meta["ref_max_score"] == 100.0
