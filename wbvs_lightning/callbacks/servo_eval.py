"""Closed-loop servo evaluation during ``fit``: PCS and ADD on a small episode set."""

import lightning as L
import numpy as np
from lightning.pytorch.utilities import rank_zero_warn

from ..servo.controllers import LearnedController
from ..servo.episodes import load_episodes
from ..servo.loop import LoopConfig, PredictedMasks, run_episode
from ..servo.metrics import pcs
from ..sim.assets import available_objects, resolve_asset_root
from ..sim.kinematics import PandaKinematics
from ..sim.robot import PandaScene


def spread_over_objects(episodes: list, count: int) -> list:
    """The first ``count`` episodes taken in turn from each object (in file order)."""
    by_object: dict[str, list] = {}
    for episode in episodes:
        by_object.setdefault(episode.object_id, []).append(episode)
    queues = list(by_object.values())
    chosen: list = []
    while len(chosen) < count and any(queues):
        for queue in queues:
            if queue and len(chosen) < count:
                chosen.append(queue.pop(0))
    return chosen


class ServoEvalCallback(L.Callback):
    """Every ``every_n_epochs`` training epochs, servo the model being trained (as the ``ours``
    or ``rpr`` controller, no fine stage) through ``max_episodes`` episodes of ``episodes``,
    spread over the objects the data trains on, with the episodes file's wrist camera, and log
    ``val/pcs_0.03`` and ``val/add`` (mean ADD, metres). ``masks`` and ``segmenter`` as the
    ``servo`` tool's: the simulator's masks, or a segmenter's."""

    def __init__(
        self,
        episodes: str = "ycb6.json",
        every_n_epochs: int = 1,
        max_episodes: int = 6,
        max_steps: int = 5,
        eps: float = 0.03,
        masks: str = "simulator",
        segmenter: str | None = None,
    ) -> None:
        if every_n_epochs < 1 or max_episodes < 1:
            raise ValueError("ServoEvalCallback needs every_n_epochs >= 1 and max_episodes >= 1")
        self.episodes_file, self.every_n_epochs = episodes, every_n_epochs
        self.max_episodes, self.max_steps, self.eps = max_episodes, max_steps, eps
        self.masks = PredictedMasks.of(masks, segmenter)
        self._setup = None

    def _prepare(self, datamodule):
        root = resolve_asset_root(datamodule.hparams.asset_root)
        episodes, scene = load_episodes(
            self.episodes_file, available_objects(root), datamodule.object_ids
        )
        assets = {a.object_id: a for a in datamodule.assets}
        chosen = spread_over_objects(episodes, self.max_episodes)
        if self.masks is not None:
            self.masks.predictor.check_objects(datamodule.object_ids, "the objects trained on")
        scenes = {
            o: PandaScene(assets[o], scene, asset_root=root) for o in {e.object_id for e in chosen}
        }
        return chosen, scenes, assets, PandaKinematics(), LoopConfig(max_steps=self.max_steps)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module) -> None:
        if (trainer.current_epoch + 1) % self.every_n_epochs or trainer.sanity_checking:
            return

        datamodule = trainer.datamodule
        if not datamodule.assets:
            if self._setup is None:
                rank_zero_warn("ServoEvalCallback skipped: folder views have no mesh to servo on")
                self._setup = ()
            return
        if self._setup is None:
            self._setup = self._prepare(datamodule)
        episodes, scenes, assets, kinematics, loop = self._setup
        was_training = pl_module.training
        controller = LearnedController(pl_module, datamodule.render, datamodule.pair, "training")
        adds = [
            run_episode(
                e,
                assets[e.object_id],
                scenes[e.object_id],
                kinematics,
                controller,
                loop,
                self.masks,
            ).add
            for e in episodes
        ]
        pl_module.train(was_training)
        pl_module.log_dict(
            {
                f"val/pcs_{self.eps}": float(pcs(np.array(adds), self.eps)),
                "val/add": float(np.mean(adds)),
            }
        )
