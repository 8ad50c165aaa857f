"""Recipes, bit-identical builds, checksums, cards, combine, aggregate, pack and unpack."""

from __future__ import annotations

import importlib.util
import io
import json
import math
import tarfile
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from droneoffline import envs
from droneoffline.cli import app
from droneoffline.data import parse_dataset_id, share, suite
from droneoffline.data.storage import DatasetExistsError, metadata
from droneoffline.data.suite.card import combined_cells, dataset_card
from droneoffline.data.suite.collect import noisy_action
from droneoffline.data.suite.recipes import RecipeError, default_recipes_dir, load_recipe, load_recipes

runner = CliRunner()
REPO_RECIPES = Path(__file__).resolve().parents[2] / "datasets"


def _recipes(folder: Path, episodes: int = 3) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for kind, noise, seed in (("expert", 0.1, 5), ("medium", 1.0, 50)):
        (folder / f"hover-{kind}-v0.toml").write_text(
            f'task = "hover"\nkind = "{kind}"\nteacher = "pid:std=0.1"\nnoise = {noise}\n'
            f"episodes = {episodes}\nseed = {seed}\n"
        )
    (folder / "hover-medium-expert-v0.toml").write_text(
        'task = "hover"\nkind = "medium-expert"\ncombine = ["hover-medium-v0", "hover-expert-v0"]\n'
    )
    return folder


def _build(tmp_path: Path, episodes: int, *aliases: str) -> Path:
    """Small recipes under tmp_path, and the given datasets built from them."""
    folder = _recipes(tmp_path / "recipes", episodes=episodes)
    result = runner.invoke(app, ["datasets", "build", *aliases, "--recipes", str(folder), "--record"])
    assert result.exit_code == 0, result.output
    return folder


def test_the_committed_suite_has_every_task_and_kind_and_enough_expert_data(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    book = load_recipes(REPO_RECIPES)
    kinds = {(d.task, d.kind) for d in book}
    own = ("random", "medium", "expert", "medium-expert", "noisy-expert", "noisy-expert-mix")
    assert {(t, k) for t in envs.TASKS for k in own} <= kinds
    learned = {(t, k) for t, k in kinds if k in ("medium-replay", "full-replay")}
    # the data of shifted tasks: a kind per scenario, on every task, each recipe naming its scenario
    shifted = {(d.task, d.kind) for d, r in book.items() if r.scenario is not None}
    assert all(d.kind == f"{r.scenario}-expert" for d, r in book.items() if r.scenario is not None)
    assert shifted == {(t, k) for t in envs.TASKS for k in {k for _, k in shifted}}
    assert kinds - learned - shifted == {(t, k) for t in envs.TASKS for k in own}
    # "medium" names a learned policy's data alone: the noisy expert has a kind of its own
    for did, recipe in book.items():
        if did.kind in ("medium", "medium-expert") and recipe.renamed is None:
            assert did.version >= 2, did
    # a task's learned kinds come together, from its one SAC run
    assert all((t, "full-replay") in learned for t, k in learned)
    for did, recipe in book.items():
        if did.kind == "expert":
            steps = gym.spec(envs.env_id(did.task)).max_episode_steps
            assert recipe.episodes * steps >= 100_000, did
    # the package's recipes are the checkout's datasets/ folder, from any working folder
    monkeypatch.chdir(tmp_path)
    assert default_recipes_dir().resolve() == REPO_RECIPES.resolve()


def test_a_build_is_bit_identical_and_verify_catches_a_changed_value(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _recipes(tmp_path / "recipes")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "first"))
    # without --record nothing is written into the recipes folder: the card goes beside the dataset
    plain = runner.invoke(app, ["datasets", "build", "hover-expert-v0", "--recipes", str(folder)])
    assert plain.exit_code == 0 and "no recorded hash" in plain.stdout, plain.output
    assert not (folder / "checksums").exists() and not (folder / "hover-expert-v0.md").exists()
    beside = tmp_path / "first/droneoffline/hover/expert-v0" / suite.CARD_FILE
    assert "| Episodes | 3 |" in beside.read_text() and "CC BY 4.0" in beside.read_text()
    result = runner.invoke(
        app, ["datasets", "build", "hover-medium-expert-v0", "--recipes", str(folder), "--record"]
    )
    assert result.exit_code == 0, result.output
    assert result.stdout.count("recorded") == 3
    first = suite.read_checksums(folder)
    assert set(first) == {"hover-expert-v0", "hover-medium-v0", "hover-medium-expert-v0"}
    card = (folder / "hover-medium-v0.md").read_text()
    assert "| Episodes | 3 |" in card and "Reference scores" in card and first["hover-medium-v0"] in card
    assert "droneoffline datasets get hover-medium-v0" in card and "| Licence | CC BY 4.0" in card
    assert "## What the data test" in card and "A noisy expert" in card  # what PID-plus-noise data are
    # the licence is in the metadata, outside the content hash
    assert metadata(parse_dataset_id("hover-medium-v0"))["license"] == "CC-BY-4.0"

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "second"))  # a new machine, same recipes
    again = runner.invoke(app, ["datasets", "build", "--all", "--recipes", str(folder)])
    assert again.exit_code == 0, again.output
    assert again.stdout.count("matches checksums") == 3
    assert runner.invoke(app, ["datasets", "verify", "--recipes", str(folder)]).exit_code == 0

    h5 = tmp_path / "second/droneoffline/hover/expert-v0/data/main_data.hdf5"
    with h5py.File(h5, "r+") as f:
        f["episode_1/rewards"][3] += 1e-6
    result = runner.invoke(app, ["datasets", "verify", "--recipes", str(folder)])
    assert result.exit_code == 1
    assert "hover-expert-v0" in result.stdout and "FAILED" in result.stdout
    assert result.stdout.count(" OK ") == 2


