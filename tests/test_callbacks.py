import math

import numpy as np
import pytest

from tests.test_cli import MAIN, TINY, run_args
from wbvs_lightning.callbacks import BaselineCurriculum
from wbvs_lightning.cli import lightning_cli


def test_schedule_values():
    curriculum = BaselineCurriculum(start_deg=30, end_deg=180, ramp_fraction=0.5)
    assert curriculum.max_angle(0, 100) == 30
    assert curriculum.max_angle(25, 100) == pytest.approx(105)
    assert curriculum.max_angle(80, 100) == 180
    with pytest.raises(ValueError, match="start_deg"):
        BaselineCurriculum(start_deg=0)


def test_curriculum_restricts_the_training_pairs(tmp_path):
    cli = lightning_cli(
        [
            "fit",
            "-c",
            MAIN,
            "-c",
            TINY,
            *run_args(tmp_path),
            "--data.pair.centering=false",
            "--model.init_args.transformer.init_args.free_centroid=true",
            "--data.mode=online",
            "--data.precompute_views=false",
            "--data.anchor_share=0",
            "--trainer.callbacks+=wbvs_lightning.callbacks.BaselineCurriculum",
            "--trainer.callbacks.start_deg=20",
            "--trainer.callbacks.end_deg=20",
            "--trainer.callbacks.every_n_steps=1",
        ]
    )
    train = cli.datamodule.dataset("train")
    assert train.pair.max_angle_deg == 20
    angles = [math.degrees(float(train[i]["angle"])) for i in range(6)]
    assert max(angles) <= 20
    val_angles = [math.degrees(float(p["angle"])) for p in cli.datamodule.dataset("val")]
    assert max(val_angles) > 20  # validation keeps its wide pairs


class _Trainer:
    """The parts of a trainer that ``HardObjectSampling`` reads."""

    def __init__(self, dataset, metrics):
        self.callback_metrics, self.global_step = metrics, 0
        self.datamodule = type(
            "DM", (), {"object_ids": ["can", "box"], "dataset": lambda self, split: dataset}
        )()


def test_hard_object_sampling_draws_the_worst_learnt_object_more():
    import numpy as np
    import torch

    from wbvs_lightning.callbacks import HardObjectSampling

    dataset = type("Dataset", (), {"object_weights": None})()
    module = type("Module", (), {"log_dict": lambda self, values: None})()
    sampling = HardObjectSampling(uniform_share=0.5, decay=0.5, every_n_steps=1)
    trainer = _Trainer(dataset, {})
    sampling.on_train_batch_end(trainer, module, None, None, 0)
    np.testing.assert_allclose(dataset.object_weights, [0.5, 0.5])  # nothing seen yet
    trainer.callback_metrics = {"train/equi/can": torch.tensor(3.0), "train/equi/box": 1.0}
    sampling.on_train_batch_end(trainer, module, None, None, 1)
    # 0.5 / 2 + 0.5 * [3, 1] / 4
    np.testing.assert_allclose(dataset.object_weights, [0.625, 0.375])
    trainer.callback_metrics = {"train/equi/can": 1.0}  # the box missing from this batch
    sampling.on_train_batch_end(trainer, module, None, None, 2)
    assert sampling.losses == {"can": 2.0, "box": 1.0}
    restored = HardObjectSampling()
    restored.load_state_dict(sampling.state_dict())
    assert restored.losses == sampling.losses
    for bad in (dict(uniform_share=2), dict(decay=1), dict(every_n_steps=0)):
        with pytest.raises(ValueError, match="HardObjectSampling"):
            HardObjectSampling(**bad)


def test_object_odds_change_which_objects_a_dataset_draws(tmp_path):
    from tests.data.test_datamodule import datamodule

    dataset = datamodule(tmp_path).dataset("train")
    uniform = [int(dataset[i]["object_index"]) for i in range(60)]
    dataset.object_weights = np.array([0.9, 0.1])
    skewed = [int(dataset[i]["object_index"]) for i in range(60)]
    assert abs(sum(uniform) - 30) < 12 and sum(skewed) < 15
