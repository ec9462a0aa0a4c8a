import math

import pandas as pd
import pytest

from tests.servo.conftest import SCENE
from wbvs_lightning.cli import main
from wbvs_lightning.experiments import bench_estimate
from wbvs_lightning.servo.episodes import save_episodes
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.sim.kinematics import PandaKinematics
from wbvs_lightning.sim.robot import RobotSceneConfig


def test_bench_estimate_scores_every_first_step_for_each_number_of_rolls(
    tmp_path, assets, checkpoint, capsys
):
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 2, SCENE, PandaKinematics()
    )
    path = tmp_path / "two.json"
    save_episodes(path, episodes, SCENE)
    out = tmp_path / "errors.csv"
    arguments = ["bench-estimate", "--ckpt", str(checkpoint), "--episodes", f"[{path}]"]
    main([*arguments, "--rolls", "[1, 2]", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "003_cracker_box" in printed and "median deg" in printed and "| all" in printed
    errors = pd.read_csv(out)
    assert sorted(zip(errors["episode"], errors["rolls"], strict=True)) == [
        (0, 1),
        (0, 2),
        (1, 1),
        (1, 2),
    ]
    assert errors["rotation_deg"].between(0, 180).all()
    assert all(math.isfinite(value) for value in errors["translation_m"])
    with pytest.raises(SystemExit):
        main([*arguments, "--rolls", "[0]"])
    mitsuba = tmp_path / "mitsuba.csv"
    main([*arguments, "--rolls", "[1]", "--world", "mitsuba", "--mitsuba.samples", "2"])
    main([*arguments, "--rolls", "[1]", "--world", "mitsuba", "--out", str(mitsuba)])
    in_mitsuba = pd.read_csv(mitsuba)
    assert (
        list(in_mitsuba["episode"]) == [0, 1] and in_mitsuba["rotation_deg"].between(0, 180).all()
    )


def test_bench_estimate_takes_the_start_image_at_the_look_size_or_the_cameras(
    tmp_path, assets, checkpoint, monkeypatch
):
    scene = RobotSceneConfig(image_size=96)  # above the tiny model's renders
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 1, scene, PandaKinematics()
    )
    path = tmp_path / "one.json"
    save_episodes(path, episodes, scene)
    seen: list[tuple[int, int]] = []
    make_controller = bench_estimate.make_controller

    def recording(*args, **kwargs):
        controller = make_controller(*args, **kwargs)
        command = controller.command

        def record(current, target):
            seen.append((current.rgb.shape[0], target.rgb.shape[0]))
            return command(current, target)

        controller.command = record
        return controller

    monkeypatch.setattr(bench_estimate, "make_controller", recording, raising=True)
    arguments = ["bench-estimate", "--ckpt", str(checkpoint), "--episodes", f"[{path}]"]
    main([*arguments, "--rolls", "[1]"])
    main([*arguments, "--rolls", "[1]", "--no_reduced_looks"])
    look = make_controller("ours", str(checkpoint)).look_size()
    assert look < 96 and seen == [(look, 96), (96, 96)]
