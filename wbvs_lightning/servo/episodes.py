"""Servo episodes: a start and a target wrist-camera pose per episode, both reachable, and
what the episode perturbs.

File format (JSON, ``format: wbvs-servo-episodes/1``, or ``/2`` when an episode carries a
``perturbation``)::

    {"format": "wbvs-servo-episodes/1",
     "scene": {"image_size": 384, "fov_deg": 45.0, "object_position": [0.55, 0.0]},
     "episodes": [{"id": 0, "object_id": "003_cracker_box",
                   "q_start": [7 joint angles, rad], "q_target": [7 joint angles, rad],
                   "T_world_cam_start": 4x4, "T_world_cam_target": 4x4}, ...]}

Poses are OpenCV wrist-camera poses in the robot base (= world) frame, metres; the object rests
unrotated on the table at ``object_position``. ``image_size`` and ``fov_deg`` are the one wrist
camera that every controller sees (``servo --image-size`` overrides the size);
``render_robot`` (default false) draws the arm in it. ``q_*`` are the joint angles that put
the camera there (checked against the poses on load). In format 2 an episode may carry
``"perturbation": {"kinds": [...], "seed": ..., "light": ..., "distractors": [...], "occluder":
..., "noise": ..., "intrinsics": ...}`` (``perturbations.Perturbation``: every drawn value, so the
file replays exactly); a file without perturbations is written as format 1. ``making``
writes them.
"""

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..geometry import geodesic_angle
from ..perturbations import Perturbation, PerturbationError, check_perturbation
from ..sim.assets import is_mesh_path
from ..sim.kinematics import lowest_hand_height
from ..sim.robot import RobotSceneConfig

FORMAT_V1 = "wbvs-servo-episodes/1"
FORMAT = "wbvs-servo-episodes/2"
PACKAGED = Path(__file__).with_name("episodes")


class EpisodeError(ValueError):
    """A malformed episodes file: the message names the episode and field."""


@dataclass
class Episode:
    id: int
    object_id: str
    q_start: list[float]
    q_target: list[float]
    T_world_cam_start: list[list[float]]
    T_world_cam_target: list[list[float]]
    perturbation: Perturbation | None = None

    @property
    def kinds(self) -> str:
        """Its perturbation kinds joined by ``+``, or ``none``."""
        return "+".join(self.perturbation.kinds if self.perturbation else ()) or "none"

    @property
    def baseline_deg(self) -> float:
        start, target = (
            torch.tensor(m)[:3, :3] for m in (self.T_world_cam_start, self.T_world_cam_target)
        )
        return math.degrees(float(geodesic_angle(start, target)))


def episodes_to_json(episodes: list[Episode], scene: RobotSceneConfig) -> dict:
    """The content of an episodes file (what ``load_episodes`` reads): format 1 when no
    episode is perturbed, else format 2."""
    perturbed = any(e.perturbation is not None for e in episodes)
    rows = []
    for episode in episodes:
        row = asdict(episode)
        row.pop("perturbation")
        if episode.perturbation is not None:
            row["perturbation"] = episode.perturbation.to_json()
        rows.append(row)
    return {"format": FORMAT if perturbed else FORMAT_V1, "scene": asdict(scene), "episodes": rows}


