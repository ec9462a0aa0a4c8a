import pytest

from wbvs_lightning.servo.episodes import save_episodes
from wbvs_lightning.servo.making import generate_episodes
from wbvs_lightning.sim.kinematics import PandaKinematics
from wbvs_lightning.sim.robot import RobotSceneConfig

SCENE = RobotSceneConfig(image_size=64)


@pytest.fixture(scope="module")
def kinematics():
    return PandaKinematics()


@pytest.fixture(scope="module")
def base_file(tmp_path_factory, assets, kinematics):
    """Two reachable episodes of the cracker box, on a 64 px wrist camera."""
    episodes = generate_episodes(
        ["003_cracker_box"], {"003_cracker_box": assets[0].center}, 2, SCENE, kinematics
    )
    path = tmp_path_factory.mktemp("episodes") / "base.json"
    save_episodes(path, episodes, SCENE)
    return path
