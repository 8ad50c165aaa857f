"""Import pybullet without its "pybullet build time" banner on stderr.

The banner is written by C code at import; it would be the first line of every command's
error output. Imported first by ``droneoffline.envs``, so later ``import pybullet`` is cached.
"""

from __future__ import annotations

import importlib.util
import sys

from droneoffline.heavy import quiet_fd


def import_pybullet_quietly() -> None:
    """Import pybullet with its banner silenced; where it is not installed, do nothing (the
    teachers, the algorithms and their updates need no PyBullet; making an env then fails)."""
    if "pybullet" in sys.modules:
        return
    try:
        installed = importlib.util.find_spec("pybullet") is not None
    except (ImportError, ValueError):
        installed = False
    if not installed:
        return
    try:  # the C code writes to the process's descriptor 2, whatever Python's sys.stderr is
        with quiet_fd(2):
            import pybullet  # noqa: PLC0415  (the point: imported with stderr silenced)
    except OSError:  # no descriptor to silence (closed): import it as it is
        import pybullet  # noqa: PLC0415, F401  (the same, where it cannot be silenced)
