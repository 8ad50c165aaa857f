"""A run's config (``config.json``): everything that defines a run, resolved from the registry's
presets and the dataset; and loading a run's config and model back."""

from __future__ import annotations

import dataclasses
import json
import pickle
import time
from pathlib import Path
from typing import Any

from droneoffline.algos import load_d3rlpy, registry
from droneoffline.algos.registry import Algorithm
from droneoffline.data import resolve
from droneoffline.data.ids import DatasetId
from droneoffline.data.storage import metadata, scenario_spec
from droneoffline.data.suite.reference import ReferenceScores
from droneoffline.errors import MAX_SEED
from droneoffline.runs.folder import TrainingError

#: The keys of config.json that every run has; the rest are its algorithm's settings and ``set``.
COMMON_FIELDS = (
    "task",
    "algo",
    "dataset",
    "preset",
    "steps",
    "seed",
    "eval_every",
    "eval_episodes",
    "ref_min_score",
    "ref_max_score",
    "init_from",
)


@dataclasses.dataclass
class RunConfig:
    """Everything that defines a run; saved as ``config.json`` beside the model.

    ``settings`` holds the run settings its algorithm declares (every one filled) and
    ``overrides`` the ``--set FIELD=VALUE`` config fields. config.json is flat: the common
    fields, the settings, and ``set``. The device is not part of a run: it is chosen when a
    run is trained, resumed or loaded.
    """

    task: str
    algo: str
    dataset: str
    preset: str = "cpu"
    steps: int = 0
    seed: int = 0
    eval_every: int = 0
    eval_episodes: int = 0
    ref_min_score: float = 0.0
    ref_max_score: float = 1.0
    #: a run whose last model's weights start this one (fine-tuning, the transfer study)
    init_from: str = ""
    settings: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: the dynamics-shift scenario its dataset was flown in (None: the nominal task): its
    #: evaluations, and any teacher episodes it aggregates, fly in it too
    scenario: str | None = None
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def algorithm(self) -> Algorithm:
        return registry.get(self.algo)

    @property
    def reference(self) -> ReferenceScores:
        return ReferenceScores(self.ref_min_score, self.ref_max_score)

    def to_json(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in COMMON_FIELDS}
        out.update(self.settings)
        if self.scenario is not None:  # absent for a nominal run: its config.json as before
            out["scenario"] = self.scenario
        if self.overrides:
            out["set"] = dict(self.overrides)
        return out

    @classmethod
    def from_json(cls, values: dict[str, Any]) -> RunConfig:
        """A config.json, of this version or an older one (flat, every setting of every algorithm,
        a device): the settings the algorithm does not use are dropped, missing ones take the
        defaults they were made with."""
        algorithm = registry.get(str(values["algo"]))
        common = {k: values[k] for k in COMMON_FIELDS if k in values}
        preset = str(common.get("preset", "cpu"))
        defaults = algorithm.defaults(preset)
        settings = {}
        for name, default in defaults.items():
            setting = algorithm.setting(name)
            if values.get(name) is not None:
                settings[name] = values[name]
            elif (
                name not in values and setting is not None and setting.absent is not registry.ALWAYS_RECORDED
            ):
                settings[name] = setting.absent  # a run from before the setting: what it trained with
            else:
                settings[name] = default
        scenario = values.get("scenario")
        return cls(
            **common,
            settings=settings,
            overrides=dict(values.get("set") or {}),
            scenario=str(scenario) if scenario is not None else None,
        )

    @classmethod
    def resolve(
        cls,
        algo: str,
        dataset: str,
        *,
        preset: str = "cpu",
        steps: int | None = None,
        seed: int = 0,
        eval_every: int | None = None,
        eval_episodes: int | None = None,
        init_from: str = "",
        settings: dict[str, Any] | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> RunConfig:
        """Fill every default from the registry, the preset and the dataset; check every value.

        ``settings`` maps setting names to values (None: the default); a name the algorithm
        does not use is ignored, as ``sweep`` passes one set of options to every algorithm.
        """
        if not 0 <= seed <= MAX_SEED:
            raise TrainingError(f"seed {seed} is outside 0-{MAX_SEED} (the seeds NumPy and PyTorch take)")
        algorithm = registry.get(algo, offline=True)
        run = registry.run_preset(preset)
        algorithm.preset_kwargs(preset)
        did = resolve(dataset)
        if algorithm.dataset_kind and did.kind != algorithm.dataset_kind:
            # EXP-CQL: CQL on the task's expert data, whatever data the others get: the suite's
            # expert-v0 (there is one expert recipe per task; medium has a v1 too)
            did = resolve(DatasetId(did.task, algorithm.dataset_kind, 0).alias)
        meta = metadata(did)
        if int(meta.get("total_episodes", 0)) < algorithm.min_episodes:
            raise TrainingError(
                f"{algo} needs a dataset of at least {algorithm.min_episodes} episodes; "
                f"{did.alias} has {meta.get('total_episodes', 0)}"
            )
        if meta.get("ref_min_score") is None or meta.get("ref_max_score") is None:
            raise TrainingError(f"dataset {did.alias} has no reference scores (ref_min_score, ref_max_score)")
        given = settings or {}
        values: dict[str, Any] = {}
        for setting in algorithm.settings:
            value = given.get(setting.name)
            values[setting.name] = (
                algorithm.default(setting, preset) if value is None else setting.check(value)
            )
        if algorithm.prepare is not None:
            values = algorithm.prepare(values, did.alias)
        cfg = cls(
            task=did.task,
            algo=algo,
            dataset=did.alias,
            preset=preset,
            steps=steps if steps is not None else run.steps_for(did.task),
            seed=seed,
            eval_every=eval_every if eval_every is not None else run.eval_every,
            eval_episodes=eval_episodes if eval_episodes is not None else run.eval_episodes,
            ref_min_score=float(meta["ref_min_score"]),
            ref_max_score=float(meta["ref_max_score"]),
            init_from=init_from,
            settings=values,
            overrides=dict(overrides or {}),
            scenario=dataset_scenario(meta),
        )
        try:
            batch = getattr(cfg.algo_config(), "batch_size", 0)
        except (TypeError, ValueError) as err:
            raise TrainingError(f"{algo} cannot be configured so: {err}") from None
        # a batch set above both the preset's and the data's size is a slip (and could fill memory)
        preset_batch = getattr(dataclasses.replace(cfg, overrides={}).algo_config(), "batch_size", 0)
        transitions = int(meta.get("total_steps", 0))
        if batch > max(preset_batch, transitions):
            raise TrainingError(
                f"a batch of {batch:,} is more than {did.alias}'s {transitions:,} transitions "
                f"(the {preset} preset's batch is {preset_batch:,})"
            )
        return cfg

    def algo_config(self) -> Any:
        """The d3rlpy config this run trains with."""
        return self.algorithm.make_config(self.preset, self.settings, self.overrides, self)

    def describe(self) -> dict[str, Any]:
        """The values that make this run's result, beside its dataset and seed (results grouping)."""
        out: dict[str, Any] = {"steps": self.steps, "preset": self.preset, **self.settings}
        out.update({f"set.{k}": v for k, v in sorted(self.overrides.items())})
        return out


def dataset_scenario(meta: dict[str, Any]) -> str | None:
    """The scenario a dataset's episodes were flown in, from its metadata (None: nominal), in the
    command line's form: a name, or a mapping of kinds as a JSON object
    (:func:`~droneoffline.envs.scenarios.scenario_from_text` reads either)."""
    spec = scenario_spec(meta)
    return json.dumps(spec, sort_keys=True) if isinstance(spec, dict) else spec


def default_run_dir(cfg: RunConfig, root: Path = Path("runs")) -> Path:
    return root / cfg.task / cfg.algo / f"{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def load_config(run_dir: Path) -> RunConfig:
    """A run's config (``config.json``)."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.exists():
        raise TrainingError(f"{run_dir} is not a run directory (no config.json)")
    try:
        return RunConfig.from_json(json.loads(cfg_path.read_text()))
    except KeyError as err:
        raise TrainingError(f"{cfg_path} is not a run config: it has no field {err}") from None
    except (ValueError, TypeError) as err:
        raise TrainingError(f"{cfg_path} is not a run config: {err}") from None


def load_model(path: Path, device: str = "cpu:0") -> Any:
    """A saved model on ``device`` (ADV-CQL makes its teacher again from the spec its config keeps);
    a file that is not one: :class:`TrainingError`."""
    try:
        return load_d3rlpy().load_learnable(str(path), device=device)
    except (pickle.UnpicklingError, EOFError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise TrainingError(f"{path} does not load as a model ({type(err).__name__}: {err})") from None


def load_run(run_dir: Path, device: str = "cpu:0") -> tuple[RunConfig, Any]:
    """A run's config and its model, with the teacher reattached (ADV-CQL)."""
    cfg = load_config(run_dir)
    if not (run_dir / "model.d3").exists():
        if (run_dir / "metrics.csv").exists() and not (run_dir / "state.json").exists():
            # a kept run: benchmarks/ holds the small files of each run, never its model
            raise TrainingError(
                f"{run_dir} keeps a run's results but no model (committed runs keep only their small "
                f"files); train one: {registry.command_line(cfg)}"
            )
        raise TrainingError(f"{run_dir} has no model.d3 yet: it has not reached its first checkpoint")
    return cfg, load_model(run_dir / "model.d3", device)
