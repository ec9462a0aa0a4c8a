"""The episodes format under mutation: a hand-edited file either loads whole and stages its
episode, or is refused by one ``ValueError`` that names the field."""

import copy
import functools
import json
import math
import os
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from wbvs_lightning.servo.episodes import check_joints, load_episodes
from wbvs_lightning.sim.assets import available_objects, load_objects, resolve_asset_root
from wbvs_lightning.sim.kinematics import PandaKinematics
from wbvs_lightning.sim.robot import PandaScene, RobotSceneConfig

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = json.loads((ROOT / "wbvs_lightning/servo/episodes/ycb6_perturbed.json").read_text())
EPISODE = 5  # the master chef can with every kind of perturbation


def leaf_paths(value, prefix=()) -> list[tuple]:
    """Every path to a value inside ``value`` (dict keys and list indices), nodes included."""
    paths = [prefix] if prefix else []
    if isinstance(value, dict | list):
        for key, child in value.items() if isinstance(value, dict) else enumerate(value):
            paths += leaf_paths(child, (*prefix, key))
    return paths


PATHS = leaf_paths(SHIPPED["episodes"][EPISODE])
ODD_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.floats(-2, 2), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
SCALES = st.sampled_from([-1.0, 0.0, 1e-9, 0.5, 0.99, 1.01, 2.0, 1e3, 1e9, math.inf, math.nan])


def mutated(episode: dict, path: tuple, operation: str, value, scale: float) -> dict:
    episode = copy.deepcopy(episode)
    *parents, last = path
    holder = functools.reduce(lambda node, key: node[key], parents, episode)
    if operation == "drop":
        del holder[last]
    elif operation == "retype":
        holder[last] = value
    elif operation == "rescale":
        old = holder[last]
        if isinstance(old, int | float) and not isinstance(old, bool):
            holder[last] = type(old)(old * scale) if math.isfinite(old * scale) else old * scale
    elif isinstance(holder, list):  # duplicate: an entry of a list twice
        holder.append(copy.deepcopy(holder[last]))
    else:
        holder[last] = [copy.deepcopy(holder[last])] * 2
    return episode


def field_words(path: tuple) -> list[str]:
    """What a refusal of a change at ``path`` may name: its innermost key, or the distractors."""
    keys = [k for k in path if isinstance(k, str)]
    words = [keys[-1] if keys else "episode"]
    if "distractors" in path:
        words.append("distractor")
    if keys and keys[-1] == "object_id":
        words.append("object")
    return words


@functools.cache
def scene() -> PandaScene:
    (asset,) = load_objects([SHIPPED["episodes"][EPISODE]["object_id"]])
    return PandaScene(asset, RobotSceneConfig(image_size=32, object_position=(0.55, 0.0)))


@functools.cache
def kinematics() -> PandaKinematics:
    return PandaKinematics()


@settings(
    max_examples=int(os.environ.get("WBVS_MUTANTS", 500)),
    deadline=None,
    derandomize=not os.environ.get("WBVS_MUTANTS"),  # CI sees the 500 mutants checked here
    suppress_health_check=list(HealthCheck),
)
@given(
    path=st.sampled_from(PATHS),
    operation=st.sampled_from(["drop", "retype", "rescale", "duplicate"]),
    value=ODD_VALUES,
    scale=SCALES,
)
def test_a_mutated_episode_loads_and_stages_or_is_refused_naming_its_field(
    tmp_path_factory, path, operation, value, scale
):
    episode = mutated(SHIPPED["episodes"][EPISODE], path, operation, value, scale)
    content = {**SHIPPED, "episodes": [episode]}
    file = tmp_path_factory.mktemp("mutant") / "e.json"
    file.write_text(json.dumps(content))
    try:
        episodes, _ = load_episodes(file, available_objects(resolve_asset_root(None)))
        check_joints(episodes, kinematics())
    except ValueError as error:
        message = str(error)
        assert "\n" not in message
        assert any(word in message for word in field_words(path)), (path, operation, message)
        event("refused")
        return
    event("loaded and staged")
    (episode,) = episodes
    scene().stage(episode.perturbation)
    view = scene().render(np.asarray(episode.q_start), 0)
    assert view.rgb.shape == (32, 32, 3) and np.isfinite(view.depth).all()
