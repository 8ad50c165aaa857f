"""Training runs: metrics, checkpoints, Ctrl-C and resume, NaN, bad input, the CLI."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import h5py
import minari
import numpy as np
import pytest
import torch
from conftest import make_dataset
from minari.data_collector import EpisodeBuffer
from typer.testing import CliRunner

from droneoffline.algos.registry import SettingError
from droneoffline.algos.torch.adv_cql import AGGREGATE_SEED
from droneoffline.cli import app
from droneoffline.data import collect_episodes, load, parse_dataset_id, write_dataset
from droneoffline.data.convert import to_arrays, to_replay_buffer
from droneoffline.data.storage import dataset_path, datasets_root, minari_root
from droneoffline.data.suite import content_hash
from droneoffline.experiments import plots
from droneoffline.runs import RunConfig, TrainingError, load_run
from droneoffline.train import build_algo, train

runner = CliRunner()


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def _train_until_ctrl_c(cfg: RunConfig, run: Path, at_step: int) -> None:
    """Train ``cfg`` into ``run`` as if Ctrl-C were pressed after update ``at_step``."""

    def interrupt(step: int, _last: dict[str, float]) -> None:
        if step == at_step:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg, run, on_step=interrupt)


def test_a_run_writes_config_metrics_and_a_loadable_model(hover_expert: str, tmp_path: Path) -> None:
    cfg = RunConfig.resolve("bc", hover_expert, steps=20, eval_every=10, eval_episodes=1)
    result = train(cfg, tmp_path / "run")
    rows = _rows(tmp_path / "run")
    assert [r["step"] for r in rows] == ["10", "20"]
    assert {"eval_return", "normalized_score", "success_rate", "loss"} <= {
        k for k, v in rows[-1].items() if v
    }
    assert json.loads((tmp_path / "run/config.json").read_text())["algo"] == "bc"
    loaded_cfg, algo = load_run(tmp_path / "run")
    assert loaded_cfg == cfg and algo.predict(np.zeros((1, 24), np.float32)).shape == (1, 4)
    assert result["normalized_score"] == pytest.approx(float(rows[-1]["normalized_score"]))


def test_cql_runs_record_their_temperature_and_conservative_weight(hover_expert: str, tmp_path: Path) -> None:
    cfg = RunConfig.resolve(
        "cql", hover_expert, steps=20, eval_every=10, eval_episodes=1, settings={"initial_temperature": 0.5}
    )
    train(cfg, tmp_path / "run")
    rows = _rows(tmp_path / "run")
    temps = [float(r["temp"]) for r in rows]
    # learned from 0.5: near it after 20 updates, but moved
    assert all(0.45 < t < 0.55 for t in temps) and temps[0] != 0.5
    assert all(0 < float(r["alpha"]) <= 1.01 and r["conservative_loss"] for r in rows)


def test_a_resumed_run_keeps_the_columns_its_metrics_file_started_with(
    hover_expert: str, tmp_path: Path
) -> None:
    cfg = RunConfig.resolve("cql", hover_expert, steps=20, eval_every=10, eval_episodes=1)
    run = tmp_path / "run"
    _train_until_ctrl_c(cfg, run, 10)
    lines = (run / "metrics.csv").read_text().splitlines()
    old_header = ",".join(lines[0].split(",")[:12])  # a file from before alpha and temp were recorded
    (run / "metrics.csv").write_text(old_header + "\n" + ",".join(lines[1].split(",")[:12]) + "\n")
    train(cfg, run, resume=True)
    with (run / "metrics.csv").open() as f:
        table = list(csv.reader(f))
    assert table[0] == old_header.split(",") and all(len(row) == 12 for row in table)
    assert [row[0] for row in table[1:]] == ["10", "20"]


def _weights(run: Path) -> dict[str, torch.Tensor]:
    _, algo = load_run(run)
    out = {}
    for name, module in vars(algo.impl.modules).items():
        if isinstance(module, torch.nn.Module):
            out.update({f"{name}.{k}": v for k, v in module.state_dict().items()})
    return out


def _rows_but_time(run: Path) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in _rows(run)]


@pytest.mark.parametrize(
    ("algo", "settings"),
    [
        ("cql", {}),
        ("adv-cql", {"aggregate_every": 20, "aggregate_episodes": 1}),
        ("bc", {"aggregate_every": 20, "aggregate_episodes": 1}),  # the paper's BC
    ],
)
def test_a_run_stopped_at_any_update_resumes_to_the_unbroken_runs_weights_and_metrics(
    hover_expert: str, tmp_path: Path, algo: str, settings: dict[str, int]
) -> None:
    cfg = RunConfig.resolve(algo, hover_expert, steps=30, eval_every=10, eval_episodes=1, settings=settings)
    whole = tmp_path / "whole"
    train(cfg, whole)
    broken = tmp_path / "broken"
    _train_until_ctrl_c(cfg, broken, 13)  # between two checkpoints, and before the aggregation at 20
    assert json.loads((broken / "state.json").read_text())["step"] == 13
    seen: list[int] = []
    train(cfg, broken, resume=True, on_step=lambda step, _: seen.append(step))
    assert seen[0] == 14 and seen[-1] == 30
    a, b = _weights(whole), _weights(broken)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert _rows_but_time(whole) == _rows_but_time(broken)
    if settings:
        assert json.loads((broken / "state.json").read_text()) == {"step": 30, "aggregated_episodes": 1}
        assert int(_rows(broken)[-1]["transitions"]) > int(_rows(broken)[0]["transitions"])


def test_a_folder_that_holds_a_run_is_refused_and_left_as_it_was(hover_expert: str, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train", "--algo", "bc", "--dataset", hover_expert, "--steps", "4", "--eval-every", "2"]
    assert runner.invoke(app, [*args, "--eval-episodes", "1", "--out", str(run)]).exit_code == 0
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    again = runner.invoke(app, [*args, "--steps", "6", "--out", str(run)])
    assert again.exit_code == 2 and "already holds a run" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    # a folder of the user's own files, a run's file names among them, is not written into
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "metrics.csv").write_text("my,own\n1,2\n")
    (mine / "notes.txt").write_text("keep me")
    mixed = runner.invoke(app, [*args, "--eval-episodes", "1", "--out", str(mine)])
    assert mixed.exit_code == 2 and f"{mine} holds files but no run" in mixed.stderr, mixed.output
    assert {p.name: p.read_text() for p in mine.iterdir()} == {
        "metrics.csv": "my,own\n1,2\n",
        "notes.txt": "keep me",
    }
    # an empty folder made beforehand is a new run's folder
    (tmp_path / "empty").mkdir()
    assert (
        runner.invoke(app, [*args, "--eval-episodes", "1", "--out", str(tmp_path / "empty")]).exit_code == 0
    )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--device", "cuda:0"], "this torch has no CUDA"),
        (["--device", "tpu"], "unknown device 'tpu'"),
        (["--set", "gama=0.9"], "has no field 'gama'; close: gamma"),
        (["--set", "actor_encoder_factory=x"], "a factory or structured field"),
        (["--set", "n_action_samples=3"], "use --action-samples instead"),
        (["--set", "gamma=high"], "--set gamma=high: expected float"),
        (["--set", "gamma"], "expected FIELD=VALUE"),
        (["--set", "batch_size=0"], "--set batch_size=0: must be at least 1"),
        (["--set", "critic_learning_rate=nan"], "must be a finite number, not negative"),
        (["--set", "tau=-0.1"], "must be a finite number, not negative"),
    ],
)
def test_a_start_that_fails_is_one_line_and_leaves_no_run_folder(
    hover_expert: str, tmp_path: Path, extra: list[str], message: str
) -> None:
    if "cuda" in extra[-1] and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    run = tmp_path / "run"
    result = runner.invoke(
        app, ["train", "--algo", "cql", "--dataset", hover_expert, *extra, "--out", str(run)]
    )
    assert result.exit_code == 2, result.output
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not run.exists()


def test_set_reaches_the_config_and_config_json_and_results_keep_it_apart(
    hover_expert: str, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    args = ["train", "--algo", "cql", "--dataset", hover_expert, "--steps", "2", "--eval-every", "2"]
    result = runner.invoke(
        app, [*args, "--eval-episodes", "1", "--set", "gamma=0.9", "--set", "tau=0.01", "--out", str(run)]
    )
    assert result.exit_code == 0, result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["set"] == {"gamma": 0.9, "tau": 0.01}
    config = load_run(run)[1].config
    assert config.gamma == pytest.approx(0.9) and config.tau == pytest.approx(0.01)
    # BC's config.json records only what BC uses
    bc = tmp_path / "bc"
    assert (
        runner.invoke(
            app, ["train", "--algo", "bc", "--dataset", hover_expert, "--steps", "2", "--out", str(bc)]
        ).exit_code
        == 0
    )
    assert "initial_temperature" not in json.loads((bc / "config.json").read_text())


def test_resume_needs_no_other_option_and_refuses_a_differing_one(hover_expert: str, tmp_path: Path) -> None:
    cfg = RunConfig.resolve("cql", hover_expert, steps=20, eval_every=10, eval_episodes=1)
    run = tmp_path / "run"
    _train_until_ctrl_c(cfg, run, 5)
    differing = runner.invoke(app, ["train", "--resume", str(run), "--steps", "40"])
    assert differing.exit_code == 2 and "--steps 40 (the run's: 20)" in differing.stderr
    assert json.loads((run / "state.json").read_text())["step"] == 5
    same = runner.invoke(app, ["train", "--resume", str(run), "--algo", "cql", "--steps", "20"])
    assert same.exit_code == 0, same.output
    assert json.loads((run / "state.json").read_text())["step"] == 20


def test_an_adv_cql_run_of_one_advice_variant_evaluates_and_refuses_to_resume_as_another(
    hover_expert: str, tmp_path: Path
) -> None:
    settings = {"advice": "marginal", "advice_weight": "temperature", "aggregate_every": 0}
    cfg = RunConfig.resolve(
        "adv-cql", hover_expert, steps=6, eval_every=3, eval_episodes=1, settings=settings
    )
    run = tmp_path / "run"
    _train_until_ctrl_c(cfg, run, 3)
    saved = json.loads((run / "config.json").read_text())
    assert (saved["advice"], saved["advice_weight"]) == ("marginal", "temperature")
    flown = runner.invoke(app, ["evaluate", str(run), "--episodes", "1", "--no-save"])
    assert flown.exit_code == 0, flown.output
    for other, said in (
        (["--advice", "state"], "--advice state (the run's: marginal)"),
        (["--advice-weight", "0.1"], "--advice-weight 0.1 (the run's: temperature)"),
    ):
        refused = runner.invoke(app, ["train", "--resume", str(run), *other])
        assert refused.exit_code == 2 and said in refused.stderr, refused.output
        assert len(refused.stderr.strip().splitlines()) == 1
    assert json.loads((run / "state.json").read_text())["step"] == 3
    same = runner.invoke(app, ["train", "--resume", str(run), "--advice", "marginal"])
    assert same.exit_code == 0, same.output


def test_a_run_from_another_machine_loads_on_the_best_device_here(hover_expert: str, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(RunConfig.resolve("bc", hover_expert, steps=2, eval_every=2, eval_episodes=1), run)
    saved = json.loads((run / "config.json").read_text())
    assert "device" not in saved
    # a config.json of the first round: flat, every setting of every algorithm, the device it used
    old = {**saved, "device": "cuda:0", "teacher": "", "advice_weight": 0.1, "initial_temperature": 1.0}
    (run / "config.json").write_text(json.dumps(old))
    result = runner.invoke(app, ["evaluate", str(run), "--episodes", "1", "--json", "--no-save"])
    assert result.exit_code == 0, result.output
    assert load_run(run)[0].settings == RunConfig.resolve("bc", hover_expert).settings  # BC's defaults


def test_init_from_takes_only_the_weights_and_keeps_the_new_runs_settings(
    hover_expert: str, tmp_path: Path
) -> None:
    source = tmp_path / "source"
    train(RunConfig.resolve("adv-cql", hover_expert, steps=4, eval_every=4, eval_episodes=1), source)
    cfg = RunConfig.resolve(
        "adv-cql",
        hover_expert,
        steps=1,
        eval_every=0,
        init_from=str(source),
        settings={"advice_weight": 0.5, "aggregate_every": 7},
    )
    fine = tmp_path / "fine"
    train(cfg, fine)
    algo = load_run(fine)[1]
    assert algo.config.advice_weight == 0.5 and algo.config.aggregate_every == 7
    src = _weights(source)
    moved = [k for k, v in _weights(fine).items() if k in src and not torch.equal(v, src[k])]
    assert moved  # one update from the source's weights, not from fresh ones
    assert all(
        k.split(".")[0] in ("q_funcs", "targ_q_funcs", "policy", "posterior", "log_temp", "log_alpha")
        for k in moved
    )


def test_a_loss_that_is_not_finite_stops_with_the_step_and_the_loss_named(tmp_path: Path) -> None:
    alias = make_dataset("hover-huge-v0")
    # rewards of 1e38 fit in float32, but their squared TD error does not
    with h5py.File(datasets_root() / "droneoffline/hover/huge-v0/data/main_data.hdf5", "r+") as f:
        for name in f:
            f[name]["rewards"][...] = 1e38
    cfg = RunConfig.resolve("cql", alias, steps=5, eval_every=0)
    with pytest.raises(TrainingError, match=r"critic_loss is (inf|nan) at step 1"):
        train(cfg, tmp_path / "run")


@pytest.mark.filterwarnings("ignore::UserWarning")  # a foreign dataset, made without metadata
def test_a_dataset_whose_spaces_do_not_match_the_env_is_refused(tmp_path: Path) -> None:
    root = datasets_root()
    obs = np.zeros((11, 20), np.float32)
    buffer = EpisodeBuffer(
        id=0,
        observations=obs,
        actions=np.zeros((10, 4), np.float32),
        rewards=np.zeros(10),
        terminations=np.zeros(10, bool),
        truncations=np.r_[np.zeros(9, bool), True],
    )
    with minari_root(root):
        ds = minari.create_dataset_from_buffers(
            "droneoffline/hover/odd-v0",
            [buffer],
            observation_space=gym.spaces.Box(-1, 1, (20,)),
            action_space=gym.spaces.Box(-1, 1, (4,)),
            ref_min_score=0.0,
            ref_max_score=1.0,
            algorithm_name="pid",
        )
        ds.storage.update_metadata({"ref_min_score": 0.0, "ref_max_score": 1.0})
    assert ds.total_steps == 10
    cfg = RunConfig.resolve("bc", "hover-odd-v0", steps=5)
    with pytest.raises(TrainingError, match=r"observations \(20,\).*Hover-v0 has observations \(24,\)"):
        train(cfg, tmp_path / "run")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["train", "--algo", "sax", "--dataset", "hover-expert-v0"],
            "unknown algo 'sax' (did you mean sac?); valid: bc, bc-10, cql, exp-cql, adv-cql, td3+bc, iql",
        ),
        (
            ["train", "--algo", "sac", "--dataset", "hover-expert-v0"],
            "sac is trained online with `droneoffline teach`",
        ),
        (["train", "--algo", "cql", "--dataset", "hover-expret-v0"], "no dataset 'hover-expret-v0'"),
        (
            ["train", "--algo", "adv-cql", "--dataset", "hover-expert-v0", "--teacher", "pid:std=abc"],
            "std must be a number",
        ),
        (
            ["train", "--algo", "cql", "--dataset", "hover-expert-v0", "--preset", "gpu"],
            "unknown preset 'gpu'",
        ),
        (["train", "--resume", "nowhere"], "not a run directory"),
        (["train", "--algo", "cql"], "--algo and --dataset are required"),
        (["evaluate", "nowhere"], "not a run directory"),
        (["teach", "--task", "hovr"], "unknown task 'hovr'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(hover_expert: str, args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_train_and_evaluate_from_the_cli(hover_expert: str, tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "train",
            "--algo",
            "exp-cql",
            "--dataset",
            hover_expert,
            "--steps",
            "10",
            "--eval-every",
            "5",
            "--eval-episodes",
            "1",
            "--out",
            str(run),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "exp-cql on hover-expert-v0" in result.stdout and (run / "model.d3").exists()
    shown = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--json"])
    row = json.loads(shown.stdout)
    assert {"mean_return", "std_return", "normalized_score", "success_rate", "crash_rate"} <= set(row)
    assert row["episodes"] == 2


def test_probe_reads_the_critic_at_data_teacher_policy_and_uniform_actions(
    hover_expert: str, tmp_path: Path
) -> None:
    run = tmp_path / "cql"
    train(RunConfig.resolve("cql", hover_expert, steps=150, eval_every=150, eval_episodes=1), run)
    result = runner.invoke(app, ["probe", str(run), "--samples", "256", "--json"])
    assert result.exit_code == 0, result.output
    row = json.loads(result.stdout)
    assert row["states"] == 256 and row["teacher"] == "pid:std=0.1"
    # CQL pushes Q down off the data: expert actions score above uniform random ones
    assert row["q_data"] > row["q_uniform"] and row["q_teacher"] > row["q_uniform"]
    assert 0.0 <= row["teacher_over_policy"] <= 1.0 and row["policy_teacher_gap"] > 0.0
    actions = to_arrays(load(hover_expert))["actions"]
    assert row["data_on_bound"] == pytest.approx(float(np.mean(np.abs(actions) >= 1.0)))
    assert np.isfinite(row["bound_ridge"]) and row["q_bound"] != row["q_near_bound"]
    table = runner.invoke(app, ["probe", str(run), "--samples", "64"])
    assert table.exit_code == 0 and "teacher's action above the policy's" in table.stdout
    assert "bound ridge" in table.stdout

    bc = tmp_path / "bc"
    train(RunConfig.resolve("bc", hover_expert, steps=5, eval_every=5, eval_episodes=1), bc)
    refused = runner.invoke(app, ["probe", str(bc)])
    assert refused.exit_code == 2 and "is a BC run: it has no critic" in refused.stderr


def test_exp_cql_trains_on_the_tasks_expert_v0_whatever_the_others_get(hover_expert: str) -> None:
    make_dataset("hover-medium-v1", episodes=1, noise=0.6)
    assert RunConfig.resolve("exp-cql", "hover-medium-v1").dataset == "hover-expert-v0"
    make_dataset("hover-expert-v1", episodes=1)
    assert RunConfig.resolve("exp-cql", "hover-expert-v1").dataset == "hover-expert-v1"
    assert RunConfig.resolve("cql", "hover-medium-v1").dataset == "hover-medium-v1"


def test_sigterm_during_train_keeps_a_loadable_checkpoint_like_ctrl_c(
    hover_expert: str, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from droneoffline.cli import main; main()",
            "train",
            "--algo",
            "cql",
            "--dataset",
            hover_expert,
            "--steps",
            "100000",
            "--eval-every",
            "20",
            "--eval-episodes",
            "1",
            "--out",
            str(run),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    # updating once the first evaluation is written (on a loaded machine that takes a while)
    def evaluated() -> bool:
        return (run / "metrics.csv").exists() and len(_rows(run)) > 0

    deadline = time.monotonic() + 240
    while not evaluated() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None and evaluated(), "no evaluation within 240 s"
    proc.terminate()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; the last checkpoint is in" in err and "Traceback" not in err
    step = json.loads((run / "state.json").read_text())["step"]
    assert 20 <= step < 100_000
    load_run(run)


def test_initial_temperature_reaches_the_cql_family_and_the_run_config(
    hover_expert: str, tmp_path: Path
) -> None:
    for algo in ("cql", "adv-cql"):
        cfg = RunConfig.resolve(algo, hover_expert, settings={"initial_temperature": 0.1})
        assert build_algo(cfg).config.initial_temperature == pytest.approx(0.1)
    assert build_algo(RunConfig.resolve("cql", hover_expert)).config.initial_temperature == 1.0
    run = tmp_path / "run"
    args = ["train", "--algo", "cql", "--dataset", hover_expert, "--steps", "2", "--eval-every", "0"]
    result = runner.invoke(app, [*args, "--initial-temperature", "0.1", "--out", str(run)])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["initial_temperature"] == 0.1
    assert load_run(run)[1].config.initial_temperature == pytest.approx(0.1)


def test_temp_learning_rate_reaches_the_cql_family_and_the_run_config(
    hover_expert: str, tmp_path: Path
) -> None:
    assert build_algo(RunConfig.resolve("cql", hover_expert)).config.temp_learning_rate == pytest.approx(1e-4)
    for algo in ("cql", "adv-cql"):
        cfg = RunConfig.resolve(algo, hover_expert, settings={"temp_learning_rate": 1e-3})
        assert build_algo(cfg).config.temp_learning_rate == pytest.approx(1e-3)
    run = tmp_path / "run"
    args = ["train", "--algo", "cql", "--dataset", hover_expert, "--steps", "20", "--eval-every", "10"]
    result = runner.invoke(
        app, [*args, "--eval-episodes", "1", "--temp-learning-rate", "0", "--out", str(run)]
    )
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["temp_learning_rate"] == 0.0
    assert {float(r["temp"]) for r in _rows(run)} == {1.0}  # a rate of 0 holds the temperature


def test_action_samples_reach_the_cql_family_and_the_run_config(hover_expert: str, tmp_path: Path) -> None:
    assert RunConfig.resolve("cql", hover_expert).settings["action_samples"] == 4  # the cpu preset's
    assert RunConfig.resolve("cql", hover_expert, preset="paper").settings["action_samples"] == 10
    for algo in ("cql", "exp-cql", "adv-cql"):
        cfg = RunConfig.resolve(algo, hover_expert, settings={"action_samples": 10})
        assert build_algo(cfg).config.n_action_samples == 10
    assert build_algo(RunConfig.resolve("cql", hover_expert)).config.n_action_samples == 4
    with pytest.raises(SettingError, match="--action-samples must be at least 1, got 0"):
        RunConfig.resolve("cql", hover_expert, settings={"action_samples": 0})
    run = tmp_path / "run"
    args = ["train", "--algo", "cql", "--dataset", hover_expert, "--steps", "2", "--eval-every", "0"]
    result = runner.invoke(app, [*args, "--action-samples", "7", "--out", str(run)])
    assert result.exit_code == 0, result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["action_samples"] == 7
    assert load_run(run)[1].config.n_action_samples == 7
    bad = runner.invoke(app, [*args, "--action-samples", "0", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and not (tmp_path / "bad").exists()
    # a config.json from before the option was made with the preset's count
    del saved["action_samples"]
    assert RunConfig.from_json(saved).settings["action_samples"] == 4
    assert RunConfig.from_json({**saved, "preset": "paper"}).settings["action_samples"] == 10


def test_aggregating_from_the_dataset_rolls_out_its_recorded_noise(tmp_path: Path) -> None:
    did = parse_dataset_id("hover-medium-v1")
    noisy = collect_episodes("hover", "pid:std=0.1", 2, noise=0.6, noise_mode="truncate", workers=1)
    write_dataset(
        did,
        noisy,
        teacher_spec="pid:std=0.1",
        description="test data",
        ref_min_score=8.0,
        ref_max_score=194.0,
        extra_metadata={"noise": 0.6, "noise_mode": "truncate"},
    )
    added = {}
    for source in ("teacher", "dataset"):
        cfg = RunConfig.resolve("adv-cql", did.alias, settings={"aggregate_from": source})
        assert cfg.settings["aggregate_from"] == source
        buffer = to_replay_buffer(load(did))
        before = buffer.transition_count
        algo = build_algo(cfg)
        algo.build_with_dataset(buffer)
        algo.attach_buffer(buffer)
        algo.aggregate(1)
        assert buffer.transition_count > before
        added[source] = np.asarray(buffer.episodes[-1].actions)
    same = collect_episodes(
        "hover", "pid:std=0.1", 1, AGGREGATE_SEED, noise=0.6, noise_mode="truncate", workers=1
    )[0]
    np.testing.assert_array_equal(added["dataset"], same.actions)
    # the teacher's own sampling (std 0.1) spreads its actions far less than the data's noise
    assert np.std(np.diff(added["teacher"], axis=0)) < 0.5 * np.std(np.diff(added["dataset"], axis=0))
    result = runner.invoke(
        app, ["train", "--algo", "adv-cql", "--dataset", did.alias, "--aggregate-from", "nowhere"]
    )
    assert (
        result.exit_code == 2
        and "--aggregate-from 'nowhere' is not one of: teacher, dataset" in result.stderr
    )
    assert "Traceback" not in result.output


def test_ten_percent_bc_trains_on_the_best_tenth_of_the_episodes(tmp_path: Path) -> None:
    alias = make_dataset("hover-medium-v0", episodes=20, noise=0.8)
    dataset = load(alias)
    returns = [float(np.sum(ep.rewards)) for ep in dataset.iterate_episodes()]
    best = sorted(range(20), key=lambda i: -returns[i])[:2]
    run = tmp_path / "run"
    train(RunConfig.resolve("bc-10", alias, steps=2, eval_every=2, eval_episodes=1), run)
    episodes = list(dataset.iterate_episodes())
    expected = to_replay_buffer_of([episodes[i] for i in sorted(best)])
    assert int(_rows(run)[-1]["transitions"]) == expected.transition_count
    assert expected.transition_count < to_replay_buffer(dataset).transition_count / 5

    small = make_dataset("hover-expert-v1", episodes=4)
    result = runner.invoke(
        app, ["train", "--algo", "bc-10", "--dataset", small, "--out", str(tmp_path / "bad")]
    )
    assert result.exit_code == 2 and "bc-10 needs a dataset of at least 10 episodes" in result.stderr
    assert not (tmp_path / "bad").exists()


def to_replay_buffer_of(episodes: list[object]) -> object:
    from droneoffline.data.convert import arrays_to_replay_buffer, episodes_to_arrays  # noqa: PLC0415

    return arrays_to_replay_buffer(episodes_to_arrays(episodes))


def test_a_run_from_before_exact_resume_is_refused_and_kept(hover_expert: str, tmp_path: Path) -> None:
    import shutil  # noqa: PLC0415  (only this test)

    from droneoffline.train import train_or_resume  # noqa: PLC0415

    cfg = RunConfig.resolve("bc", hover_expert, steps=6, eval_every=2, eval_episodes=1)
    run = tmp_path / "run"
    _train_until_ctrl_c(cfg, run, 3)
    shutil.rmtree(run / "checkpoint")  # as the first round left its runs: model.d3 and state.json only
    result = runner.invoke(app, ["train", "--resume", str(run)])
    assert result.exit_code == 2 and "cannot resume exactly" in result.stderr
    with pytest.raises(TrainingError, match="cannot resume exactly"):
        train_or_resume(cfg, run)
    assert (run / "model.d3").exists() and (run / "config.json").exists()


def test_td3_plus_bc_normalises_observations_by_the_datas_mean_and_std(tmp_path: Path) -> None:
    alias = make_dataset("hover-expert-v0", episodes=3)
    run = tmp_path / "run"
    train(RunConfig.resolve("td3+bc", alias, steps=4, eval_every=4, eval_episodes=1), run)
    config = load_run(run)[1].config
    assert config.alpha == 2.5
    # d3rlpy fits on its transitions: every observation but a timed-out episode's last one
    arrays = to_arrays(load(alias))
    observations = arrays["observations"][arrays["timeouts"] == 0]
    np.testing.assert_allclose(np.asarray(config.observation_scaler.mean), observations.mean(0), atol=1e-5)
    assert np.asarray(config.observation_scaler.std).min() > 0
    iql = _trained_iql_config(tmp_path / "iql", alias)
    assert (iql.expectile, iql.weight_temp) == (0.7, 3.0)


def _trained_iql_config(run: Path, alias: str) -> object:
    train(RunConfig.resolve("iql", alias, steps=2, eval_every=2, eval_episodes=1), run)
    return load_run(run)[1].config


def test_the_final_evaluation_is_the_saved_one_of_the_last_update_on_the_standard_seeds(
    tmp_path: Path,
) -> None:
    from droneoffline.evaluate import EVAL_SEED, final_evaluation, has_final_evaluation, save_evaluation  # noqa: PLC0415

    run = tmp_path / "run"
    run.mkdir()
    assert not has_final_evaluation(run, 10)  # nothing saved
    save_evaluation(run, {"step": 10, "episodes": 5, "seed": 123, "normalized_score": 1.0})
    assert has_final_evaluation(run, 10) and not has_final_evaluation(run, 10, 5)  # other seeds
    save_evaluation(run, {"step": 8, "episodes": 20, "seed": EVAL_SEED, "normalized_score": 2.0})
    assert not has_final_evaluation(run, 10, 20)  # an earlier model's
    save_evaluation(run, {"step": 10, "episodes": 20, "seed": EVAL_SEED, "normalized_score": 3.0})
    found = final_evaluation(run, 10, 20)
    assert found is not None and found["normalized_score"] == 3.0
    save_evaluation(run, {"step": 10, "episodes": 20, "seed": EVAL_SEED, "normalized_score": 4.0})  # again
    assert final_evaluation(run, 10, 20)["normalized_score"] == 4.0  # type: ignore[index]


def test_a_run_records_its_data_and_goes_on_only_on_the_same_content(
    hover_expert: str, tmp_path: Path
) -> None:
    cfg = RunConfig.resolve("bc", hover_expert, steps=20, eval_every=10, eval_episodes=1)
    run = tmp_path / "run"
    _train_until_ctrl_c(cfg, run, 5)
    did = parse_dataset_id(hover_expert)
    record = json.loads((run / "data.json").read_text())
    steps = sum(len(e.actions) for e in load(did).iterate_episodes())
    assert record == {"dataset": did.full, "sha256": content_hash(did), "episodes": 4, "steps": steps}

    # the dataset replaced by other content under the same id (rebuilt from another recipe, say)
    shutil.rmtree(dataset_path(did))
    make_dataset(hover_expert, episodes=5)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    refused = runner.invoke(app, ["train", "--resume", str(run)])
    assert refused.exit_code != 0 and "Traceback" not in refused.output
    assert "going on would train one run on two datasets" in refused.stderr
    assert record["sha256"][:12] in refused.stderr
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def test_results_refuse_runs_on_other_content_than_the_suite_records(
    hover_expert: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tmp_path / "runs" / "bc" / "seed-0"
    train(RunConfig.resolve("bc", hover_expert, steps=2, eval_every=2, eval_episodes=1), run)
    sha = json.loads((run / "data.json").read_text())["sha256"]
    monkeypatch.setattr(plots, "suite_checksums", lambda: {"hover-expert-v0": sha})
    same = runner.invoke(app, ["results", str(tmp_path / "runs")])
    assert same.exit_code == 0, same.output
    monkeypatch.setattr(plots, "suite_checksums", lambda: {"hover-expert-v0": "0" * 64})
    other = runner.invoke(app, ["results", str(tmp_path / "runs")])
    assert other.exit_code != 0 and "Traceback" not in other.output
    assert "1 run under" in other.stderr and "trained on other content than the suite records" in other.stderr
    assert f"{run} (hover-expert-v0 {sha[:12]}..., the suite's 000000000000...)" in other.stderr