def test_a_combined_recipe_joins_its_sources_in_order(tmp_path: Path) -> None:
    folder = _recipes(tmp_path / "recipes", episodes=2)
    assert (
        runner.invoke(
            app, ["datasets", "build", "hover-medium-expert-v0", "--recipes", str(folder)]
        ).exit_code
        == 0
    )
    medium, expert, both = (
        suite.episodes_of(parse_dataset_id(f"hover-{k}-v0")) for k in ("medium", "expert", "medium-expert")
    )
    assert [e.seed for e in both] == [e.seed for e in medium + expert] == [50, 51, 5, 6]
    np.testing.assert_array_equal(both[2].actions, expert[0].actions)
    meta = metadata(parse_dataset_id("hover-medium-expert-v0"))
    assert meta["ref_max_score"] == metadata(parse_dataset_id("hover-expert-v0"))["ref_max_score"]
    # its metadata name the last source's teacher alone; its card names each source's
    assert meta["algorithm_name"] == "pid:std=0.1"
    did = parse_dataset_id("hover-medium-expert-v0")
    teachers = "| Teacher | `pid:std=0.1` (`hover-medium-v0`), `pid:std=0.1` (`hover-expert-v0`) |"
    for recipe in (load_recipe(folder / "hover-medium-expert-v0.toml"), None):  # None: the local sources'
        text = dataset_card(did, recipe)
        assert teachers in text
        assert "| Action noise (std) | 1 (`hover-medium-v0`), 0.1 (`hover-expert-v0`) |" in text


def test_every_committed_combined_card_names_each_sources_teacher_and_noise() -> None:
    combined = [r for r in load_recipes(REPO_RECIPES).values() if r.is_combined]
    assert len(combined) >= 17
    for recipe in combined:
        sources = [s.alias for s in recipe.combine]
        teacher, noise = combined_cells(sources, REPO_RECIPES)
        card = (REPO_RECIPES / f"{recipe.dataset_id.alias}.md").read_text()
        assert f"| Teacher | {teacher} |" in card and f"| Action noise (std) | {noise} |" in card
        for source in sources:
            assert f"`{load_recipe(REPO_RECIPES / f'{source}.toml').teacher}` (`{source}`)" in teacher


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "expert"\nteacher = "pid"\nepisodes = 3\nseed = 0\n', "missing field 'task'"),
        (
            'task = "hover"\nkind = "expert"\nteacher = "pid"\nepisodes = "many"\nseed = 0\n',
            "field 'episodes' must be int",
        ),
        (
            'task = "hover"\nkind = "expert"\nteacher = "pid"\nepisodes = 3\nseed = 0\ncolour = 1\n',
            "unknown field 'colour'",
        ),
        (
            'task = "hover"\nkind = "expert"\nteacher = "pdi"\nepisodes = 3\nseed = 0\n',
            "unknown teacher 'pdi'",
        ),
        (
            'task = "hover"\nkind = "expert"\nteacher = "pid"\nepisodes = 0\nseed = 0\n',
            "'episodes' must be >= 1",
        ),
        (
            'task = "hover"\nkind = "medium"\nteacher = "pid"\nepisodes = 3\nseed = 0\n',
            "must be named hover-medium-v<N>",
        ),
        ('task = "hover"\nkind = "expert\n', "not valid TOML"),
        (
            'task = "hover"\nkind = "expert"\nteacher = "pid"\nnoise_mode = "fold"\nepisodes = 3\nseed = 0\n',
            "field 'noise_mode' must be one of clip, truncate",
        ),
    ],
)
def test_bad_recipes_name_the_file_and_the_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "hover-expert-v0.toml"
    path.write_text(text)
    with pytest.raises(RecipeError, match=message) as info:
        load_recipe(path)
    assert str(path) in str(info.value)
    result = runner.invoke(app, ["datasets", "build", "--all", "--recipes", str(tmp_path)])
    assert result.exit_code == 2 and message.split("'", maxsplit=1)[0] in result.stderr


