"""Dataset ids: ``droneoffline/<task>/<kind>-v<N>`` and the short alias ``<task>-<kind>-v<N>``."""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable
from dataclasses import dataclass

from droneoffline import envs
from droneoffline.errors import DroneOfflineError

NAMESPACE = "droneoffline"
#: D4RL's kinds; a recipe may add others (lower case, digits and hyphens).
KINDS: tuple[str, ...] = ("random", "medium", "expert", "medium-expert")

_FULL = re.compile(r"droneoffline/(?P<task>[a-z_]+)/(?P<kind>[a-z0-9][a-z0-9-]*)-v(?P<version>\d+)")
_ALIAS = re.compile(r"(?P<task>[a-z_]+)-(?P<kind>[a-z0-9][a-z0-9-]*)-v(?P<version>\d+)")


class DatasetIdError(DroneOfflineError):
    """A dataset id that does not parse, names an unknown task, or does not exist."""


@dataclass(frozen=True, order=True)
class DatasetId:
    """A parsed dataset id."""

    task: str
    kind: str
    version: int

    @property
    def full(self) -> str:
        """The Minari id, ``droneoffline/hover/expert-v0``."""
        return f"{NAMESPACE}/{self.task}/{self.kind}-v{self.version}"

    @property
    def alias(self) -> str:
        """The short id, ``hover-expert-v0``."""
        return f"{self.task}-{self.kind}-v{self.version}"

    def with_version(self, version: int) -> DatasetId:
        return DatasetId(self.task, self.kind, version)

    def __str__(self) -> str:
        return self.full


def parse_dataset_id(text: str) -> DatasetId:
    """Parse a full id or an alias; the task must be one of droneoffline's."""
    match = _FULL.fullmatch(text) or _ALIAS.fullmatch(text)
    if match is None:
        raise DatasetIdError(
            f"malformed dataset id {text!r}; expected droneoffline/<task>/<kind>-v<N> or "
            f"<task>-<kind>-v<N>, e.g. hover-expert-v0"
        )
    task = match["task"]
    if task not in envs.TASKS:
        raise DatasetIdError(f"unknown task {task!r} in dataset id {text!r}; valid: {', '.join(envs.TASKS)}")
    return DatasetId(task, match["kind"], int(match["version"]))


def closest(text: str, candidates: Iterable[DatasetId], n: int = 3) -> list[str]:
    """The aliases of the candidates closest to ``text``, for "did you mean" hints."""
    aliases = [c.alias for c in candidates]
    key = text.removeprefix(f"{NAMESPACE}/").replace("/", "-")
    return difflib.get_close_matches(key, aliases, n=n, cutoff=0.5)
