"""Stop signals for commands that are not training runs (a render, a matrix, a study's
matrix stage): within `stop_signals_raise()`, SIGTERM and SIGHUP (what schedulers and a
closed terminal send) raise `Stopped`, as Ctrl-C raises KeyboardInterrupt, so the command
cleans up, says so in one line and exits with 128 + the signal number.

Training runs do not use this: they set a flag the trainers read between episodes
(`mjpid.learning.train`), so a checkpoint never disagrees with its metrics log.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator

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


@contextlib.contextmanager
def interrupts_raise() -> Iterator[None]:
    """Within: Ctrl-C (SIGINT) raises KeyboardInterrupt where it was ignored (a process
    started in the background, `nohup ... &`, and whatever it starts), and is ignored
    again after; a handler already in place, or a thread other than the main one, is left
    as it is."""
    main = threading.current_thread() is threading.main_thread()
    ignored = main and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


#: The signals a driver defers while it waits in foreign code (`signals_between_waits`).
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def signals_between_waits() -> Iterator[Callable[[], None]]:
    """Within: the stop signals are held while a driver waits (e.g. on Ray), and
    `deliver()` (called between waits) hands one that arrived to the handler that was in
    place, which then raises as it would anywhere else (KeyboardInterrupt, `Stopped`). A
    handler that raises inside Ray's (Cython) wait comes out as a SystemError. Ignored signals stay ignored; outside
    the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    arrived: list[int] = []
    previous = {}
    for signum in DEFERRED_SIGNALS:
        handler = signal.getsignal(signum)
        if handler not in (signal.SIG_IGN, None):
            previous[signum] = handler
            signal.signal(signum, lambda n, frame: arrived.append(n))

    def restore() -> None:
        for signum, handler in previous.items():
            signal.signal(signum, handler)

    def deliver() -> None:
        if not arrived:
            return
        signum = arrived[0]
        restore()
        handler = previous[signum]
        if callable(handler):
            handler(signum, None)
        else:  # SIG_DFL: the default action (end the process), as if never deferred
            os.kill(os.getpid(), signum)

    try:
        yield deliver
    finally:
        restore()
