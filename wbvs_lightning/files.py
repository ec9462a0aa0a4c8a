"""Files a command reads or writes: a fit's checkpoint, read with a message that says what is
wrong with it; a writability check before the work; and exclusive locks on what a command
writes into (a servo run's folder, a sweep's folder, a view bank): an advisory ``flock`` on a
lock file that names its holder's pid. The kernel releases it when the holder dies, even by
``kill -9``, so a stale lock is simply taken over."""

import fcntl
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import torch


class RunError(ValueError):
    """A checkpoint that cannot be loaded as a run of this project."""


def read_checkpoint(checkpoint: Path) -> dict:
    """A checkpoint file's content (``weights_only``: a crafted file runs no code); ``RunError``
    saying why a path is not one (missing, a directory, empty, unreadable)."""
    if checkpoint.is_dir():
        raise RunError(
            f"checkpoint {checkpoint} is a directory: pass a .ckpt file in it "
            "(e.g. checkpoints/last.ckpt)"
        )
    if not checkpoint.is_file():
        raise RunError(f"checkpoint {checkpoint} not found (pass a .ckpt file written by fit)")
    if checkpoint.stat().st_size == 0:
        raise RunError(
            f"checkpoint {checkpoint} is empty (0 bytes; a run stopped while saving it?): "
            "pass another checkpoint"
        )
    try:
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a truncated or foreign file
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise RunError(f"{checkpoint} is not a readable checkpoint ({reason})") from None
    if not isinstance(state, dict):
        raise RunError(f"{checkpoint} is not a checkpoint of a wbvs_lightning fit run")
    return state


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
