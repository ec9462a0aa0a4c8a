"""Files a command writes: a writability check before the work, and exclusive locks on what a
command writes into (a servo run's folder, a sweep's folder, a view bank): an advisory
``flock`` on a lock file that names its holder's pid. The kernel releases it when the holder
dies, even by ``kill -9``, so a stale lock is simply taken over."""

import fcntl
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


class LockedError(RuntimeError):
    """What a command would write into is held by another running process."""


@contextmanager
def exclusive_lock(
    path: Path, what: str, on_wait: Callable[[str], None] | None = None
) -> Iterator[None]:
    """Hold ``path`` (a lock file) while the block runs. If another process holds it: with
    ``on_wait`` (called with the holder's pid), wait for it; else raise ``LockedError``."""
    with open(path, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "another process"
            if on_wait is None:
                raise LockedError(
                    f"{what} is in use by process {holder}: wait for it to finish, or pass "
                    "another --out"
                ) from None
            on_wait(holder)
            fcntl.flock(lock, fcntl.LOCK_EX)
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        yield


def check_writable(directory: Path, key: str) -> None:
    """Fail early, naming ``key``, if ``directory`` cannot be created or written."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise PermissionError(
            f"{key}={str(directory)!r} is not a writable folder ({error.strerror}); point "
            f"{key} at a writable folder"
        ) from error
