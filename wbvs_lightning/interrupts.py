"""Ctrl-C while the native libraries load (standard library only, so that ``__main__`` can
ask before anything heavy is imported)."""

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


def interrupted_import(error: BaseException) -> bool:
    """Whether Ctrl-C hit a native library as it loaded: its module init fails with an
    ``ImportError`` ("initialization failed") raised from the ``KeyboardInterrupt``."""
    cause = error.__cause__ or error.__context__
    return isinstance(error, ImportError) and isinstance(cause, KeyboardInterrupt)


@contextmanager
def interrupts_held() -> Iterator[None]:
    """A Ctrl-C inside the block held until it ends, then delivered to the handler that was
    in place.

    For code that imports libraries whose optional imports catch every exception: trimesh's
    ``except BaseException`` would swallow the ``KeyboardInterrupt`` and leave the library
    it was loading (networkx) half-imported, so that a later import of it fails with an
    unrelated ``AttributeError`` instead of the run exiting 130. Libraries that catch an
    ``ImportError`` around an optional import do the same to a native module whose init the
    Ctrl-C broke (its next import: pybind11's "type ... is already registered")."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, _frame: held.append(number))
    previous = signal.default_int_handler if previous is None else previous  # set outside Python
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if held and previous is not signal.SIG_IGN:
            signal.raise_signal(signal.SIGINT)
