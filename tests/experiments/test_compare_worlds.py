import cv2
import pytest

from tests.servo.conftest import SCENE
from wbvs_lightning.cli import main
from wbvs_lightning.servo.episodes import save_episodes
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.sim.kinematics import PandaKinematics


def test_compare_worlds_prints_their_agreement_and_writes_the_side_by_side_figure(
    tmp_path, assets, capsys
):
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 2, SCENE, PandaKinematics()
    )
    path = tmp_path / "two.json"
    save_episodes(path, episodes, SCENE)
    out = tmp_path / "worlds.png"
    arguments = ["compare-worlds", "--episodes", str(path), "--ids", "0", "1"]
    main([*arguments, "--mitsuba.samples", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    rows = [line for line in printed.splitlines() if "| 003_cracker_box" in line]
    assert len(rows) == 4  # a target and a start image of each episode
    ious = [float(row.split("|")[4]) for row in rows]
    assert min(ious) > 0.95  # the same geometry in both worlds
    figure = cv2.imread(str(out))
    assert figure.shape == (2 * 192, 4 * 192, 3)  # a row an episode, four tiles a row
    with pytest.raises(SystemExit):
        main(["compare-worlds", "--episodes", str(path), "--ids", "7"])
