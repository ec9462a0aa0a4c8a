"""``python -m wbvs_lightning servo``: run a controller over an episodes file into
``results/servo/<run>/``. The folder records its identity (controller, checkpoint and episodes
file with their sha256, camera, loop settings, the world unless SAPIEN); an interrupted run
resumes from the episodes already written, and only into a folder of the same identity."""

import hashlib
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from ..files import check_writable, exclusive_lock
from ..masks import SUPPORT_TOLERANCE_M
from ..servo.controllers import (
    DEFAULT_FINE,
    HANDOVER_DEG,
    HANDOVER_M,
    MIN_VISIBLE_SHARE,
    Controller,
    HybridController,
    LearnedController,
    check_controller,
    check_min_visible,
    make_controller,
)
from ..servo.episodes import (
    Episode,
    EpisodeError,
    check_clearance,
    check_joints,
    first_per_object,
    load_episodes,
    resolve_episodes_path,
)
from ..servo.loop import DEFAULT_LOOP, EpisodeResult, LoopConfig, PredictedMasks, run_episode
from ..servo.world import World
from ..sim.assets import (
    AssetError,
    ObjectAsset,
    available_objects,
    load_objects,
    resolve_asset_root,
)
from ..sim.kinematics import PandaKinematics
from ..sim.mitsuba_scene import PathTracing
from ..sim.robot import RobotSceneConfig
from ..sim.worlds import check_world, world_per_object
from .reports.servo import append_result, read_results, save_strip, write_reports

IDENTITY_FILE = "identity.json"
LOCK_FILE = ".lock"


class ServoRunError(ValueError):
    """An output folder that belongs to another run."""


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def checkpoint_run_name(checkpoint: str | Path) -> str:
    """``<logger name>-<version>-<file stem>`` of ``runs/<name>/<version>/checkpoints/x.ckpt``."""
    path = Path(checkpoint)
    parts = path.parts
    if len(parts) >= 4 and parts[-2] == "checkpoints":
        return f"{parts[-4]}-{parts[-3]}-{path.stem}"
    return path.stem


def default_out(
    controller: str,
    episodes_file: str | Path,
    checkpoint=None,
    masks: str = "simulator",
    world: str = "sapien",
) -> Path:
    """``results/servo/<controller>[_<checkpoint's run name>]_<episodes stem>[_<masks>][_<world>]``
    (the masks' source unless the simulator's, the world unless SAPIEN)."""
    run = f"_{checkpoint_run_name(checkpoint)}" if checkpoint is not None else ""
    source = "" if masks == "simulator" else f"_{masks}"
    renderer = "" if world == "sapien" else f"_{world}"
    stem = Path(episodes_file).stem
    return Path("results/servo") / f"{controller}{run}_{stem}{source}{renderer}"


def check_identity(out: Path, identity: dict) -> None:
    """Write ``identity`` into a new folder; refuse a folder whose recorded identity differs
    (naming the first differing key) or that holds episodes without one."""
    path = out / IDENTITY_FILE
    if not path.is_file():
        if (out / "episodes.csv").is_file():
            raise ServoRunError(
                f"{out} holds episodes but no {IDENTITY_FILE} (an older run): pass another --out"
            )
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(identity, indent=1))
        return
    recorded = json.loads(path.read_text())
    for key in sorted(set(recorded) | set(identity)):
        if recorded.get(key) != identity.get(key):
            raise ServoRunError(
                f"{out} holds another run ({key}: {recorded.get(key)!r} there, "
                f"{identity.get(key)!r} now): pass another --out, or delete the folder"
            )


