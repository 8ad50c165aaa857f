"""The algorithm registry: one declaration per algorithm, from which everything else is made.

An :class:`Algorithm` names its d3rlpy config class, its values under each preset (cpu and
paper) and the run settings it uses. From it come the options of ``train`` and ``sweep``,
the config a run builds, the settings a run's ``config.json`` records, the checks ``sweep``
makes of the runs already in its folder, the grouping of ``results`` and ``plot`` and the
command lines ``report`` prints. ``--set FIELD=VALUE`` reaches any other scalar field of the
config (:func:`parse_overrides`).

Adding an algorithm is one module that calls :func:`register` (and its tests).
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from droneoffline import heavy
from droneoffline.errors import DroneOfflineError

#: The presets: ``cpu`` (the default), ``long`` (the cpu networks trained to where the learners
#: level off) and ``paper`` (the paper's appendix).
PRESETS: tuple[str, ...] = ("cpu", "long", "paper")


class UnknownAlgoError(DroneOfflineError):
    """An algorithm or preset name that is not one of the registry's."""


class SettingError(DroneOfflineError):
    """A run setting or a ``--set FIELD=VALUE`` that the algorithm cannot take."""


@dataclasses.dataclass(frozen=True)
class RunPreset:
    """What every run of a preset shares: its length and its evaluation."""

    steps: int
    gate_steps: int
    eval_every: int
    eval_episodes: int

    def steps_for(self, task: str) -> int:
        return self.gate_steps if task == "flythrugate" else self.steps


#: ``paper``: the paper's appendix (2e5 updates, 5e5 for the gate; 5 episodes every 1,000).
#: ``cpu``: fewer updates for a 2-core machine without a GPU.
#: ``long``: the cpu networks and batch for the budget the budget study finds
#: (``droneoffline.experiments.budget.study_budget`` on ``benchmarks/budget``; a test holds the
#: two equal), evaluated as the study evaluates (10 episodes every 5,000 updates).
RUN_PRESETS: dict[str, RunPreset] = {
    "cpu": RunPreset(steps=10_000, gate_steps=20_000, eval_every=1000, eval_episodes=5),
    "long": RunPreset(steps=100_000, gate_steps=100_000, eval_every=5000, eval_episodes=10),
    "paper": RunPreset(steps=200_000, gate_steps=500_000, eval_every=1000, eval_episodes=5),
}

#: Episodes of the evaluation of each run's final model that a sweep saves before the run
#: counts as finished (the final score of the tables), whatever the preset.
FINAL_EPISODES = 20
#: The seeds of a sweep, a transfer study or a table cell when none are named: the reference
#: table's (at least 5 for a claim: docs/protocol.md).
DEFAULT_SEEDS = "0-2"


def run_preset(name: str) -> RunPreset:
    if name not in RUN_PRESETS:
        raise UnknownAlgoError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    return RUN_PRESETS[name]


#: :attr:`Setting.absent` of a setting that every config.json has held since it was added.
ALWAYS_RECORDED = object()


