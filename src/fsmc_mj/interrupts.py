"""Signals that interrupt runs: SIGINT (Ctrl-C), SIGTERM and SIGHUP.

``kill``, ``timeout``, CI cancellation and ``docker stop`` send SIGTERM; a closed
terminal sends SIGHUP. Under `handled` (the CLI runs every command in it) each raises
`Interrupted`, a `KeyboardInterrupt`, where Ctrl-C raises one: the loops of
`fsmc_mj.sim` and `fsmc_mj.batch` end their runs ``interrupted`` with the signal in the
reason (`reason`), the logs are finished under their final names, and the command exits
with 128 + the signal's number (130, 143, 129). Recorders write inside `held`, so that
no signal cuts a block of a log in half.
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

#: Runs in progress in this process (`running`): a worker process with none is idle.
_running = 0


class Interrupted(KeyboardInterrupt):
    """One of `SIGNALS` received under `handled`."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def signal_of(exc: BaseException) -> int:
    """The signal behind an interruption: ``exc``'s, SIGINT for a plain Ctrl-C."""
    return getattr(exc, "signum", signal.SIGINT)


def reason(exc: KeyboardInterrupt) -> str:
    """The status reason of a run that ``exc`` interrupted."""
    return SIGNALS[signal_of(exc)]


def signal_for(status_reason: str) -> int:
    """The signal that gave an ``interrupted`` run this reason (`reason`)."""
    return next((s for s, text in SIGNALS.items() if text == status_reason), signal.SIGINT)


@contextlib.contextmanager
def running() -> Iterator[None]:
    """Mark a run in progress: an idle worker process exits at a signal instead."""
    global _running
    _running += 1
    try:
        yield
    finally:
        _running -= 1


def _interrupt(signum: int, frame: object) -> None:
    if multiprocessing.parent_process() is not None and not _running:
        os._exit(128 + signum)  # an idle pool worker: nothing of its own to finish
    # The workers of a process pool (`paper`, `sweep`) end their runs too, each with its
    # log finished: `timeout` and `docker stop` signal this process alone.
    for child in multiprocessing.active_children():
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.pid, signum)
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
    """Each of `SIGNALS` raises `Interrupted` (and is passed on to the worker processes
    forked meanwhile, whose idle ones exit). Nothing changes in another thread than the
    main one: Python runs signal handlers in the main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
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