def test_aggregate_adds_exactly_the_episodes_asked_for_as_a_new_version(tmp_path: Path) -> None:
    _build(tmp_path, 3, "hover-expert-v0")
    result = runner.invoke(app, ["datasets", "aggregate", "hover-expert-v0", "--episodes", "2"])
    assert result.exit_code == 0, result.output
    # a user's aggregate goes to local/, never to the suite's next version
    assert "local/hover/expert-v1" in result.stdout
    assert not (tmp_path / "minari/droneoffline/hover/expert-v1").exists()
    assert (tmp_path / "minari/local/hover/expert-v1").is_dir()
    old, new = (
        suite.episodes_of(parse_dataset_id("hover-expert-v0")),
        suite.episodes_of(parse_dataset_id("local/hover-expert-v1")),
    )
    assert len(old) == 3 and len(new) == 5
    assert [e.seed for e in new] == [5, 6, 7, 8, 9]
    np.testing.assert_array_equal(new[0].observations, old[0].observations)
    meta = metadata(parse_dataset_id("local/hover-expert-v1"))
    assert (
        meta["droneoffline"]["aggregated_from"] == "hover-expert-v0" and meta["droneoffline"]["noise"] == 0.1
    )
    # a --dataset-id of another task would label hover's episodes as zigzag's: refused, nothing made
    other = runner.invoke(
        app,
        ["datasets", "aggregate", "hover-expert-v0", "--episodes", "1", "--dataset-id", "zigzag-expert-v9"],
    )
    assert other.exit_code == 2 and "is for task 'zigzag', not 'hover'" in other.stderr, other.output
    assert not list((tmp_path / "minari").rglob("zigzag*"))


def test_truncated_noise_keeps_actions_off_the_bounds_and_clipped_noise_is_unchanged() -> None:
    mean = np.array([0.9, 0.5, 0.0, -0.95])
    clipped = np.array([noisy_action(mean, 0.95, np.random.default_rng(i)) for i in range(4000)])
    truncated = np.array(
        [noisy_action(mean, 0.95, np.random.default_rng(i), "truncate") for i in range(4000)]
    )
    # clip: the v0 formula, draw for draw, and a large share of the coordinates on +-1
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(
        clipped[0], np.clip(mean + 0.95 * rng.standard_normal(4), -1, 1).astype(np.float32)
    )
    assert np.mean(np.abs(clipped) == 1.0) > 0.3
    # truncate: nothing on or past a bound, and the mean of the Gaussian truncated to [-1, 1]
    assert np.abs(truncated).max() < 1.0
    a, b = (-1 - mean) / 0.95, (1 - mean) / 0.95
    pdf = lambda x: np.exp(-(x**2) / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    cdf = np.vectorize(lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2))))
    expected = mean + 0.95 * (pdf(a) - pdf(b)) / (cdf(b) - cdf(a))
    np.testing.assert_allclose(truncated.mean(axis=0), expected, atol=0.03)
    again = noisy_action(mean, 0.95, np.random.default_rng(7), "truncate")
    np.testing.assert_array_equal(again, truncated[7])


def test_a_truncate_recipe_builds_without_bound_actions_and_aggregates_the_same_way(tmp_path: Path) -> None:
    folder = tmp_path / "recipes"
    folder.mkdir()
    (folder / "hover-medium-v1.toml").write_text(
        'task = "hover"\nkind = "medium"\nteacher = "pid:std=0.1"\nnoise = 0.9\nnoise_mode = "truncate"\n'
        "episodes = 2\nseed = 50\n"
    )
    result = runner.invoke(
        app, ["datasets", "build", "hover-medium-v1", "--recipes", str(folder), "--record"]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["datasets", "aggregate", "hover-medium-v1", "--episodes", "2"])
    assert result.exit_code == 0, result.output
    for alias in ("hover-medium-v1", "local/hover-medium-v2"):
        meta = metadata(parse_dataset_id(alias))
        assert meta["droneoffline"]["noise_mode"] == "truncate", alias
        actions = np.concatenate([e.actions for e in suite.episodes_of(parse_dataset_id(alias))])
        assert np.abs(actions).max() < 1.0 and actions.std() > 0.3, alias
    assert "truncated to the action box" in (folder / "hover-medium-v1.md").read_text()


