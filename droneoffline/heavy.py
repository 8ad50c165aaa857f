"""Heavy libraries, imported when first needed so that the command line starts fast.

d3rlpy (with torch) takes seconds to import, and on import it pulls in the old ``gym``,
which prints a deprecation banner to stderr: droneoffline uses Gymnasium, and the banner
would be the first lines of every training command's output.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
from collections.abc import Iterator
from typing import Any


def d3rlpy() -> Any:
    """The d3rlpy module, imported quietly."""
    with contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy as module  # noqa: PLC0415  (torch: heavy)
    return module


@contextlib.contextmanager
def quiet_fd(fd: int) -> Iterator[None]:
    """File descriptor ``fd`` sent to /dev/null for the block: the lines C code writes there
    (PyBullet's build banner, the profiler's start and stop lines), which Python's streams miss.
    C's buffered output is flushed before the descriptor comes back, so none of it leaks after."""
    sys.stderr.flush()
    sys.stdout.flush()
    saved, devnull = os.dup(fd), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
        ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)
