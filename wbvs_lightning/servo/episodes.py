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
..., "noise": ..., "intrinsics": ...}`` (``sim.world.Perturbation``: every drawn value, so the
file replays exactly); a file without perturbations is written as format 1.

Two protocols place the cameras: ``hemisphere`` (the Table I protocol: radius 0.4-0.5 m about
the object, elevation over 20 deg, any roll, start-to-target rotation spread over
``baseline_deg``) and ``cns`` (CNS's benchmark: radius 0.5-0.9 m, elevation 70-90 deg, roll
within +-15 deg, rotation 3-180 deg with median 66; ``CNS_POSITION`` brings the object nearer
the robot, whose wrist reaches few of the 0.8-0.9 m poses; only reachable poses are kept).
"""

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..geometry import geodesic_angle, sample_camera_poses, sample_tabletop_poses
from ..sim.assets import ObjectAsset, is_mesh_path
from ..sim.robot import PandaKinematics, PandaScene, RobotSceneConfig
from ..sim.world import (
    DEFAULT_RANGES,
    PERTURBATION_KINDS,
    DrawRanges,
    Perturbation,
    PerturbationError,
    draw_perturbation,
    footprint,
)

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


BASELINE_DEG = (30.0, 150.0)  # start-to-target rotation of a generated episode
CANDIDATES = 96  # camera poses tried per object
MAX_PER_OBJECT = 500
PROTOCOLS = ("hemisphere", "cns")
HEMISPHERE_RADIUS_M = (0.4, 0.5)
CNS_RADIUS_M = (0.5, 0.9)
CNS_ELEVATION_DEG = (70.0, 90.0)
CNS_ROLL_DEG = 15.0
CNS_BASELINE_DEG = (3.0, 180.0)
CNS_MEDIAN_DEG = 66.0
CNS_POSITION = (0.4, 0.0)  # the object's place on the table for the cns protocol
MIN_TARGET_VISIBLE = 0.7  # share of the target object's mask left visible by distractors
MIN_START_VISIBLE = 0.5
PERTURBATION_TRIES = 30


def default_baseline(protocol: str) -> tuple[float, float]:
    return CNS_BASELINE_DEG if protocol == "cns" else BASELINE_DEG


def check_generation(
    per_object: int,
    baseline_deg: tuple[float, float],
    candidates: int,
    protocol: str = "hemisphere",
    perturb: tuple[str, ...] = (),
) -> None:
    """``EpisodeError`` for settings that cannot make a file, before anything is solved."""
    low, high = baseline_deg
    if not 1 <= per_object <= MAX_PER_OBJECT:
        raise EpisodeError(f"per_object={per_object} must lie in 1..{MAX_PER_OBJECT}")
    if not 0 <= low < high <= 180:
        raise EpisodeError(
            f"baseline_deg=({low:g}, {high:g}) must be LOW HIGH with 0 <= LOW < HIGH <= 180"
        )
    if candidates < 2:
        raise EpisodeError(f"candidates={candidates} must be at least 2 (the default: 96)")
    if protocol not in PROTOCOLS:
        raise EpisodeError(f"protocol={protocol!r} must be one of {', '.join(PROTOCOLS)}")
    if unknown := [kind for kind in perturb if kind not in PERTURBATION_KINDS]:
        raise EpisodeError(
            f"perturb={','.join(perturb)}: {unknown} unknown; kinds: {','.join(PERTURBATION_KINDS)}"
        )


def wanted_baselines(protocol: str, per_object: int, baseline_deg: tuple[float, float]):
    """The start-to-target rotations (deg) an object's episodes aim at: spread uniformly over
    ``baseline_deg``, or for ``cns`` half from the low end up to ``CNS_MEDIAN_DEG`` and half
    from there to the high end, so that their median is CNS's."""
    low, high = baseline_deg
    if protocol != "cns" or not low < CNS_MEDIAN_DEG < high or per_object < 2:
        return np.linspace(low, high, per_object)
    below = per_object - per_object // 2
    return np.concatenate(
        [
            np.linspace(low, CNS_MEDIAN_DEG, below),
            np.linspace(CNS_MEDIAN_DEG, high, per_object // 2 + (below > per_object // 2))[
                (below > per_object // 2) :
            ],
        ]
    )


def _candidate_poses(protocol: str, center: torch.Tensor, candidates: int, generator, radius):
    if protocol == "cns":
        return sample_tabletop_poses(
            candidates,
            center,
            radius or CNS_RADIUS_M,
            tuple(math.radians(a) for a in CNS_ELEVATION_DEG),
            (-math.radians(CNS_ROLL_DEG), math.radians(CNS_ROLL_DEG)),
            generator,
        )
    return sample_camera_poses(
        candidates, center, radius or HEMISPHERE_RADIUS_M, 0.0, math.radians(20), generator
    )


def generate_episodes(
    object_ids: list[str],
    object_centers: dict[str, np.ndarray],
    per_object: int,
    scene: RobotSceneConfig,
    kinematics: PandaKinematics,
    seed: int = 0,
    radius_range: tuple[float, float] | None = None,
    baseline_deg: tuple[float, float] = BASELINE_DEG,
    candidates: int = CANDIDATES,
    protocol: str = "hemisphere",
) -> list[Episode]:
    """``per_object`` episodes per object: camera poses drawn by ``protocol`` around the
    object (``hemisphere``: looking at its centre, roll uniform; ``cns``: CNS's sphere), kept
    if IK reaches them, paired so that the start-to-target rotation lies in ``baseline_deg``
    (at ``wanted_baselines``, within 10 deg of each). No start/target pair is used twice."""
    check_generation(per_object, baseline_deg, candidates, protocol)
    generator = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    episodes: list[Episode] = []
    for object_id in tqdm(object_ids, desc="episodes per object", disable=None):
        center = torch.tensor([*scene.object_position, 0.0]) + torch.from_numpy(
            object_centers[object_id]
        )
        poses = _candidate_poses(protocol, center, candidates, generator, radius_range)
        solution = kinematics.solve_camera(poses)
        reachable = torch.nonzero(solution.success).flatten().tolist()
        if len(reachable) < 2:
            raise EpisodeError(
                f"{len(reachable)} of the {candidates} candidate views of {object_id} are "
                "reachable, and an episode needs 2: raise --candidates"
            )
        made, used = 0, set()
        for goal in rng.permutation(wanted_baselines(protocol, per_object, baseline_deg)):
            best, best_gap = None, 10.0  # accept a pair within 10 deg of the wanted baseline
            for i in rng.permutation(reachable):
                angles = torch.rad2deg(
                    geodesic_angle(
                        poses[i, :3, :3].expand(len(reachable), 3, 3), poses[reachable, :3, :3]
                    )
                )
                outside = (angles < baseline_deg[0]) | (angles > baseline_deg[1])
                outside |= torch.tensor([(int(i), j) in used for j in reachable])
                gap, j = (angles - float(goal)).abs().masked_fill(outside, math.inf).min(0)
                if gap < best_gap:
                    best, best_gap = (i, reachable[int(j)]), float(gap)
                if best_gap < 2.0:
                    break
            if best is None:
                continue
            i, j = best
            used.add((int(i), j))
            episodes.append(
                Episode(
                    id=len(episodes),
                    object_id=object_id,
                    q_start=solution.q[i].tolist(),
                    q_target=solution.q[j].tolist(),
                    T_world_cam_start=kinematics.camera_pose(solution.q[i : i + 1])[0].tolist(),
                    T_world_cam_target=kinematics.camera_pose(solution.q[j : j + 1])[0].tolist(),
                )
            )
            made += 1
        if made < per_object:
            raise EpisodeError(
                f"only {made} of {per_object} distinct episodes of {object_id} within "
                f"{baseline_deg} deg: lower --per_object, widen --baseline_deg or raise "
                "--candidates"
            )
    return episodes


def kind_sets(kinds: tuple[str, ...]) -> list[tuple[str, ...]]:
    """The perturbation sets episodes take in turn: each kind alone, then all together."""
    ordered = tuple(kind for kind in PERTURBATION_KINDS if kind in kinds)
    return [(kind,) for kind in ordered] + ([ordered] if len(ordered) > 1 else [])


def _visible(scene: PandaScene, q: list[float], perturbation: Perturbation | None) -> int:
    scene.stage(perturbation)
    return int(scene.render(np.asarray(q)).mask.sum())


def _camera_clear(
    episode: Episode, perturbation: Perturbation, assets: dict[str, ObjectAsset]
) -> bool:
    """Neither camera stands inside a distractor's footprint below its top (plus 2 cm)."""
    for distractor in perturbation.distractors:
        asset = assets[distractor.object_id]
        centre, radius = footprint(asset)
        where = distractor.transform()[:2, :2] @ centre + np.asarray(distractor.position)
        top = float(asset.points[:, 2].max())
        for pose in (episode.T_world_cam_start, episode.T_world_cam_target):
            eye = np.asarray(pose)[:3, 3]
            if np.linalg.norm(eye[:2] - where) < radius + 0.02 and eye[2] < top + 0.02:
                return False
    return True


def perturb_episodes(
    episodes: list[Episode],
    kinds: tuple[str, ...],
    assets: dict[str, ObjectAsset],
    pool: list[ObjectAsset],
    scene: RobotSceneConfig,
    seed: int,
    ranges: DrawRanges = DEFAULT_RANGES,
    asset_root: str | None = None,
) -> list[Episode]:
    """The episodes with perturbations: episode ``i`` takes ``kind_sets(kinds)[i % n]``, each
    drawn from ``ranges`` by one stream of ``seed`` (the poses are untouched, so a file and its
    perturbed twin of one seed pair up episode by episode). Distractors are redrawn until the
    target object stays ``MIN_TARGET_VISIBLE`` visible in the target image and
    ``MIN_START_VISIBLE`` in the start image, and no camera stands inside one. ``assets``:
    every object by id, the episodes' and the ``pool``'s (the distractors' candidates)."""
    sets = kind_sets(kinds)
    if not sets:
        return episodes
    rng = np.random.default_rng([seed, 0x9E27])
    scenes: dict[str, PandaScene] = {}
    perturbed = []
    for index, episode in enumerate(tqdm(episodes, desc="perturbations", disable=None)):
        chosen = sets[index % len(sets)]
        target = assets[episode.object_id]
        scene_of = scenes.setdefault(
            episode.object_id, PandaScene(target, scene, asset_root=asset_root)
        )
        alone = {
            key: _visible(scene_of, getattr(episode, f"q_{key}"), None)
            for key in ("target", "start")
        }
        for _ in range(PERTURBATION_TRIES):
            try:
                perturbation = draw_perturbation(
                    chosen, rng, target, scene.object_position, pool, ranges
                )
            except PerturbationError as error:
                raise EpisodeError(f"episode {episode.id}: {error}") from None
            if not perturbation.distractors:
                break
            standing = Perturbation(perturbation.seed, distractors=perturbation.distractors)
            if not _camera_clear(episode, standing, assets):
                continue
            shares = {
                key: _visible(scene_of, getattr(episode, f"q_{key}"), standing) / max(alone[key], 1)
                for key in ("target", "start")
            }
            if shares["target"] >= MIN_TARGET_VISIBLE and shares["start"] >= MIN_START_VISIBLE:
                break
        else:
            raise EpisodeError(
                f"episode {episode.id} ({episode.object_id}): distractors hid the object in "
                f"{PERTURBATION_TRIES} draws: ask for fewer distractors"
            )
        perturbed.append(replace(episode, perturbation=perturbation))
    return perturbed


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
    import torch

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
    try:
        content = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise EpisodeError(f"{path} is not JSON: {error}") from error
    if not isinstance(content, dict):
        raise EpisodeError(
            f"{path} holds a JSON {type(content).__name__}, not an episodes file (an object "
            "with 'format', 'scene' and 'episodes'; make one with make-episodes)"
        )
    version = content.get("format")
    if version not in (FORMAT_V1, FORMAT):
        raise EpisodeError(f"{path}: 'format' must be {FORMAT_V1!r} or {FORMAT!r}")
    if not isinstance(content.get("scene", {}), dict):
        raise EpisodeError(f"{path}: 'scene' must be an object of scene settings")
    scene = _scene_config(content.get("scene", {}), path)
    if not isinstance(content.get("episodes", []), list):
        raise EpisodeError(f"{path}: 'episodes' must be a list of episodes")

    def unknown(object_ids: list[str]) -> list[str]:
        """The ids neither in ``known_objects`` (when given) nor a mesh file's path."""
        if known_objects is None:
            return []
        return [o for o in object_ids if o not in known_objects and not is_mesh_path(o)]

    episodes, seen = [], set()
    for index, raw in enumerate(content.get("episodes", [])):
        if not isinstance(raw, dict):
            raise EpisodeError(f"{path.name} episode #{index} is not an object")
        where = f"{path.name} episode {raw.get('id', index)}"
        if "id" in raw and (isinstance(raw["id"], bool) or not isinstance(raw["id"], int)):
            raise EpisodeError(f"{where}: the id must be an integer, not {raw['id']!r}")
        if raw.get("id") in seen:
            raise EpisodeError(f"{where}: the id is used twice; give every episode its own id")
        seen.add(raw.get("id"))
        missing = {
            "id",
            "object_id",
            "q_start",
            "q_target",
            "T_world_cam_start",
            "T_world_cam_target",
        } - set(raw)
        if missing:
            raise EpisodeError(f"{where}: missing {sorted(missing)}")
        if unknown([raw["object_id"]]):
            raise EpisodeError(
                f"{where}: unknown object {raw['object_id']!r}; known: {known_objects}"
            )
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
                raise EpisodeError(
                    f"{where}: unknown distractor(s) {strange}; known: {known_objects}"
                )
        fields = {k: raw[k] for k in Episode.__dataclass_fields__ if k != "perturbation"}
        episodes.append(Episode(**fields, perturbation=perturbation))
    if not episodes:
        raise EpisodeError(f"{path} holds no episodes")
    if objects:
        episodes = [e for e in episodes if e.object_id in objects]
        if not episodes:
            raise EpisodeError(f"{path} has no episode of the objects {list(objects)}")
    return episodes, scene
