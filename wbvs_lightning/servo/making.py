"""Making servo episodes (``episodes`` is their format): reachable start and target wrist-camera
poses per object, and perturbations drawn for them, as ``make-episodes`` writes them.

Two protocols place the cameras: ``hemisphere`` (the Table I protocol: radius 0.4-0.5 m about
the object, elevation over 20 deg, any roll, start-to-target rotation spread over
``baseline_deg``) and ``cns`` (CNS's benchmark: radius 0.5-0.9 m, elevation 70-90 deg, roll
within +-15 deg, rotation 3-180 deg with median 66; ``CNS_POSITION`` brings the object nearer
the robot, whose wrist reaches few of the 0.8-0.9 m poses; only reachable poses are kept).
"""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..files import check_writable, exclusive_lock
from ..geometry import geodesic_angle, sample_camera_poses, sample_tabletop_poses
from ..perturbations import PERTURBATION_KINDS, Perturbation, PerturbationError
from ..recipe import DEFAULT_OBJECTS, is_mesh_path
from ..sim.assets import ObjectAsset, available_objects, load_objects, resolve_asset_root
from ..sim.draw import DEFAULT_RANGES, DrawRanges, draw_perturbation, footprint
from ..sim.kinematics import PandaKinematics
from ..sim.robot import PandaScene, RobotSceneConfig
from .episodes import Episode, EpisodeError, load_episodes, save_episodes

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


PER_OBJECT = 8  # make-episodes' default
MAX_CANDIDATES = 2000  # each is solved by IK: 2,000 took 314 s on a 2-core CPU, 96 3.4 s
MAX_DISTRACTORS = 20
BASE_IGNORES = ("objects", "per_object", "protocol", "baseline_deg", "candidates")


def perturbation_kinds(perturb: list[str]) -> tuple[str, ...]:
    """The kinds of ``--perturb`` (each comma-separated or several); ``EpisodeError`` when it
    is given and names none."""
    kinds = tuple(kind for entry in perturb for kind in entry.split(",") if kind)
    if perturb and not kinds:
        raise EpisodeError(
            f"--perturb={','.join(perturb)!r} names no kind: {', '.join(PERTURBATION_KINDS)}"
        )
    return kinds


def check_request(
    *,
    seed: int,
    kinds: tuple[str, ...],
    distractors: tuple[int, int] | None,
    base: str | None,
    **generation,
) -> None:
    """``EpisodeError`` for a ``make-episodes`` request that cannot be met or would ignore an
    option, before any mesh loads; ``generation`` holds ``BASE_IGNORES`` (``None``: not
    given)."""
    if isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise EpisodeError(f"--seed={seed} must be an integer >= 0")
    if base is not None:
        if given := [key for key in BASE_IGNORES if generation.get(key) is not None]:
            raise EpisodeError(
                f"--base perturbs {base}'s own episodes, so --{', --'.join(given)} would be "
                "ignored: drop them, or make new episodes without --base"
            )
        if not kinds:
            raise EpisodeError(f"--base={base} needs --perturb (without it the file is a copy)")
    candidates = generation.get("candidates")
    if candidates is not None and candidates > MAX_CANDIDATES:
        raise EpisodeError(
            f"--candidates={candidates} is more than {MAX_CANDIDATES}: each candidate pose is "
            f"solved by IK ({MAX_CANDIDATES} take about 5 min here); the default is {CANDIDATES}"
        )
    if distractors is not None:
        low, high = distractors
        if "distractors" not in kinds:
            raise EpisodeError(
                f"--distractors {low} {high} needs the distractors kind in --perturb"
            )
        if not 0 <= low <= high <= MAX_DISTRACTORS or high < 1:
            raise EpisodeError(
                f"--distractors {low} {high} must be LOW HIGH with 0 <= LOW <= HIGH <= "
                f"{MAX_DISTRACTORS} and HIGH >= 1"
            )