def save_episodes(path: Path, episodes: list[Episode], scene: RobotSceneConfig) -> None:
    """Write an episodes file (``load_episodes`` reads it) whole: into a temporary file beside
    it, renamed over ``path`` once written, so a reader never sees half a file. Every
    perturbation is checked as the loader checks it first."""
    for episode in episodes:  # what the loader would refuse is never written
        if episode.perturbation is not None:
            where = f"episode {episode.id}"
            try:
                check_perturbation(episode.perturbation, where)
            except PerturbationError as error:
                raise EpisodeError(str(error)) from None
            _check_distractors_beside(episode, scene.object_position, where)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        partial.write_text(json.dumps(episodes_to_json(episodes, scene), indent=1))
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def _finite_array(value, shape: tuple[int, ...]) -> np.ndarray | None:
    """``value`` as a finite float64 array of ``shape``, else ``None``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return array if array.shape == shape and np.isfinite(array).all() else None


def _check_transform(value, where: str) -> None:
    matrix = _finite_array(value, (4, 4))
    if matrix is None:
        raise EpisodeError(f"{where} must be a finite 4x4 matrix")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
        raise EpisodeError(f"{where} has no rotation in its top-left 3x3 block")
    if not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise EpisodeError(f"{where} must end with the row [0, 0, 0, 1]")


def _scene_config(fields: dict, path: Path) -> RobotSceneConfig:
    known = set(RobotSceneConfig.__dataclass_fields__)
    unknown = sorted(set(fields) - known)
    if unknown:
        raise EpisodeError(
            f"{path}: unknown scene key(s) {unknown}; a scene has only {sorted(known)}"
        )
    try:
        return RobotSceneConfig(
            **{**fields, "object_position": tuple(fields.get("object_position", (0.55, 0.0)))}
        )
    except (TypeError, ValueError) as error:
        raise EpisodeError(f"{path}: bad scene ({error})") from error


def check_joints(episodes: list[Episode], kinematics, tolerance_m: float = 1e-3) -> None:
    """``EpisodeError`` naming the first episode whose ``q_start`` / ``q_target`` lie outside
    the arm's joint limits or do not put the camera at the episode's pose (within
    ``tolerance_m`` for the position and 0.1 deg)."""
    for key in ("start", "target"):
        q = torch.tensor([getattr(e, f"q_{key}") for e in episodes], dtype=torch.float32)
        poses = torch.tensor([getattr(e, f"T_world_cam_{key}") for e in episodes])
        reached = kinematics.camera_pose(q)
        position = (reached[:, :3, 3] - poses[:, :3, 3]).norm(dim=-1)
        angle = torch.rad2deg(geodesic_angle(reached[:, :3, :3], poses[:, :3, :3]))
        inside = kinematics.within_limits(q)
        for index, episode in enumerate(episodes):
            if not inside[index] or position[index] > tolerance_m or angle[index] > 0.1:
                raise EpisodeError(
                    f"episode {episode.id}: q_{key} is outside the joint limits or does not put "
                    f"the camera at T_world_cam_{key} (off by {1000 * position[index]:.1f} mm, "
                    f"{angle[index]:.2f} deg); regenerate the file with make-episodes"
                )


def check_clearance(episodes: list[Episode], clearance_m: float | None) -> None:
    """``EpisodeError`` naming the first episode whose start or target camera puts the hand less
    than ``clearance_m`` above the table top (``sim.kinematics.lowest_hand_height``; the loop
    reaches no such pose); ``None``: no check."""
    if clearance_m is None:
        return
    for key in ("start", "target"):
        heights = lowest_hand_height(np.array([getattr(e, f"T_world_cam_{key}") for e in episodes]))
        for episode, height in zip(episodes, heights, strict=True):
            if height < clearance_m:
                raise EpisodeError(
                    f"episode {episode.id}: T_world_cam_{key} puts the hand {100 * height:.1f} cm "
                    f"above the table top, below the loop's table_clearance_m={clearance_m} m: "
                    "move that camera up, or lower --loop.table_clearance_m"
                )


def resolve_episodes_path(path: str | Path) -> Path:
    """The episodes file as given, else the packaged file of that name; ``EpisodeError`` when
    neither exists."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        raise EpisodeError(f"episodes file {path} is a directory: pass the .json file in it")
    packaged = PACKAGED / path.name
    if not packaged.is_file():
        shipped = sorted(p.name for p in PACKAGED.glob("*.json"))
        raise EpisodeError(f"episodes file {path} not found (packaged files: {shipped})")
    return packaged


def load_episodes(
    path: str | Path, known_objects: list[str] | None, objects: list[str] | None = None
) -> tuple[list[Episode], RobotSceneConfig]:
    """Read and check an episodes file, keeping only the episodes of ``objects`` when given;
    ``EpisodeError`` names what is wrong, before any episode runs. An ``object_id`` is one of
    ``known_objects`` (the packaged ids; ``None``: not checked here) or a mesh file's path."""
    path = resolve_episodes_path(path)
    content = _read_content(path)
    scene = _scene_config(content.get("scene", {}), path)
    episodes, seen = [], set()
    for index, raw in enumerate(content["episodes"]):
        if not isinstance(raw, dict):
            raise EpisodeError(f"{path.name} episode #{index} is not an object")
        if "id" in raw and (isinstance(raw["id"], bool) or not isinstance(raw["id"], int)):
            raise EpisodeError(
                f"{path.name} episode #{index}: the id must be an integer, not {raw['id']!r}"
            )
        where = f"{path.name} episode {raw.get('id', index)}"
        if raw.get("id") in seen:
            raise EpisodeError(f"{where}: the id is used twice; give every episode its own id")
        seen.add(raw.get("id"))
        episode = _episode(raw, where, content["format"], known_objects)
        _check_distractors_beside(episode, scene.object_position, where)
        episodes.append(episode)
    if not episodes:
        raise EpisodeError(f"{path} holds no episodes")
    if objects:
        episodes = [e for e in episodes if e.object_id in objects]
        if not episodes:
            raise EpisodeError(f"{path} has no episode of the objects {list(objects)}")
    return episodes, scene


