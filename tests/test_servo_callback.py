from tests.test_cli import fit


def test_servo_callback_logs_pcs_and_add(tmp_path):
    run = fit(
        tmp_path,
        "--trainer.max_steps=4",
        "--data.train_pairs=8",
        "--data.batch_size=4",  # two steps per epoch
        "--trainer.callbacks+=wbvs_lightning.callbacks.ServoEvalCallback",
        "--trainer.callbacks.max_episodes=1",
        "--trainer.callbacks.max_steps=1",
    )
    header = (run / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"val/pcs_0.03", "val/add"} <= set(header)
