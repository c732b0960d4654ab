"""Stop signals for commands that are not training runs (a render, a matrix, a study's
matrix stage): within `stop_signals_raise()`, SIGTERM and SIGHUP (what schedulers and a
closed terminal send) raise `Stopped`, as Ctrl-C raises KeyboardInterrupt, so the command
cleans up, says so in one line and exits with 128 + the signal number.

Training runs do not use this: they set a flag the trainers read between episodes
(`mjpid.learning.train`), so a checkpoint never disagrees with its metrics log.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: Signals that stop a command like Ctrl-C does.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Stopped(Exception):
    """A stop signal (SIGTERM, SIGHUP) arrived; `signum` is its number, str() its name."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by the signal."""
        return 128 + self.signum


@contextlib.contextmanager
def stop_signals_raise() -> Iterator[None]:
    """Within: SIGTERM and SIGHUP raise `Stopped` (once; repeats are ignored so that the
    clean-up they trigger is not cut short). Only in the main thread (where Python
    delivers signals); elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
        raise Stopped(signum)

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def ignore_interrupts() -> None:
    """For a pool's worker processes: Ctrl-C (sent to the whole process group) is the
    parent's to handle; it stops the pool, and the workers print no tracebacks."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
