"""``python -m wbvs_lightning servo``: run a controller over an episodes file into
``results/servo/<run>/``; an interrupted run resumes from the episodes already written."""

from pathlib import Path

from tqdm import tqdm

from ..sim.assets import load_objects
from ..sim.robot import PandaKinematics, PandaScene
from .controllers import LearnedController, make_controller
from .episodes import load_episodes
from .loop import run_episode
from .report import append_result, read_results, save_strip, write_reports


def run_benchmark(
    controller_kind: str,
    episodes_file: str | Path,
    out: Path,
    checkpoint: str | Path | None = None,
    asset_root: str | None = None,
    max_steps: int = 8,
    strips: int = 3,
    progress: bool = True,
    objects: list[str] | None = None,
) -> dict:
    """Run every episode (of ``objects``, default all) not yet in ``out/episodes.csv``; rewrite
    the reports at the end."""
    from ..sim.assets import available_objects, resolve_asset_root

    episodes, scene_config = load_episodes(
        episodes_file, available_objects(resolve_asset_root(asset_root)), objects
    )
    controller = make_controller(
        controller_kind, checkpoint, scene_config.K.numpy()
    )  # checks first
    if isinstance(controller, LearnedController):
        scene_config = scene_config.rendered_as(controller.render)
    kinematics = PandaKinematics()
    assets = {
        a.object_id: a for a in load_objects(sorted({e.object_id for e in episodes}), asset_root)
    }
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "episodes.csv"
    done = {row["episode_id"] for row in read_results(csv_path)}
    scenes: dict[str, PandaScene] = {}
    todo = [e for e in episodes if e.id not in done]
    for episode in tqdm(todo, desc=f"servo {controller.name}", disable=None if progress else True):
        asset = assets[episode.object_id]
        scene = scenes.setdefault(episode.object_id, PandaScene(asset, scene_config))
        result = run_episode(episode, asset, scene, kinematics, controller, max_steps)
        append_result(csv_path, result)
        if episode.id < strips:
            save_strip(out / "trajectories" / f"episode_{episode.id:03d}.png", result)
    return write_reports(out, read_results(csv_path), controller.name)