def test_combine_keeps_reference_scores_and_refuses_mixed_tasks(tmp_path: Path) -> None:
    _build(tmp_path, 2, "hover-expert-v0", "hover-medium-v0")
    result = runner.invoke(
        app, ["datasets", "combine", "hover-expert-v0", "hover-medium-v0", "--dataset-id", "hover-mix-v0"]
    )
    assert result.exit_code == 0, result.output
    assert "local/hover/mix-v0" in result.stdout
    # the old name still works, and says it is the old name
    old = runner.invoke(
        app, ["datasets", "combine", "hover-expert-v0", "hover-medium-v0", "--out", "hover-mix-v1"]
    )
    assert old.exit_code == 0 and "--out is deprecated here; it is --dataset-id" in old.stderr, old.output
    both = [
        "datasets",
        "combine",
        "hover-expert-v0",
        "hover-medium-v0",
        "--out",
        "a-v0",
        "--dataset-id",
        "b-v0",
    ]
    assert runner.invoke(app, both).exit_code == 2
    meta = metadata(parse_dataset_id("local/hover-mix-v0"))
    assert meta["total_episodes"] == 4 and meta["ref_min_score"] is not None
    bad = runner.invoke(
        app, ["datasets", "combine", "hover-expert-v0", "hover-medium-v0", "--dataset-id", "zigzag-mix-v0"]
    )
    assert bad.exit_code == 2 and "one task" in bad.stderr
    twice = ["datasets", "combine", "hover-expert-v0", "hover-expert-v0", "--dataset-id", "hover-twice-v0"]
    doubled = runner.invoke(app, twice)
    assert doubled.exit_code == 2 and "hover-expert-v0 given twice" in doubled.stderr


def test_pack_and_unpack_move_a_dataset_between_machines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _recipes(tmp_path / "recipes", episodes=2)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "a"))
    runner.invoke(app, ["datasets", "build", "hover-expert-v0", "--recipes", str(folder), "--record"])
    digest = suite.content_hash(parse_dataset_id("hover-expert-v0"))
    archive = tmp_path / "hover.tar.gz"
    assert runner.invoke(app, ["datasets", "pack", "hover-expert-v0", "--out", str(archive)]).exit_code == 0
    with tarfile.open(archive) as tar:
        manifest = json.load(tar.extractfile("hover-expert-v0/manifest.json"))  # type: ignore[arg-type]
    assert manifest["content_hash"] == digest and "data/main_data.hdf5" in manifest["files"]
    packed = archive.read_bytes()
    for there in (archive, tmp_path):  # an archive of its own, a folder: never written over
        refused = runner.invoke(app, ["datasets", "pack", "hover-expert-v0", "--out", str(there)])
        assert refused.exit_code == 2 and f"{there} exists: remove it" in refused.stderr
    assert archive.read_bytes() == packed

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "b"))
    result = runner.invoke(app, ["datasets", "unpack", str(archive)])
    assert result.exit_code == 0, result.output
    assert suite.content_hash(parse_dataset_id("hover-expert-v0")) == digest
    again = runner.invoke(app, ["datasets", "unpack", str(archive)])
    assert again.exit_code == 2 and "never overwritten" in again.stderr


def test_an_archive_whose_checksums_do_not_match_installs_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _build(tmp_path, 2, "hover-expert-v0")
    good = share.pack(parse_dataset_id("hover-expert-v0"), tmp_path / "good.tar.gz")
    bad = tmp_path / "bad.tar.gz"
    with tarfile.open(good) as src, tarfile.open(bad, "w:gz") as dst:
        for member in src.getmembers():
            data = src.extractfile(member).read()  # type: ignore[union-attr]
            if member.name.endswith("metadata.json"):
                data = data.replace(b"pid:std=0.1", b"pid:std=0.9")
                member.size = len(data)
            dst.addfile(member, io.BytesIO(data))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "c"))
    result = runner.invoke(app, ["datasets", "unpack", str(bad)])
    assert result.exit_code == 2 and "checksum of data/metadata.json does not match" in result.stderr
    root = tmp_path / "c"
    assert not (root / "droneoffline/hover/expert-v0").exists()
    assert not any(p.name.startswith(".droneoffline-tmp-") for p in root.iterdir())
    truncated = tmp_path / "cut.tar.gz"
    truncated.write_bytes(good.read_bytes()[:500])
    cut = runner.invoke(app, ["datasets", "unpack", str(truncated)])
    assert cut.exit_code == 2 and "not a readable dataset archive" in cut.stderr


