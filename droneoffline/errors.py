"""The one base class of the errors a user can cause (bad ids, specs, files), which the CLI
prints, and the checks and limits of input that every stage shares."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: The largest seed anything takes, a run's or an episode's: NumPy's, PyTorch's and the
#: environments' seeds are 32-bit.
MAX_SEED = 2**32 - 1


class DroneOfflineError(ValueError):
    """An error in what the user asked for, reported as one line without a traceback."""


def read_json(path: Path, what: str) -> Any:
    """The JSON held in ``path``; a file that cannot be read or is not JSON is a
    :class:`DroneOfflineError` that names it as ``what`` (e.g. "the run's config")."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DroneOfflineError(f"{what} {path} is unreadable: {err}") from None


def refuse_existing(path: Path, option: str = "--out") -> None:
    """Stop, before anything is made, where ``path`` already names something (a dangling link
    too): a command never writes over a file the user pointed it at."""
    if path.exists() or path.is_symlink():
        raise DroneOfflineError(f"{path} exists: remove it or give another {option} (nothing was written)")


def refuse_new_file(path: Path, option: str, suffixes: tuple[str, ...]) -> None:
    """Stop before any work where ``path`` cannot become the new file ``option`` asks for: it
    exists, its name has none of ``suffixes`` (the formats written), or a file stands where
    one of its folders would be."""
    if path.suffix.lower() not in suffixes:
        raise DroneOfflineError(f"{option} {path}: the file must end in {' or '.join(suffixes)}")
    refuse_existing(path, option)
    refuse_non_folder(path.parent, option)


def refuse_non_folder(path: Path, option: str = "--out") -> None:
    """Stop before any work where ``path`` cannot be (or become) a folder: it, or a folder it
    would sit in, is a file."""
    for folder in (path, *path.parents):
        if folder.exists() or folder.is_symlink():
            if not folder.is_dir():
                raise DroneOfflineError(f"{option} {path}: {folder} is a file, not a folder")
            return
