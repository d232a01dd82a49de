"""Signals that interrupt runs: SIGINT (Ctrl-C), SIGTERM and SIGHUP.

``kill``, ``timeout``, CI cancellation and ``docker stop`` send SIGTERM; a closed
terminal sends SIGHUP. Under `handled` (the CLI runs every command in it) each one
ends the runs as Ctrl-C does: status ``interrupted`` with the signal in the reason
(`reason`), logs finished under their final names, then `Interrupted` (a
`KeyboardInterrupt`) in the caller, and the command exits with 128 + the signal's
number (130, 143, 129).

A signal received while a run is in progress (`running`: from its recorders' start to
their finish) waits for the run's loop, which calls `check` once per control period;
so no start, block or finish of a log is cut in half. Recorders write inside `held`,
which defers the signals also without `handled` (a plain Ctrl-C).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Iterator

#: The signals that interrupt a run, each with the status reason it gives.
SIGNALS = {
    signal.SIGINT: "interrupted by the user",
    signal.SIGTERM: "interrupted by SIGTERM",
    signal.SIGHUP: "interrupted by SIGHUP",
}

#: Runs in progress in this process (`running`).
_running = 0
#: A signal received during a run that its loop has not acted on yet.
_pending: int | None = None
#: The signal of the last `Interrupted` of this process, if any.
_last: int | None = None


class Interrupted(KeyboardInterrupt):
    """One of `SIGNALS` received under `handled`."""

    def __init__(self, signum: int) -> None:
        global _last
        super().__init__(signal.Signals(signum).name)
        self.signum = _last = signum

    def __reduce__(self) -> tuple[type, tuple[int]]:
        # A pool worker's comes back to the main process pickled.
        return type(self), (self.signum,)


def last_signal() -> int:
    """The signal of the last `Interrupted` (SIGINT if none: a plain Ctrl-C)."""
    return signal.SIGINT if _last is None else _last


def reason(exc: KeyboardInterrupt) -> str:
    """The status reason of a run that ``exc`` interrupted (a plain one: Ctrl-C)."""
    return SIGNALS[getattr(exc, "signum", signal.SIGINT)]


def signal_for(status_reason: str) -> int:
    """The signal that gave an ``interrupted`` run this reason (`reason`)."""
    return next((s for s, text in SIGNALS.items() if text == status_reason), signal.SIGINT)


def check() -> None:
    """Raise `Interrupted` for a signal received during the run: a run's loop calls it
    once per control period."""
    global _pending
    if _pending is not None:
        signum = _pending
        if not _in_worker():
            _pending = None  # a worker's stays: it starts no other run
        raise Interrupted(signum)


def _in_worker() -> bool:
    return multiprocessing.parent_process() is not None


@contextlib.contextmanager
def running() -> Iterator[None]:
    """A run in progress, from its recorders' start to their finish.

    In the main process, a signal received after its loop's last `check` is raised at
    the end, once the logs are finished. A pool worker that a signal reached starts
    no run: `Interrupted` is raised before anything is written. Workers never exit in
    the middle of the pool's protocol: the pool shuts down as usual.
    """
    global _running
    if _pending is not None and _in_worker():
        raise Interrupted(_pending)
    _running += 1
    try:
        yield
    finally:
        _running -= 1
    if not _running and not _in_worker():
        check()


def _interrupt(signum: int, frame: object) -> None:
    global _pending
    # The workers of a process pool (`paper`, `sweep`) end their runs too, each with its
    # log finished: `timeout` and `docker stop` signal this process alone.
    for child in multiprocessing.active_children():
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, signum)
    if _running or _in_worker():
        _pending = signum  # for the run's loop, or the worker's next run
    else:
        raise Interrupted(signum)


def _install(handlers: dict[int, object]) -> dict[int, object]:
    """Install a handler per signal; return the previous ones."""
    previous = {}
    for signum, handler in handlers.items():
        before = signal.signal(signum, handler)
        previous[signum] = before if before is not None else signal.SIG_DFL
    return previous


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """`SIGNALS` interrupt the runs (and are passed on to the worker processes forked
    meanwhile). Nothing changes in another thread than the main
    one: Python runs signal handlers in the main thread only."""
    global _last, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _last = _pending = None
    previous = _install(dict.fromkeys(SIGNALS, _interrupt))
    try:
        yield
    finally:
        _install(previous)


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Hold `SIGNALS` while recorders write: a write cut in half leaves half a block (or
    half a record) in the log. A signal received meanwhile is raised again at the end,
    by its own handler."""
    if threading.current_thread() is not threading.main_thread():
        yield  # Python runs signal handlers in the main thread only
        return
    caught: list[int] = []
    previous = _install(dict.fromkeys(SIGNALS, lambda signum, frame: caught.append(signum)))
    try:
        yield
    finally:
        _install(previous)
    if caught:
        signal.raise_signal(caught[0])