def _read_content(path: Path) -> dict:
    """The file's JSON object, its format, scene and episodes list checked for their types."""
    try:
        content = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise EpisodeError(f"{path} is not JSON: {error}") from error
    if not isinstance(content, dict):
        raise EpisodeError(
            f"{path} holds a JSON {type(content).__name__}, not an episodes file (an object "
            "with 'format', 'scene' and 'episodes'; make one with make-episodes)"
        )
    if content.get("format") not in (FORMAT_V1, FORMAT):
        raise EpisodeError(f"{path}: 'format' must be {FORMAT_V1!r} or {FORMAT!r}")
    if not isinstance(content.get("scene", {}), dict):
        raise EpisodeError(f"{path}: 'scene' must be an object of scene settings")
    if not isinstance(content.get("episodes", []), list):
        raise EpisodeError(f"{path}: 'episodes' must be a list of episodes")
    return {**content, "episodes": content.get("episodes", [])}


EPISODE_KEYS = {"id", "object_id", "q_start", "q_target", "T_world_cam_start", "T_world_cam_target"}


def _episode(raw: dict, where: str, version: str, known_objects: list[str] | None) -> Episode:
    """One episode of a file of ``version``, every field checked."""

    def unknown(object_ids: list[str]) -> list[str]:
        """The ids neither in ``known_objects`` (when given) nor a mesh file's path."""
        if known_objects is None:
            return []
        return [o for o in object_ids if o not in known_objects and not is_mesh_path(o)]

    if missing := EPISODE_KEYS - set(raw):
        raise EpisodeError(f"{where}: missing {sorted(missing)}")
    if not isinstance(raw["object_id"], str) or not raw["object_id"]:
        raise EpisodeError(
            f"{where}: object_id={raw['object_id']!r} must be a YCB id or a mesh file's path"
        )
    if unknown([raw["object_id"]]):
        raise EpisodeError(f"{where}: unknown object {raw['object_id']!r}; known: {known_objects}")
    for key in ("q_start", "q_target"):
        if _finite_array(raw[key], (7,)) is None:
            raise EpisodeError(f"{where}: {key} must be 7 finite joint angles")
    for key in ("T_world_cam_start", "T_world_cam_target"):
        _check_transform(raw[key], f"{where}: {key}")
    perturbation = None
    if raw.get("perturbation") is not None:
        if version == FORMAT_V1:
            raise EpisodeError(f"{where}: a perturbation needs 'format': {FORMAT!r}")
        try:
            perturbation = Perturbation.from_json(raw["perturbation"], where)
        except PerturbationError as error:
            raise EpisodeError(str(error)) from None
        if strange := unknown([d.object_id for d in perturbation.distractors]):
            raise EpisodeError(f"{where}: unknown distractor(s) {strange}; known: {known_objects}")
    fields = {k: raw[k] for k in Episode.__dataclass_fields__ if k != "perturbation"}
    return Episode(**fields, perturbation=perturbation)


ON_TARGET_M = 0.01  # a distractor's frame this near the target's stands on it


def _check_distractors_beside(episode: Episode, object_position, where: str) -> None:
    """``EpisodeError`` for a distractor that is the target object or stands on it."""
    for index, distractor in enumerate(
        episode.perturbation.distractors if episode.perturbation else ()
    ):
        if distractor.object_id == episode.object_id:
            raise EpisodeError(
                f"{where}: distractor {index} is the target object {episode.object_id!r}: "
                "choose another object"
            )
        if math.dist(distractor.position, object_position) < ON_TARGET_M:
            raise EpisodeError(
                f"{where}: distractor {index} at {list(distractor.position)} stands on the "
                f"target (at {list(object_position)}): move it beside the target"
            )


def first_per_object(episodes: list[Episode], count: int) -> list[Episode]:
    """The first ``count`` episodes of each object, in the file's order."""
    taken: dict[str, int] = {}
    chosen = []
    for episode in episodes:
        if taken.get(episode.object_id, 0) < count:
            taken[episode.object_id] = taken.get(episode.object_id, 0) + 1
            chosen.append(episode)
    return chosen
