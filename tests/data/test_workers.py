import os

import pytest

from wbvs_lightning.data import workers


def _pid_and_square(renderer: dict, task: int) -> tuple[int, int, str]:
    return os.getpid(), task * task, renderer["name"]


def test_results_come_back_in_task_order_from_the_worker_processes():
    results = list(workers.map_with_renderer(_pid_and_square, {"name": "r"}, range(6), 2))
    assert [square for _, square, _ in results] == [0, 1, 4, 9, 16, 25]
    assert {name for *_, name in results} == {"r"}  # each worker holds a copy of the renderer
    assert os.getpid() not in {pid for pid, *_ in results}


def test_one_worker_or_one_task_runs_here():
    for count, tasks in [(1, range(3)), (4, range(1))]:
        results = list(workers.map_with_renderer(_pid_and_square, {"name": "r"}, tasks, count))
        assert {pid for pid, *_ in results} == {os.getpid()}


@pytest.mark.parametrize(
    ("images", "expected"), [(1, 1), (512, 1), (1023, 1), (1024, 2), (10**5, 2)]
)
def test_no_more_workers_than_the_images_pay_for(images, expected):
    assert workers.IMAGES_PER_WORKER == 512
    assert workers.useful_workers(2, images) == expected


def test_index_chunks_cover_every_index_once_in_order():
    chunks = workers.index_chunks(2 * workers.CHUNK + 5)
    assert [len(chunk) for chunk in chunks] == [workers.CHUNK, workers.CHUNK, 5]
    assert [i for chunk in chunks for i in chunk] == list(range(2 * workers.CHUNK + 5))
