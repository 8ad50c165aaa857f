"""Ctrl-C and SIGTERM as one way to stop: the command ends where what it made is whole.

A job started in the background from a script ignores SIGINT, so SIGTERM (``kill``,
``timeout``, a batch scheduler's notice) is the signal that reaches it. Every command treats it
as Ctrl-C: its clean-up runs (a half-written dataset is removed, the last checkpoint is named).
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class Interrupts:
    """Ctrl-C and SIGTERM held until the loop is between two steps, then KeyboardInterrupt.

    A signal that lands inside an update would leave the networks half-updated; checked
    with :meth:`check` at the top of every step, it stops the run where a checkpoint is
    exact. Outside the main thread (a Ray worker's thread, say) signals are not caught here.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, _signum: int, _frame: Any) -> None:
        self.requested = True

    def check(self) -> None:
        if self.requested:
            self.requested = False
            raise KeyboardInterrupt

    def __exit__(self, *_exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside, as Ctrl-C does, in this process only.

    A child forked inside (a collection worker) inherits the handler; there SIGTERM still ends
    the process at once, as its parent's clean-up expects when it stops its workers.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()

    def interrupt(signum: int, _frame: Any) -> None:
        if os.getpid() != owner:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
