"""Dataset ids: ``droneoffline/<task>/<kind>-v<N>`` and the short alias ``<task>-<kind>-v<N>``.

The ``droneoffline`` namespace holds the benchmark suite; datasets a user makes go to
``local/<task>/<kind>-v<N>`` (alias ``local/<task>-<kind>-v<N>``), so that a user's own
collection can never take, or be mistaken for, a benchmark id.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable
from dataclasses import dataclass

from droneoffline import envs
from droneoffline.errors import DroneOfflineError

NAMESPACE = "droneoffline"
#: The namespace of datasets a user makes (collect, aggregate, combine).
LOCAL = "local"
NAMESPACES: tuple[str, ...] = (NAMESPACE, LOCAL)
#: D4RL's kinds; a recipe may add others (lower case, digits and hyphens).
KINDS: tuple[str, ...] = ("random", "medium", "expert", "medium-expert")

_FULL = re.compile(
    r"(?P<namespace>droneoffline|local)/(?P<task>[a-z_]+)/(?P<kind>[a-z0-9][a-z0-9-]*)-v(?P<version>0|[1-9]\d*)"
)
_ALIAS = re.compile(
    r"(?:(?P<namespace>local)/)?(?P<task>[a-z_]+)-(?P<kind>[a-z0-9][a-z0-9-]*)-v(?P<version>0|[1-9]\d*)"
)


class DatasetIdError(DroneOfflineError):
    """A dataset id that does not parse, names an unknown task, or does not exist."""


@dataclass(frozen=True, order=True)
class DatasetId:
    """A parsed dataset id."""

    task: str
    kind: str
    version: int
    namespace: str = NAMESPACE

    @property
    def full(self) -> str:
        """The Minari id, ``droneoffline/hover/expert-v0`` (``local/hover/expert-v0``)."""
        return f"{self.namespace}/{self.task}/{self.kind}-v{self.version}"

    @property
    def alias(self) -> str:
        """The short id, ``hover-expert-v0`` (``local/hover-expert-v0``)."""
        short = f"{self.task}-{self.kind}-v{self.version}"
        return short if self.namespace == NAMESPACE else f"{self.namespace}/{short}"

    @property
    def slug(self) -> str:
        """The alias as one file or folder name (``local-hover-expert-v0`` for a local one)."""
        return self.alias.replace("/", "-")

    @property
    def is_suite(self) -> bool:
        """Whether the id is the benchmark's (namespace ``droneoffline``)."""
        return self.namespace == NAMESPACE

    def with_version(self, version: int) -> DatasetId:
        return DatasetId(self.task, self.kind, version, self.namespace)

    def in_namespace(self, namespace: str) -> DatasetId:
        return DatasetId(self.task, self.kind, self.version, namespace)

    def __str__(self) -> str:
        return self.full


def parse_dataset_id(text: str) -> DatasetId:
    """Parse a full id or an alias; the task must be one of droneoffline's.

    A bare alias (``hover-expert-v0``) is the suite's; ``local/hover-expert-v0`` and
    ``local/hover/expert-v0`` are a user's.
    """
    match = _FULL.fullmatch(text) or _ALIAS.fullmatch(text)
    if match is None:
        raise DatasetIdError(
            f"malformed dataset id {text!r}; expected droneoffline/<task>/<kind>-v<N>, "
            f"<task>-<kind>-v<N> or local/<task>-<kind>-v<N>, e.g. hover-expert-v0"
        )
    task = match["task"]
    if task not in envs.TASKS:
        raise DatasetIdError(f"unknown task {task!r} in dataset id {text!r}; valid: {', '.join(envs.TASKS)}")
    return DatasetId(task, match["kind"], int(match["version"]), match["namespace"] or NAMESPACE)


def parse_output_id(text: str) -> DatasetId:
    """The id of a dataset a user makes: ``local/`` unless the text names ``droneoffline/`` itself.

    ``collect --dataset-id hover-expert-v3`` writes ``local/hover/expert-v3``; only the full
    ``droneoffline/hover/expert-v3`` writes into the suite's namespace.
    """
    did = parse_dataset_id(text)
    if did.is_suite and not text.startswith(f"{NAMESPACE}/"):
        return did.in_namespace(LOCAL)
    return did


def closest(text: str, candidates: Iterable[DatasetId], n: int = 3) -> list[str]:
    """The aliases of the candidates closest to ``text``, for "did you mean" hints."""
    aliases = [c.alias for c in candidates]
    key = text.removeprefix(f"{NAMESPACE}/")
    if key.count("/") == 2:  # a full id: compare it as an alias
        namespace, task, rest = key.split("/")
        key = f"{namespace}/{task}-{rest}"
    elif key.count("/") == 1 and not key.startswith(f"{LOCAL}/"):
        key = key.replace("/", "-")
    return difflib.get_close_matches(key, aliases, n=n, cutoff=0.5)
