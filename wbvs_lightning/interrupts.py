"""Ctrl-C while the native libraries load (standard library only, so that ``__main__`` can
ask before anything heavy is imported)."""

import importlib
import signal
import threading
from types import ModuleType


def interrupted_import(error: BaseException) -> bool:
    """Whether Ctrl-C hit a native library as it loaded: its module init fails with an
    ``ImportError`` ("initialization failed") raised from the ``KeyboardInterrupt``."""
    cause = error.__cause__ or error.__context__
    return isinstance(error, ImportError) and isinstance(cause, KeyboardInterrupt)


def import_holding_interrupts(name: str) -> ModuleType:
    """``importlib.import_module(name)`` with a Ctrl-C held until the import has ended, then
    delivered to the handler that was in place.

    For libraries whose optional imports catch every exception: trimesh's ``except
    BaseException`` would swallow the ``KeyboardInterrupt`` and leave the library it was
    loading (networkx) half-imported, so that a later import of it fails with an unrelated
    ``AttributeError`` instead of the run exiting 130."""
    if threading.current_thread() is not threading.main_thread():
        return importlib.import_module(name)
    held: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, _frame: held.append(number))
    try:
        return importlib.import_module(name)
    finally:
        signal.signal(signal.SIGINT, previous)
        if held and previous is not signal.SIG_IGN:
            signal.raise_signal(signal.SIGINT)
