"""Heavy libraries, imported when first needed so that the command line starts fast.

d3rlpy (with torch) takes seconds to import, and on import it pulls in the old ``gym``,
which prints a deprecation banner to stderr: droneoffline uses Gymnasium, and the banner
would be the first lines of every training command's output.
"""

from __future__ import annotations

import contextlib
import io
from typing import Any


def d3rlpy() -> Any:
    """The d3rlpy module, imported quietly."""
    with contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy as module  # noqa: PLC0415  (torch: heavy)
    return module
