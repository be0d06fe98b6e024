"""Interrupts that long runs cannot lose.

CasADi calls ``PyErr_CheckSignals`` inside IPOPT's callbacks, catches the KeyboardInterrupt the
default SIGINT handler raises there, stops the solver and carries on, so a Ctrl-C during
``identify`` used to be swallowed: the run went on, exited 0 and wrote other parameters for
the same seed. :func:`interrupt_guard` installs a SIGINT handler that also records the
interrupt; :func:`check_interrupt`, called after every solver call, raises it again. SIGTERM
raises ``SystemExit(143)``, so ``finally`` blocks (staging directories) run before the process
ends.
"""

from __future__ import annotations

import functools
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
T = TypeVar("T")

_interrupted = threading.Event()
_received: list[int] = []  # the signal that set _interrupted


def _raise(signum: int) -> None:
    if signum == signal.SIGTERM:
        raise SystemExit(128 + signal.SIGTERM)
    raise KeyboardInterrupt


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if not _interrupted.is_set():
        _received[:] = [signum]
        _interrupted.set()
    _raise(signum)


def check_interrupt() -> None:
    """Raise again a SIGINT (KeyboardInterrupt) or SIGTERM (SystemExit(143)) that arrived
    inside :func:`interrupt_guard`, even if a library caught the first one."""
    if _interrupted.is_set():
        _raise(_received[0] if _received else signal.SIGINT)


@contextmanager
def interrupt_guard() -> Iterator[None]:
    """Record SIGINT and SIGTERM for :func:`check_interrupt` while the block runs (main thread
    only; elsewhere, and nested, a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is _on_signal:  # nested
        yield
        return
    previous_term = signal.getsignal(signal.SIGTERM)
    _interrupted.clear()
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        yield
        check_interrupt()
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)
        _interrupted.clear()


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs, then raise the first that arrived as
    :func:`interrupt_guard` would (KeyboardInterrupt, SystemExit(143)); for a block that an
    interrupt would leave half done with no handle to undo it, such as a local Dask cluster's
    start (about a second). A signal that is ignored stays ignored; outside the main thread a
    no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        received.append(signum)

    previous = {}
    for number in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(number) is not signal.SIG_IGN:
            previous[int(number)] = signal.signal(number, hold)
    try:
        yield
    finally:
        for key, handler in previous.items():
            signal.signal(key, handler)
    if received:
        if previous.get(received[0]) is _on_signal and not _interrupted.is_set():
            _received[:] = [received[0]]
            _interrupted.set()
        _raise(received[0])


def guarded(function: Callable[P, T]) -> Callable[P, T]:
    """Run ``function`` inside :func:`interrupt_guard`."""

    @functools.wraps(function)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        with interrupt_guard():
            return function(*args, **kwargs)

    return wrapper