def test_publish_and_get_check_everything_short_of_the_network(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _build(tmp_path, 1, "hover-expert-v0")
    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.delenv("MINARI_TOKEN", raising=False)
    cases = [
        (
            ["datasets", "publish", "hover-expert-v0", "--remote", "s3://bucket"],
            "malformed remote 's3://bucket'",
        ),
        (
            ["datasets", "publish", "hover-expert-v0", "--remote", "hf://my-org"],
            "needs a token: set HF_TOKEN",
        ),
        (
            ["datasets", "publish", "hover-expert-v9", "--remote", "hf://my-org"],
            "no dataset 'hover-expert-v9'",
        ),
        (["datasets", "get", "hover-expert-v1", "--mirror", "hf:/my-org"], "malformed mirror 'hf:/my-org'"),
    ]
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert message in result.stderr, (args, result.stderr)


def test_build_needs_ids_or_all_and_names_missing_recipes(tmp_path: Path) -> None:
    folder = _recipes(tmp_path / "recipes")
    neither = runner.invoke(app, ["datasets", "build", "--recipes", str(folder)])
    assert neither.exit_code == 2 and "or --all" in neither.stderr
    missing = runner.invoke(app, ["datasets", "build", "zigzag-expert-v0", "--recipes", str(folder)])
    assert missing.exit_code == 2 and "no recipe for zigzag-expert-v0" in missing.stderr
    runner.invoke(app, ["datasets", "build", "hover-expert-v0", "hover-medium-v0", "--recipes", str(folder)])
    with pytest.raises(DatasetExistsError):  # combine never writes over an existing id either
        sources = [parse_dataset_id("hover-medium-v0"), parse_dataset_id("hover-expert-v0")]
        suite.combine(sources, parse_dataset_id("hover-expert-v0"))


@pytest.mark.skipif(
    importlib.util.find_spec("huggingface_hub") is not None, reason="the hub client is installed"
)
def test_publish_without_the_hub_client_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _build(tmp_path, 1, "hover-expert-v0")
    monkeypatch.setenv("HF_TOKEN", "hf_not_a_real_token")
    result = runner.invoke(app, ["datasets", "publish", "hover-expert-v0", "--remote", "hf://my-org"])
    assert result.exit_code == 2
    assert "pip install 'droneoffline[hub]'" in result.stderr


@pytest.mark.slow  # a whole dataset rebuilt (45 s); the quick check: test_data.py, one worker against three
def test_hover_downfall_rebuilds_to_its_recorded_hash_on_one_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the recorded hashes were made with a 2-worker collection's batches; on this task the
    # batches change the data (its episodes depend on the ones flown before them in an env),
    # so a one-worker build is exact only because the batches no longer follow the workers
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "root"))
    result = runner.invoke(app, ["datasets", "build", "hover_downfall-random-v0", "--workers", "1", "-q"])
    assert result.exit_code == 0, result.output
    assert "matches checksums" in result.stdout


def test_build_force_rebuilds_in_place_and_a_failed_rebuild_keeps_the_old_dataset(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = _build(tmp_path, 2, "hover-expert-v0")
    did = parse_dataset_id("hover-expert-v0")
    before = suite.content_hash(did)
    skipped = runner.invoke(app, ["datasets", "build", "hover-expert-v0", "--recipes", str(folder)])
    assert "exists, skipped (--force builds it again)" in skipped.stdout
    again = runner.invoke(app, ["datasets", "build", "hover-expert-v0", "--recipes", str(folder), "--force"])
    assert again.exit_code == 0 and "matches checksums" in again.stdout, again.output
    assert suite.content_hash(did) == before
    assert not [
        p for p in (tmp_path / "minari").iterdir() if p.name.startswith(".")
    ]  # nothing set aside left

    def broken(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(suite, "build", broken)
    stopped = runner.invoke(
        app, ["datasets", "build", "hover-expert-v0", "--recipes", str(folder), "--force"]
    )
    assert stopped.exit_code != 0
    assert suite.content_hash(did) == before  # put back as it was
