import pandas as pd
import pytest

from tests.servo.conftest import SCENE
from wbvs_lightning.cli import main
from wbvs_lightning.servo.api import STATUSES
from wbvs_lightning.servo.episodes import save_episodes
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.sim.kinematics import PandaKinematics


def test_bench_free_camera_servos_mitsubas_camera_and_scores_every_episode(
    tmp_path, assets, checkpoint, learnt_segmenter, capsys
):
    pytest.importorskip("mitsuba")
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 2, SCENE, PandaKinematics()
    )
    path = tmp_path / "two.json"
    save_episodes(path, episodes, SCENE)
    out = tmp_path / "free.csv"
    arguments = ["bench-free-camera", "--ckpt", str(checkpoint), "--episodes", str(path)]
    arguments += ["--mitsuba.samples", "1", "--max_steps", "3"]
    main([*arguments, "--out", str(out)])
    printed = capsys.readouterr().out
    assert "| overall" in printed and "false converged" in printed
    results = pd.read_csv(out)
    assert list(results["episode"]) == [0, 1]
    assert set(results["status"]) <= {*STATUSES, "max_steps"}
    assert results["steps"].between(0, 3).all()
    assert results["rotation_deg"].between(0, 180).all()
    # a converged end is false only when it lies far from the target
    far = (results["rotation_deg"] > 5) | (results["translation_m"] > 0.02)
    assert (results["false_converged"] == (far & (results["status"] == "converged"))).all()
    main([*arguments, "--segmenter", str(learnt_segmenter), "--per_object", "1"])
    assert capsys.readouterr().out.count("003_cracker_box") == 1
    for bad in (["--max_steps", "0"], ["--per_object", "0"]):
        with pytest.raises(SystemExit):
            main([*arguments, *bad])
