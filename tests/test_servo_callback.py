from tests.test_cli import MAIN, TINY, run_args
from wbvs_lightning.cli import lightning_cli


def test_servo_callback_logs_pcs_and_add(tmp_path):
    lightning_cli(
        [
            "fit",
            "-c",
            MAIN,
            "-c",
            TINY,
            *run_args(tmp_path),
            "--trainer.max_steps=4",
            "--data.train_pairs=8",
            "--data.batch_size=4",  # two steps per epoch
            "--trainer.callbacks+=wbvs_lightning.callbacks.ServoEvalCallback",
            "--trainer.callbacks.max_episodes=1",
            "--trainer.callbacks.max_steps=1",
        ]
    )
    run = next((tmp_path / "runs").glob("*/version_0"))
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/pcs_0.03", "val/add"} <= set(header)