@dataclasses.dataclass(frozen=True)
class Setting:
    """A run setting an algorithm uses: an option of ``train`` and ``sweep``, a key of config.json.

    ``field`` is the d3rlpy config field the setting fills (None: the run uses it itself,
    like ADV-CQL's teacher). ``default`` None means the preset's value of ``field``, else
    the config class's own default. ``absent`` is the value of a config.json written before
    the setting existed (what those runs were trained with), where it differs from today's
    default. ``parse`` turns what was given into the setting's value (or raises ValueError
    with a message); ``fields`` maps a value to the config's keyword arguments, where one
    setting fills more than one field.
    """

    name: str
    kind: type
    help: str
    field: str | None = None
    default: Any = None
    choices: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None
    absent: Any = ALWAYS_RECORDED
    parse: Callable[[Any], Any] | None = None
    fields: Callable[[Any], dict[str, Any]] | None = None

    @property
    def option(self) -> str:
        return "--" + self.name.replace("_", "-")

    def check(self, value: Any) -> Any:
        """``value`` as this setting's type, or a :class:`SettingError` in one line."""
        if self.parse is not None:
            try:
                value = self.parse(value)
            except ValueError as err:
                raise SettingError(f"{self.option} {value!r}: {err}") from None
        if self.choices and value not in self.choices:
            raise SettingError(f"{self.option} {value!r} is not one of: {', '.join(self.choices)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise SettingError(f"{self.option} must be a finite number, got {value}")
        if self.min is not None and value < self.min:
            raise SettingError(f"{self.option} must be at least {self.min:g}, got {value}")
        if self.max is not None and value > self.max:
            raise SettingError(f"{self.option} must be at most {self.max:g}, got {value}")
        return value


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """One algorithm: its name, its d3rlpy config class, its presets and its run settings.

    ``config`` is the import path of the d3rlpy config class (``"d3rlpy.algos:CQLConfig"``):
    declarations import no torch, so that the command line starts fast. ``presets`` maps a
    preset name to the config's keyword arguments under it; its ``hidden_units`` become an
    MLP encoder in each of the ``encoders`` fields. ``configure``, if given, adds keyword
    arguments that depend on the run (its seed, task, dataset): ``configure(run)`` where
    ``run`` has ``task``, ``seed``, ``dataset`` and ``settings``. ``dataset_kind``, if given,
    is the data kind the algorithm always trains on (EXP-CQL: expert). ``online`` marks an
    algorithm trained by ``teach`` rather than ``train``.
    """

    name: str
    summary: str
    config: str
    presets: Mapping[str, Mapping[str, Any]]
    encoders: tuple[str, ...] = ()
    settings: tuple[Setting, ...] = ()
    configure: Callable[[Any], dict[str, Any]] | None = None
    prepare: Callable[[dict[str, Any], str], dict[str, Any]] | None = None
    dataset_kind: str | None = None
    online: bool = False
    #: train on this fraction of the dataset's episodes, the best by return (10%-BC: 0.1)
    best_episodes: float | None = None
    #: datasets with fewer episodes are refused
    min_episodes: int = 1
    #: "standard": observations normalised by the dataset's mean and std (TD3+BC)
    observation_scaler: str | None = None

    @property
    def config_class(self) -> type:
        heavy.d3rlpy()  # quietly, before the config's module imports it
        module, _, attr = self.config.partition(":")
        return typing.cast(type, getattr(importlib.import_module(module), attr))

    def setting(self, name: str) -> Setting | None:
        return next((s for s in self.settings if s.name == name), None)

    def _preset_values(self, preset: str) -> dict[str, Any]:
        """The preset as written: a setting that fills more than one field (``Setting.fields``)
        holds its setting's value there (ADV-CQL's advice weight may be ``temperature``)."""
        run_preset(preset)
        if preset not in self.presets:
            raise UnknownAlgoError(f"{self.name} has no preset {preset!r}; it has {', '.join(self.presets)}")
        return {k: v for k, v in self.presets[preset].items() if k != "hidden_units"}

    def preset_kwargs(self, preset: str) -> dict[str, Any]:
        """The preset as the config's keyword arguments."""
        kwargs = self._preset_values(preset)
        for s in self.settings:
            if s.fields is not None and s.field in kwargs:
                kwargs.update(s.fields(kwargs.pop(s.field)))
        return kwargs

    def default(self, setting: Setting, preset: str) -> Any:
        """A setting's value when a run does not give it."""
        if setting.default is not None or setting.field is None:
            return setting.default
        values = self._preset_values(preset)
        if setting.field in values:
            return values[setting.field]
        return _config_default(self.config_class, setting.field)  # imports the config's module

    def defaults(self, preset: str) -> dict[str, Any]:
        return {s.name: self.default(s, preset) for s in self.settings}

    def make_config(
        self, preset: str, settings: Mapping[str, Any], overrides: Mapping[str, Any], run: Any = None
    ) -> Any:
        """The d3rlpy config of a run: the preset, then the settings, the run's own, ``--set``."""
        kwargs = self.preset_kwargs(preset)
        hidden = self.presets[preset].get("hidden_units")
        if hidden is not None:
            encoders = heavy.d3rlpy().models.encoders
            for name in self.encoders:
                kwargs[name] = encoders.VectorEncoderFactory(hidden_units=list(hidden))
        if self.observation_scaler == "standard":
            kwargs["observation_scaler"] = heavy.d3rlpy().preprocessing.StandardObservationScaler()
        for s in self.settings:
            if s.name not in settings:
                continue
            if s.fields is not None:
                kwargs.update(s.fields(settings[s.name]))
            elif s.field is not None:
                kwargs[s.field] = settings[s.name]
        if self.configure is not None and run is not None:
            kwargs.update(self.configure(run))
        kwargs.update(overrides)
        return self.config_class(**kwargs)


_REGISTRY: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    """Add an algorithm; its name must be new."""
    if algorithm.name in _REGISTRY and _REGISTRY[algorithm.name] is not algorithm:
        raise ValueError(f"an algorithm named {algorithm.name!r} is registered already")
    _REGISTRY[algorithm.name] = algorithm
    return algorithm


def unregister(name: str) -> None:
    """Remove an algorithm (tests that register a toy one)."""
    _REGISTRY.pop(name, None)


def get(name: str, *, offline: bool | None = None) -> Algorithm:
    """The algorithm named ``name``; ``offline=True`` refuses the online ones (and says where they go)."""
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, _REGISTRY, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise UnknownAlgoError(f"unknown algo {name!r}{hint}; valid: {', '.join(names(offline=offline))}")
    algorithm = _REGISTRY[name]
    if offline and algorithm.online:
        raise UnknownAlgoError(f"{name} is trained online with `droneoffline teach`, not on a dataset")
    return algorithm


def names(*, offline: bool | None = None) -> list[str]:
    """Registered names in registration order; ``offline=True``: only those ``train`` takes."""
    return [n for n, a in _REGISTRY.items() if offline is None or (not a.online) == offline]


def algorithms() -> list[Algorithm]:
    return list(_REGISTRY.values())


def preset_summary(preset: str) -> str:
    """What a preset gives each offline algorithm's networks and batch, grouped:
    ``2 x 1024, batch 1024 for bc, cql; 2 x 256, batch 256 for td3+bc, iql``."""
    groups: dict[str, list[str]] = {}
    for algorithm in algorithms():
        if algorithm.online or preset not in algorithm.presets:
            continue
        values = algorithm.presets[preset]
        hidden = values.get("hidden_units")
        if hidden is None:
            continue
        text = f"{' x '.join(str(u) for u in (len(hidden), hidden[0]))}, batch {values.get('batch_size')}"
        groups.setdefault(text, []).append(algorithm.name)
    if len(groups) == 1:
        return next(iter(groups))
    return "; ".join(f"{text} for {', '.join(names)}" for text, names in groups.items())


def all_settings(algos: Iterable[Algorithm] | None = None) -> list[Setting]:
    """Every setting of the given algorithms (default: all), once each, in first-seen order."""
    seen: dict[str, Setting] = {}
    for algorithm in algorithms() if algos is None else algos:
        for s in algorithm.settings:
            seen.setdefault(s.name, s)
    return list(seen.values())


def format_value(value: Any) -> str:
    """A setting as a flag takes it: floats in their shortest form (``0.0001``, ``1``)."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def command_line(cfg: Any) -> str:
    """The command that remakes a run, every setting its algorithm uses: ``droneoffline train``,
    or ``droneoffline teach`` for an online one (SAC)."""
    algorithm = get(cfg.algo)
    if algorithm.online:
        parts = ["droneoffline teach", f"--task {cfg.task}", f"--seed {cfg.seed}"]
    else:
        parts = ["droneoffline train", f"--algo {cfg.algo}", f"--dataset {cfg.dataset}", f"--seed {cfg.seed}"]
    parts += [f"--steps {cfg.steps}", f"--preset {cfg.preset}"]
    for s in algorithm.settings:
        value = cfg.settings.get(s.name)
        if value is not None and value != "":
            parts.append(f"{s.option} {format_value(value)}")
    parts += [f"--set {k}={format_value(v)}" for k, v in sorted(cfg.overrides.items())]
    parts += [f"--eval-every {cfg.eval_every}", f"--eval-episodes {cfg.eval_episodes}"]
    return " ".join(parts)


# -- --set FIELD=VALUE --

_SCALARS = (bool, int, float, str)


def _config_fields(config_class: type) -> dict[str, Any]:
    hints = typing.get_type_hints(config_class)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(config_class)}


def _config_default(config_class: type, name: str) -> Any:
    for f in dataclasses.fields(config_class):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    return None


def scalar_type(annotation: Any) -> type | None:
    """The scalar type a field holds (``float | None`` is float), or None for anything else."""
    if annotation in _SCALARS:
        return typing.cast(type, annotation)
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(inner) == 1 and inner[0] in _SCALARS:
            return typing.cast(type, inner[0])
    return None


def _parse_scalar(kind: type, field: str, text: str) -> Any:
    if kind is bool:
        lowered = text.strip().lower()
        if lowered in ("true", "1", "yes"):
            return True
        if lowered in ("false", "0", "no"):
            return False
        raise SettingError(f"--set {field}={text}: expected true or false")
    try:
        value = kind(text)
    except ValueError:
        raise SettingError(f"--set {field}={text}: expected {kind.__name__}") from None
    # the configs' numbers are seeds (not negative), sizes, counts and intervals (at least 1)
    # and rates, weights and coefficients (finite, not negative): anything else fails inside
    # d3rlpy or numpy, after work began
    least = 0 if field.endswith("_seed") else 1
    if kind is int and value < least:
        raise SettingError(f"--set {field}={text}: must be at least {least}")
    if kind is float and not (math.isfinite(value) and value >= 0):
        raise SettingError(f"--set {field}={text}: must be a finite number, not negative")
    return value


def parse_overrides(algorithm: Algorithm, items: Iterable[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` strings as config fields of ``algorithm``, each checked against the config.

    Refused, each in one line: no ``=``; a field the config lacks (naming the close ones); a
    field that is not a scalar (a factory: encoders, optimisers, scalers); a field a named
    option sets (use that option); a value that is not of the field's type.
    """
    fields = _config_fields(algorithm.config_class)
    named = {s.field: s for s in algorithm.settings if s.field is not None}
    out: dict[str, Any] = {}
    for item in items:
        field, sep, text = item.partition("=")
        field = field.strip()
        if not sep or not field:
            raise SettingError(f"--set {item!r}: expected FIELD=VALUE")
        if field not in fields:
            close = difflib.get_close_matches(field, fields, n=3)
            hint = f"; close: {', '.join(close)}" if close else ""
            raise SettingError(f"--set {field}: {algorithm.name}'s config has no field {field!r}{hint}")
        if field in named:
            raise SettingError(f"--set {field}: use {named[field].option} instead")
        kind = scalar_type(fields[field])
        if kind is None:
            raise SettingError(
                f"--set {field}: a factory or structured field, not a scalar; it cannot be set"
            )
        out[field] = _parse_scalar(kind, field, text)
    return out


def settable_fields(algorithm: Algorithm) -> list[tuple[str, str]]:
    """The (field, type) pairs ``--set`` takes for ``algorithm``."""
    named = {s.field for s in algorithm.settings}
    return [
        (name, kind.__name__)
        for name, annotation in _config_fields(algorithm.config_class).items()
        if name not in named and (kind := scalar_type(annotation)) is not None
    ]
