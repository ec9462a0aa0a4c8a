"""Rendering in worker processes: each builds its renderer's SAPIEN scene once, and the results
come back in the order of the tasks."""

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

Task = TypeVar("Task")
Result = TypeVar("Result")

CHUNK = 32  # images a worker renders per task
IMAGES_PER_WORKER = 512


def index_chunks(count: int) -> list[range]:
    """``range(count)`` cut into consecutive tasks of ``CHUNK`` indices (the last one shorter)."""
    return [range(start, min(start + CHUNK, count)) for start in range(0, count, CHUNK)]


def useful_workers(workers: int, images: int) -> int:
    """At most one process per ``IMAGES_PER_WORKER`` images: a process costs its start and its
    SAPIEN scene (about 10 s with lavapipe, the time of 300 small renders) before it renders."""
    return max(1, min(workers, images // IMAGES_PER_WORKER))


# a worker process's copy of the renderer it was started with
_WORKER: dict[str, Any] = {}


def _start_worker(renderer: Any) -> None:
    _WORKER["renderer"] = renderer


def _run_in_worker(call: tuple[Callable[[Any, Any], Any], Any]) -> Any:
    function, task = call
    return function(_WORKER["renderer"], task)


def map_with_renderer(
    function: Callable[[Any, Task], Result],
    renderer: Any,
    tasks: Sequence[Task],
    workers: int,
) -> Iterator[Result]:
    """``function(renderer, task)`` for every task, in order: in this process when ``workers``
    (at most one per task) is 1, else in that many processes started with ``spawn`` (SAPIEN
    does not survive a fork), each holding its own unpickled copy of ``renderer``.
    ``function`` must be a module-level function (or a ``functools.partial`` of one)."""
    workers = min(workers, len(tasks))
    if workers <= 1:
        for task in tasks:
            yield function(renderer, task)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers, _start_worker, (renderer,)) as pool:
        yield from pool.imap(_run_in_worker, [(function, task) for task in tasks])
