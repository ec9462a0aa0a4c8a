import pytest

from wbvs_lightning.data import workers as workers_module


@pytest.fixture
def worker_counts(monkeypatch):
    """``watch(module, chunk, images_per_worker)``: small tasks so that a tiny bank is shared by
    several processes, and the list of worker counts ``module.map_with_renderer`` is called with."""

    def watch(module, chunk: int, images_per_worker: int) -> list[int]:
        monkeypatch.setattr(workers_module, "CHUNK", chunk)
        monkeypatch.setattr(workers_module, "IMAGES_PER_WORKER", images_per_worker)
        counts = []
        original = module.map_with_renderer

        def counted(function, renderer, tasks, workers):
            counts.append(workers)
            return original(function, renderer, tasks, workers)

        monkeypatch.setattr(module, "map_with_renderer", counted)
        return counts

    return watch