def make_episodes_file(
    out: Path,
    *,
    objects: list[str] | None = None,
    per_object: int | None = None,
    seed: int = 0,
    protocol: str | None = None,
    baseline_deg: tuple[float, float] | None = None,
    kinds: tuple[str, ...] = (),
    distractors: tuple[int, int] | None = None,
    candidates: int | None = None,
    base: str | None = None,
    overwrite: bool = False,
    asset_root: str | None = None,
) -> int:
    """Write the episodes file ``out`` (``make-episodes``; its options say what each argument
    does; ``None``: the default): new episodes, or those of ``base``, perturbed with
    ``kinds``; the count written. Every argument is checked before a mesh loads; a lock beside
    ``out`` refuses a second writer, and the file is written whole or not at all."""
    check_request(
        seed=seed,
        kinds=kinds,
        distractors=distractors,
        base=base,
        objects=objects,
        per_object=per_object,
        protocol=protocol,
        baseline_deg=baseline_deg,
        candidates=candidates,
    )
    protocol = protocol or "hemisphere"
    per_object = PER_OBJECT if per_object is None else per_object
    candidates = CANDIDATES if candidates is None else candidates
    baseline_deg = tuple(baseline_deg or default_baseline(protocol))
    check_generation(per_object, baseline_deg, candidates, protocol, kinds)
    ranges = replace(DEFAULT_RANGES, distractors=tuple(distractors or DEFAULT_RANGES.distractors))
    if out.is_dir():
        raise FileExistsError(f"--out={out} is a directory: name the episodes file to write")
    check_writable(out.parent, "--out's folder")
    if "distractors" in kinds:
        available = len(available_objects(resolve_asset_root(asset_root)))
        if ranges.distractors[1] > available - 1:
            raise ValueError(
                f"--distractors {ranges.distractors[0]} {ranges.distractors[1]}: the asset "
                f"root holds {available} objects, so an episode can have {available - 1} "
                "distractors at most"
            )
    made, scene = None, None
    if base is not None:
        made, scene = load_episodes(base, None)
        if any(e.perturbation is not None for e in made):
            raise ValueError(f"--base={base} is perturbed already: name an unperturbed file")
    with exclusive_lock(out.with_name(f".{out.name}.lock"), f"the episodes file {out}"):
        if out.exists() and not overwrite:
            raise FileExistsError(f"{out} exists (pass --overwrite to replace it)")
        if made is None:
            objects = [
                str(Path(o).resolve()) if is_mesh_path(o) else o for o in objects or DEFAULT_OBJECTS
            ]
            assets = load_objects(objects, asset_root)
            position = CNS_POSITION if protocol == "cns" else RobotSceneConfig.object_position
            scene = RobotSceneConfig(object_position=position)
            centers = {o: asset.center for o, asset in zip(objects, assets, strict=True)}
            made = generate_episodes(
                objects,
                centers,
                per_object,
                scene,
                PandaKinematics(),
                seed,
                baseline_deg=baseline_deg,
                candidates=candidates,
                protocol=protocol,
            )
        if kinds:
            made = _perturbed(made, kinds, scene, seed, ranges, asset_root)
        save_episodes(out, made, scene)
    return len(made)


def _perturbed(
    made: list[Episode],
    kinds: tuple[str, ...],
    scene: RobotSceneConfig,
    seed: int,
    ranges: DrawRanges,
    asset_root: str | None,
) -> list[Episode]:
    """``perturb_episodes`` with every object of the asset root as the distractors' pool."""
    pool = load_objects(available_objects(resolve_asset_root(asset_root)), asset_root)
    by_id = {asset.object_id: asset for asset in pool}
    if missing := sorted({e.object_id for e in made} - set(by_id)):
        by_id |= {a.object_id: a for a in load_objects(missing, asset_root)}
    return perturb_episodes(made, kinds, by_id, pool, scene, seed, ranges, asset_root)
