import pytest

from tests.test_cli import ROOT, fit
from wbvs_lightning.callbacks.servo_eval import spread_over_objects
from wbvs_lightning.servo.episodes import load_episodes

SERVO_CALLBACK = [
    "--trainer.callbacks+=wbvs_lightning.callbacks.ServoEvalCallback",
    "--trainer.callbacks.max_episodes=1",
    "--trainer.callbacks.max_steps=1",
]


@pytest.mark.parametrize("episodes", ["ycb6.json", "ycb6_perturbed.json"])
def test_servo_callback_logs_pcs_and_add(tmp_path, episodes):
    run = fit(
        tmp_path,
        "--trainer.max_steps=4",
        "--data.train_pairs=8",
        "--data.batch_size=4",  # two steps per epoch
        *SERVO_CALLBACK,
        f"--trainer.callbacks.episodes={episodes}",
    )
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/pcs_0.03", "val/add"} <= set(header)


def test_servo_callback_runs_on_a_segmenters_masks(tmp_path, segmenter_checkpoint):
    run = fit(
        tmp_path,
        "--trainer.max_steps=2",
        "--data.train_pairs=8",
        "--data.batch_size=4",
        *SERVO_CALLBACK,
        "--trainer.callbacks.masks=predicted",
        f"--trainer.callbacks.segmenter={segmenter_checkpoint}",
    )
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/pcs_0.03", "val/add"} <= set(header)


def test_gpu_config_with_the_servo_callback_runs_on_cpu(tmp_path):
    """sweeps/gpu.yaml end to end at tiny sizes, its accelerator and precision overridden."""
    run = fit(
        tmp_path,
        "-c",
        str(ROOT / "sweeps" / "gpu.yaml"),
        "-c",
        str(ROOT / "tests" / "fixtures" / "tiny.yaml"),
        *[f"--trainer.{k}" for k in ("accelerator=cpu", "devices=1", "precision=32-true")],
        "--trainer.max_steps=2",
        "--trainer.max_epochs=1",
        "--trainer.val_check_interval=2",
        "--data.num_workers=0",
        "--data.train_pairs=8",
        "--data.batch_size=4",
        *SERVO_CALLBACK,
    )
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/pcs_0.03", "val/add", "val/rot_err_median"} <= set(header)


def test_callback_episodes_are_spread_over_the_objects():
    from wbvs_lightning.data.datamodule import DEFAULT_OBJECTS

    episodes, _ = load_episodes(ROOT / "wbvs_lightning/servo/episodes/ycb6.json", DEFAULT_OBJECTS)
    chosen = spread_over_objects(episodes, 8)
    assert len(chosen) == 8 and len({e.object_id for e in chosen[:6]}) == 6
    everything = spread_over_objects(episodes, 100)
    assert sorted(e.id for e in everything) == sorted(e.id for e in episodes)
