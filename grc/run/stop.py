"""Cooperative stopping: Ctrl-C asks the execution loop to stop at the next state.

A ``KeyboardInterrupt`` raised wherever Python happens to be can land inside a
finalizer (pymunk frees its bodies from one), where it is printed and swallowed, and
the run goes on. So the command line installs ``on_sigint``: the first Ctrl-C only
sets a flag, which the executor checks between states and turns into a
``KeyboardInterrupt`` there; a second Ctrl-C interrupts at once.

A terminal's Ctrl-C goes to every process of the group, pool workers too, and a worker
still starting (importing grc, before ``install`` runs) would die of it with a
traceback, breaking the pool ("a worker process died"). So workers are started with
SIGINT blocked (``held``: the mask is inherited through fork and exec) and unblock it
once ``install`` has run: a Ctrl-C that came meanwhile is delivered then, as a stop.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import Iterator

_requested = False


def requested() -> bool:
    """Whether a stop was asked for (and not cleared)."""
    return _requested


def request() -> None:
    global _requested
    _requested = True


def clear() -> None:
    global _requested
    _requested = False


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a stop was asked for: call at safe points."""
    if _requested:
        raise KeyboardInterrupt


def _handler(signum, frame) -> None:
    if _requested:
        raise KeyboardInterrupt
    request()


def _request_only(signum, frame) -> None:
    request()


def install() -> None:
    """Make SIGINT request a stop (for worker processes: ``ProcessPoolExecutor(initializer=install)``),
    and let through a SIGINT held back while the worker started (``held``).

    In a worker every Ctrl-C only requests the stop, the second too: raised wherever the
    worker is (unpickling its next task), it killed the worker with a traceback, broke
    the pool, and the pool's manager thread died on it (CPython 3.11 sets an exception on
    a cancelled future), leaving the other worker waiting for work forever and
    ``grc sweep`` hung at exit. The parent's second Ctrl-C interrupts the parent, and its
    workers go with it (``grc.run.workers.close``)."""
    clear()
    signal.signal(signal.SIGINT, _request_only)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Within the block SIGINT waits (blocked in this thread, delivered at the end): for
    starting worker processes, which inherit the block and lift it in ``install``."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextlib.contextmanager
def on_sigint() -> Iterator[None]:
    """Within the block, the first SIGINT (or SIGTERM: a scheduler or ``kill`` stopping
    the run) requests a stop and the second interrupts, so the experiment folder is
    closed (provenance written, lock released) either way; a second Ctrl-C that lands
    in a C callback or a finalizer, where it cannot propagate, is not printed (the stop
    stays requested: ``_quiet_interrupts``)."""
    previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    hook = sys.unraisablehook
    sys.unraisablehook = _quiet_interrupts(hook)
    clear()
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        sys.unraisablehook = hook
        clear()


def _quiet_interrupts(hook):
    """``sys.unraisablehook`` that drops a ``KeyboardInterrupt`` (keeping the stop it asks
    for) and passes anything else to ``hook``.

    The second Ctrl-C raises wherever Python is; inside a C callback (pymunk's cffi
    callbacks, a ctypes or numba cfunc callback) or a finalizer it cannot propagate, and
    Python printed "Exception ignored in: ... KeyboardInterrupt" and went on. The stop it
    asked for stays requested, so ``check`` raises it at the next state.
    """

    def quiet(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            request()
            return
        hook(unraisable)

    return quiet