def run_benchmark(
    controller_kind: str,
    episodes_file: str | Path,
    out: Path,
    checkpoint: str | Path | None = None,
    asset_root: str | None = None,
    loop: LoopConfig = DEFAULT_LOOP,
    strips: int = 1,
    progress: bool = True,
    objects: list[str] | None = None,
    wrist_image_size: int | None = None,
    fine: str = DEFAULT_FINE,
    handover_deg: float = HANDOVER_DEG,
    handover_m: float = HANDOVER_M,
    masks: str = "simulator",
    segmenter: str | Path | None = None,
    support_tolerance_m: float | None = SUPPORT_TOLERANCE_M,
    match_light: bool = True,
    rolls: int = 1,
    min_visible: float = MIN_VISIBLE_SHARE,
    near_start: bool = False,
    world: str = "sapien",
    tracing: PathTracing = PathTracing(),
) -> dict:
    """Run every episode (of ``objects``, default all) not yet in ``out/episodes.csv`` with the
    scene's one wrist camera (``wrist_image_size`` overrides its size), saving a trajectory strip of
    the first ``strips`` episodes of each object; rewrite the reports at the end. ``masks``: the
    simulator's, or the ``segmenter``'s (``predicted``: the target image's too;
    ``predicted-current``: the target keeps its given mask), off the support surface within
    ``support_tolerance_m`` (``MaskPredictor``). Everything is checked before the
    first episode runs; the folder is locked while the run writes into it (a second run into it
    stops, naming the first's process). ``match_light``, ``rolls`` and ``min_visible``: the
    learned stage's, ``near_start`` the hybrid's (``make_controller``). ``world``: the
    renderer of the episodes (``sim.worlds``), Mitsuba's rendering as ``tracing`` says."""
    check_controller(controller_kind, fine, handover_deg, handover_m)  # before --out is made
    check_min_visible(min_visible)
    check_world(world)
    if wrist_image_size is not None and not 16 <= wrist_image_size <= 2048:
        raise ValueError(f"--wrist_image_size={wrist_image_size} must be 16..2048 px")
    predicted = PredictedMasks.of(
        masks, None if segmenter is None else str(segmenter), support_tolerance_m
    )
    check_writable(Path(out), "--out")
    source = resolve_episodes_path(episodes_file)
    episodes, scene_config = load_episodes(source, known_objects(asset_root), objects)
    scene_config = scene_config.with_image_size(wrist_image_size)
    controller = make_controller(
        controller_kind,
        checkpoint,
        scene_config.K.numpy(),
        fine,
        handover_deg,
        handover_m,
        match_light,
        rolls,
        min_visible=min_visible,
        near_start=near_start,
    )
    learned = controller.coarse if isinstance(controller, HybridController) else controller
    if isinstance(learned, LearnedController):
        learned.check_camera(scene_config.fov_deg)
    if predicted is not None:
        check_segmenter_objects(predicted, learned, checkpoint, episodes, source)
    identity = run_identity(
        controller, checkpoint, source, scene_config, loop, fine, (handover_deg, handover_m)
    )
    if isinstance(learned, LearnedController):  # (folders from before the option: no such key)
        identity |= learned_stage_identity(match_light, rolls, min_visible)
    if near_start and isinstance(controller, HybridController):  # (off: no such key)
        identity["near_start"] = True
    if predicted is not None:  # (a folder of the simulator's masks records no such keys)
        identity |= {"masks": predicted.source, "segmenter": str(segmenter)}
        identity["segmenter_sha256"] = sha256_of(Path(segmenter))
        identity["support_tolerance_m"] = support_tolerance_m
    if world != "sapien":  # (a SAPIEN folder records no such keys, as those from before)
        identity |= {"world": world, "tracing": asdict(tracing)}
    kinematics = PandaKinematics()
    check_joints(episodes, kinematics)
    check_clearance(episodes, loop.table_clearance_m)
    with exclusive_lock(out / LOCK_FILE, f"the servo folder {out}"):
        check_identity(out, json.loads(json.dumps(identity)))  # tuples compared as JSON lists
        object_ids = sorted({e.object_id for e in episodes})
        assets = dict(zip(object_ids, load_objects(object_ids, asset_root), strict=True))
        csv_path = out / "episodes.csv"
        done = {row["episode_id"] for row in read_results(csv_path, repair=True)}
        todo = [e for e in episodes if e.id not in done]
        bar = tqdm(todo, desc=f"servo {controller.name}", disable=None if progress else True)
        stripped = {episode.id for episode in first_per_object(episodes, strips)}
        for episode, result in run_episodes(
            bar,
            assets,
            world_per_object(world, scene_config, asset_root, tracing),
            kinematics,
            controller,
            loop,
            predicted,
        ):
            append_result(csv_path, result)
            if episode.id in stripped:
                save_strip(out / "trajectories" / f"episode_{episode.id:03d}.png", result)
        return write_reports(out, read_results(csv_path), controller.name)


def known_objects(asset_root: str | None) -> list[str] | None:
    """The asset root's object ids; ``None`` without one (only mesh paths can be served then,
    and ``load_objects`` says what is missing)."""
    try:
        return available_objects(resolve_asset_root(asset_root))
    except AssetError:
        return None


def run_identity(
    controller: Controller,
    checkpoint: str | Path | None,
    source: Path,
    scene_config: RobotSceneConfig,
    loop: LoopConfig,
    fine: str,
    handover: tuple[float, float],
) -> dict:
    """What makes a run folder's rows comparable (``identity.json``): the controller and its
    checkpoint, the episodes file, the camera, the loop and a hybrid's fine stage."""
    hybrid = isinstance(controller, HybridController)
    return {
        "controller": controller.name,
        "checkpoint": None if checkpoint is None else str(checkpoint),
        "checkpoint_sha256": None if checkpoint is None else sha256_of(Path(checkpoint)),
        "episodes": str(source),
        "episodes_sha256": sha256_of(source),
        "camera": asdict(scene_config),
        "loop": asdict(loop),
        "fine": fine if hybrid else None,
        "handover": list(handover) if hybrid else None,
    }


def learned_stage_identity(match_light: bool, rolls: int, min_visible: float) -> dict:
    """A learned stage's options in ``identity.json``: ``match_light`` always, ``rolls`` and
    ``min_visible`` where not the default (the folders from before those options record none)."""
    identity: dict = {"match_light": match_light}
    if rolls != 1:
        identity["rolls"] = rolls
    if min_visible != MIN_VISIBLE_SHARE:
        identity["min_visible"] = min_visible
    return identity


def check_segmenter_objects(
    predicted: PredictedMasks,
    learned: Controller,
    checkpoint: str | Path | None,
    episodes: list[Episode],
    source: Path,
) -> None:
    """The segmenter knows the learned stage's objects and every episode's object."""
    if isinstance(learned, LearnedController) and learned.objects:
        predicted.predictor.check_objects(learned.objects, f"the objects of {checkpoint}")
    predicted.predictor.check_objects(
        sorted({e.object_id for e in episodes}), f"the objects of {source.name}"
    )


def run_episodes(
    episodes: Iterable[Episode],
    assets: dict[str, ObjectAsset],
    world_of: Callable[[str], World],
    kinematics: PandaKinematics,
    controller: Controller,
    loop: LoopConfig,
    masks: PredictedMasks | None,
) -> Iterator[tuple[Episode, EpisodeResult]]:
    """Each episode and its result (``assets``: by object id), in the world ``world_of`` gives
    for its object (``sim.worlds.world_per_object``)."""
    for episode in episodes:
        world = world_of(episode.object_id)
        yield (
            episode,
            run_episode(
                episode, assets[episode.object_id], world, kinematics, controller, loop, masks
            ),
        )


__all__ = ["EpisodeError", "ServoRunError", "default_out", "run_benchmark"]
