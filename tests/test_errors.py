"""Bad inputs a user can make: each is one line ``error: ...`` on stderr and exit status 2,
before any long work; ``--debug`` keeps the traceback."""

import contextlib
import fcntl
import functools
import io
import json
import os
import sys
import tempfile
from pathlib import Path

import pytest
import torch
import yaml

from tests.meshes import textured_box
from wbvs_lightning.cli import main

ROOT = Path(__file__).resolve().parents[1]
MAIN = str(ROOT / "sweeps" / "centering.yaml")
TINY = str(ROOT / "tests" / "fixtures" / "tiny.yaml")


def fit(*extra: str) -> list[str]:
    return ["fit", "-c", MAIN, "-c", TINY, *extra]


EPISODES = ROOT / "wbvs_lightning" / "servo" / "episodes"


def broken_episodes(tmp_path: Path, name: str, change) -> Path:
    """The shipped episodes file with its first episode (or its scene) changed."""
    content = json.loads((EPISODES / "ycb6.json").read_text())
    change(content)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(content))
    return path


def perturbed_episode(tmp_path: Path, name: str, path: str, value) -> Path:
    """The shipped perturbed file with one field of episode 5's perturbation (every kind) set:
    ``path`` is dotted (``light.intensity``, ``distractors.0.position``); ``value`` a JSON
    value, or a function of the perturbation that changes it."""
    content = json.loads((EPISODES / "ycb6_perturbed.json").read_text())
    perturbation = content["episodes"][5]["perturbation"]
    if callable(value):
        value(perturbation)
    else:
        *parents, last = path.split(".")
        holder = perturbation
        for key in parents:
            holder = holder[int(key)] if isinstance(holder, list) else holder[key]
        holder[int(last) if isinstance(holder, list) else last] = value
    out = tmp_path / f"{name}.json"
    out.write_text(json.dumps(content))
    return out


def twice_the_first_distractor(perturbation: dict) -> None:
    perturbation["distractors"].append(dict(perturbation["distractors"][0]))


# episode 5 of ycb6_perturbed.json: the master chef can at (0.55, 0), every kind
PERTURBED = {
    "text_intensity": ("light.intensity", "1.5"),
    "bool_intensity": ("light.intensity", True),
    "cold_light": ("light.kelvin", 100),
    "scalar_direction": ("light.direction", 5),
    "light_from_below": ("light.direction", [0, 0, 1]),
    "scalar_occluder_start": ("occluder.start", 0.5),
    "occluder_cube": ("occluder.shape", "cube"),
    "no_occluder_width": ("occluder.width_fraction", 0),
    "bright_occluder": ("occluder.color", [5, -3, 2]),
    "fractional_steps": ("occluder.steps", 2.5),
    "bool_first_step": ("occluder.first_step", True),
    "text_rgb_sigma": ("noise.rgb_sigma", "3"),
    "fractional_edge_holes": ("noise.edge_hole_px", 2.5),
    "huge_edge_holes": ("noise.edge_hole_px", 10000000),
    "full_dropout": ("noise.dropout", 1.0),
    "scalar_focal_scale": ("intrinsics.focal_scale", 1.0),
    "huge_focal_scale": ("intrinsics.focal_scale", [1e9, 1e9]),
    "far_center_shift": ("intrinsics.center_shift", [10, 10]),
    "short_center_shift": ("intrinsics.center_shift", [0.01]),
    "number_distractor": ("distractors.0.object_id", 5),
    "far_distractor": ("distractors.0.position", [1e6, -1e6]),
    "off_table_distractor": ("distractors.0.position", [1.5, 0.0]),
    "text_yaw": ("distractors.0.yaw", "x"),
    "target_as_distractor": ("distractors.0.object_id", "002_master_chef_can"),
    "distractor_on_target": ("distractors.0.position", [0.55, 0.0]),
    "distractor_twice": ("", twice_the_first_distractor),
    "number_kinds": ("kinds", 5),
    "negative_noise_seed": ("seed", -1),
    "text_noise_seed": ("seed", "7"),
}


def files(tmp_path: Path) -> dict[str, Path]:
    """Bad files, made fresh for each case."""
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    not_json = tmp_path / "episodes.json"
    not_json.write_text("{ not json")
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "epoch": 3}, foreign)
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(b"PK\x03\x04 half a checkpoint")
    empty_grid = tmp_path / "empty_grid.yaml"
    empty_grid.write_text(yaml.safe_dump({"sweep": {"configs": [MAIN], "grid": {}}}))
    unknown_grid = tmp_path / "unknown_grid.yaml"
    unknown_grid.write_text(
        yaml.safe_dump(
            {"sweep": {"configs": [MAIN, TINY], "grid": {"model.init_args.lambda_gep": [1]}}}
        )
    )
    (tmp_path / "meshes" / "my_object").mkdir(parents=True)
    (tmp_path / "meshes" / "my_object" / "textured.obj").write_text("")
    (tmp_path / "one_frame").mkdir()
    (tmp_path / "one_frame" / "transforms.json").write_text(json.dumps({"frames": [{}]}))
    points_mesh = tmp_path / "points.obj"
    points_mesh.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n")

    def first(key, value):
        return lambda content: content["episodes"][0].__setitem__(key, value)

    def pose_entry(row, column, value):
        return lambda content: content["episodes"][0]["T_world_cam_start"][row].__setitem__(
            column, value
        )

    def duplicate(content):
        content["episodes"][1]["id"] = content["episodes"][0]["id"]

    episodes = {
        "short_q": first("q_start", [0.0, 0.0, 0.0]),
        "nan_pose": pose_entry(0, 3, float("nan")),
        "stretched_pose": pose_entry(0, 0, 2.0),
        "duplicate_ids": duplicate,
        "scene_key": lambda content: content["scene"].__setitem__("zoom", 2),
        "far_joints": first("q_start", [9.0] * 7),
        "perturbed_v1": first("perturbation", {"seed": 1, "light": None}),
        "bad_light": lambda content: (
            content.update(format="wbvs-servo-episodes/2"),
            content["episodes"][0].__setitem__(
                "perturbation",
                {"seed": 1, "light": {"intensity": 0.0, "kelvin": 3000, "direction": [0, 0, -1]}},
            ),
        ),
        "unknown_distractor": lambda content: (
            content.update(format="wbvs-servo-episodes/2"),
            content["episodes"][0].__setitem__(
                "perturbation",
                {
                    "seed": 1,
                    "distractors": [{"object_id": "999_x", "position": [0.7, 0], "yaw": 0}],
                },
            ),
        ),
    }
    made = {name: broken_episodes(tmp_path, name, change) for name, change in episodes.items()}
    for name, content in {"list": [1, 2], "number": 3}.items():
        made[f"episodes_{name}"] = tmp_path / f"episodes_{name}.json"
        made[f"episodes_{name}"].write_text(json.dumps(content))
    made["episodes_dict"] = broken_episodes(
        tmp_path, "episodes_dict", lambda c: c.update(episodes={})
    )
    made["short_base"] = broken_episodes(
        tmp_path, "short_base", lambda c: c.update(episodes=c["episodes"][:1])
    )
    made |= {
        name: perturbed_episode(tmp_path, name, path, value)
        for name, (path, value) in PERTURBED.items()
    }
    made["number_object"] = broken_episodes(
        tmp_path, "number_object", lambda c: c["episodes"][0].__setitem__("object_id", 5)
    )
    made["text_id"] = broken_episodes(
        tmp_path, "text_id", lambda c: c["episodes"][0].__setitem__("id", "abc")
    )
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    zero = tmp_path / "zero.ckpt"
    zero.write_bytes(b"")
    rpr = tmp_path / "rpr.ckpt"
    torch.save({"hyper_parameters": {"_class_path": "wbvs_lightning.models.RPRModule"}}, rpr)
    twice = tmp_path / "twice.yaml"
    twice.write_text(yaml.safe_dump({"sweep": {"configs": [MAIN, TINY], "grid": {SEED: [0, 0]}}}))
    untextured = textured_box(tmp_path / "lost_texture" / "box.obj")
    for image in untextured.parent.glob("*.png"):
        image.unlink()
    no_links = tmp_path / "no_links.urdf"
    no_links.write_text('<robot name="empty"></robot>')
    (tmp_path / "held").mkdir()
    return {
        "a_file": a_file,
        "zero": zero,
        "rpr": rpr,
        "twice": twice,
        "untextured": untextured,
        "no_links": no_links,
        "held": tmp_path / "held",
        "folder": tmp_path,
        "empty": empty,
        "not_json": not_json,
        "foreign": foreign,
        "truncated": truncated,
        "empty_grid": empty_grid,
        "unknown_grid": unknown_grid,
        "meshes": tmp_path / "meshes",
        "points_mesh": points_mesh,
        "one_frame": tmp_path / "one_frame",
        "grey_mesh": textured_box(tmp_path / "grey.obj", textured=False),
        "mm_mesh": textured_box(tmp_path / "mm.glb", extents=(80, 50, 120)),
        **made,
    }


SEED = "seed_everything"


@contextlib.contextmanager
def another_run_holding(folder: Path):
    """The lock of a run in progress on ``folder`` (an ``flock`` on another open file)."""
    with open(folder / ".lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock.write("12345")
        lock.flush()
        yield


def servo_oracle(episodes: str) -> list[str]:
    return ["servo", "--controller", "oracle", "--episodes", episodes]


@functools.cache
def trained() -> dict[str, Path]:
    """Tiny checkpoints, trained once per process: a pose model and a segmenter of the cracker
    box and the gelatin box, and a segmenter of the mustard bottle alone."""
    from tests.segmenter import fit_segmenter
    from tests.test_cli import fit as fit_pose

    folder = Path(tempfile.mkdtemp(prefix="wbvs-errors-"))
    return {
        "pose": fit_pose(folder / "pose") / "checkpoints" / "last.ckpt",
        "segmenter": fit_segmenter(folder / "segmenter"),
        "mustard_segmenter": fit_segmenter(
            folder / "mustard", "--data.objects=[006_mustard_bottle]"
        ),
    }


def servo_masks(*extra: str) -> list[str]:
    return ["servo", "--masks", "predicted", *extra]


def fit_segmenter_args(*extra: str) -> list[str]:
    return ["fit", "-c", str(ROOT / "sweeps" / "segment.yaml"), *extra]


CASES = {
    "missing config": (["fit", "-c", "sweeps/nowhere.yaml"], "does not exist"),
    "unknown key": (fit("--data.no_such_key=1"), "no_such_key"),
    "wrong type": (fit("--data.render.image_size=abc"), "image_size"),
    "image size too small": (fit("--data.render.image_size=8"), "image_size"),
    "batch size 0": (fit("--data.batch_size=0"), "data.batch_size=0 must be at least 1"),
    "no bank workers": (fit("--data.bank_workers=0"), "data.bank_workers=0 must be at least 1"),
    "anchor share above 1": (fit("--data.anchor_share=1.5"), "data.anchor_share=1.5 must be"),
    "anchors in online mode": (
        fit("--data.anchor_share=0.5", "--data.mode=online", "--data.precompute_views=false"),
        "needs data.mode=bank or folder",
    ),
    "object size out of range": (fit("--data.pair.object_size=2"), "object_size=2"),
    "angles reversed": (fit("--data.pair.min_angle_deg=90", "--data.pair.max_angle_deg=30"), "min"),
    "lambda below 0": (fit("--model.init_args.lambda_geo=-1"), "lambda_geo=-1"),
    "feature_dim not a multiple of 3": (
        fit("--model.init_args.extractor.init_args.feature_dim=10"),
        "multiple of 3",
    ),
    "unknown backbone": (fit("--model.init_args.extractor.init_args.backbone=vgg"), "vgg"),
    "extractor weights not a file": (
        fit("--model.init_args.extractor.init_args.weights=nowhere.ckpt"),
        "nor a checkpoint file",
    ),
    "held weights that are not there": (
        fit("--model.init_args.hold_pretrained_steps=5"),
        "set model.init_args.extractor.init_args.weights",
    ),
    "MLP h on points not a multiple of 3": (
        fit("-c", "sweeps/mlp.yaml", "--model.init_args.extractor.init_args.feature_dim=10"),
        "embedding='points' reads f as K 3-D points",
    ),
    "unknown object": (fit("--data.objects=[999_foo]"), "999_foo"),
    "missing asset folder": (fit("--data.asset_root=/nowhere"), "/nowhere"),
    "servo without a checkpoint": (["servo", "--controller", "ours"], "needs --ckpt"),
    "servo missing checkpoint": (
        ["servo", "--controller", "ours", "--ckpt", "/nowhere.ckpt"],
        "not found",
    ),
    "servo foreign checkpoint": (
        ["servo", "--controller", "ours", "--ckpt", "{foreign}"],
        "not a checkpoint of a wbvs_lightning fit run",
    ),
    "episodes not JSON": (
        ["servo", "--controller", "oracle", "--episodes", "{not_json}"],
        "is not JSON",
    ),
    "empty sweep file": (["sweep", "{empty}"], "sweep"),
    "empty config": (["fit", "-c", "{empty}"], "Unexpected config"),
    "unknown class_path": (
        fit("--model.class_path=wbvs_lightning.models.NoSuchModule"),
        "class_path",
    ),
    "angle above 180": (fit("--data.pair.max_angle_deg=200"), "max_angle_deg=200"),
    "uncentred group h without free_centroid": (
        fit("--data.pair.centering=false"),
        "free_centroid",
    ),
    "mesh with no vertices": (
        fit("--data.asset_root={meshes}", "--data.objects=[my_object]"),
        "has no faces or no valid vertices",
    ),
    "mesh with no faces": (fit("--data.objects=[{points_mesh}]"), "has no faces"),
    "mesh with no texture": (fit("--data.objects=[{grey_mesh}]"), "no texture or colours"),
    "mesh in millimetres": (fit("--data.objects=[{mm_mesh}]"), "apply_scale(0.001)"),
    "views folder without transforms.json": (
        fit("--data.mode=folder", "--data.objects=[{meshes}]"),
        "transforms.json not found",
    ),
    "views folder with one frame": (
        fit("--data.mode=folder", "--data.objects=[{one_frame}]"),
        "a pair needs at least 2 views",
    ),
    "missing mesh file": (fit("--data.objects=[/nowhere/box.glb]"), "mesh file /nowhere/box.glb"),
    "truncated checkpoint": (
        ["servo", "--controller", "ours", "--ckpt", "{truncated}"],
        "not a readable checkpoint",
    ),
    "episodes with a wrong shape": (servo_oracle("{short_q}"), "q_start must be 7"),
    "episodes with a NaN": (servo_oracle("{nan_pose}"), "finite 4x4"),
    "episodes with a non-rotation": (servo_oracle("{stretched_pose}"), "no rotation"),
    "episodes with duplicate ids": (servo_oracle("{duplicate_ids}"), "used twice"),
    "episodes with an unknown scene key": (servo_oracle("{scene_key}"), "['zoom']"),
    "episodes with unreachable joints": (servo_oracle("{far_joints}"), "outside the joint limits"),
    "episodes under the table clearance": (
        [*servo_oracle("ycb6.json"), "--loop.table_clearance_m", "0.5"],
        "above the table top, below the loop's table_clearance_m=0.5 m",
    ),
    "a perturbation in a format 1 file": (servo_oracle("{perturbed_v1}"), "a perturbation needs"),
    "a light of no intensity": (
        servo_oracle("{bad_light}"),
        "episode 0: light.intensity=0.0 must be a number in (0, 10]",
    ),
    "an unknown distractor": (servo_oracle("{unknown_distractor}"), "unknown distractor(s)"),
    "a light's intensity as text": (
        servo_oracle("{text_intensity}"),
        "episode 5: light.intensity='1.5' must be a number in (0, 10]",
    ),
    "a light's intensity true": (
        servo_oracle("{bool_intensity}"),
        "light.intensity=True must be a number",
    ),
    "a light of 100 K": (servo_oracle("{cold_light}"), "light.kelvin=100 must be a number in"),
    "a light's direction a number": (
        servo_oracle("{scalar_direction}"),
        "light.direction=5 must be 3 numbers in a list",
    ),
    "a light from below the table": (
        servo_oracle("{light_from_below}"),
        "light.direction=[0, 0, 1] must point down",
    ),
    "an occluder's start a number": (
        servo_oracle("{scalar_occluder_start}"),
        "occluder.start=0.5 must be 2 numbers in a list",
    ),
    "an occluder of an unknown shape": (
        servo_oracle("{occluder_cube}"),
        "occluder.shape='cube' must be one of capsule, box, sphere",
    ),
    "an occluder of no width": (
        servo_oracle("{no_occluder_width}"),
        "occluder.width_fraction=0 must be a number in (0, 1)",
    ),
    "an occluder colour out of range": (
        servo_oracle("{bright_occluder}"),
        "occluder.color=[5, -3, 2] must be 3 numbers in a list, each in [0, 1]",
    ),
    "an occluder's steps a fraction": (
        servo_oracle("{fractional_steps}"),
        "occluder.steps=2.5 must be an integer in [1, 1000]",
    ),
    "an occluder's first step true": (
        servo_oracle("{bool_first_step}"),
        "occluder.first_step=True must be an integer",
    ),
    "a noise sigma as text": (
        servo_oracle("{text_rgb_sigma}"),
        "noise.rgb_sigma='3' must be a number in [0, 64]",
    ),
    "edge holes of a fractional width": (
        servo_oracle("{fractional_edge_holes}"),
        "noise.edge_hole_px=2.5 must be an integer in [0, 16]",
    ),
    "edge holes ten million px wide": (
        servo_oracle("{huge_edge_holes}"),
        "noise.edge_hole_px=10000000 must be an integer in [0, 16]",
    ),
    "a dropout of every pixel": (
        servo_oracle("{full_dropout}"),
        "noise.dropout=1.0 must be a number in [0, 1)",
    ),
    "a focal scale a number": (
        servo_oracle("{scalar_focal_scale}"),
        "intrinsics.focal_scale=1.0 must be 2 numbers in a list",
    ),
    "a focal scale of a billion": (
        servo_oracle("{huge_focal_scale}"),
        "intrinsics.focal_scale=[1000000000.0, 1000000000.0] must be 2 numbers",
    ),
    "a principal point ten images away": (
        servo_oracle("{far_center_shift}"),
        "intrinsics.center_shift=[10, 10] must be 2 numbers in a list, each in [-0.25, 0.25]",
    ),
    "a principal point shift of one number": (
        servo_oracle("{short_center_shift}"),
        "intrinsics.center_shift=[0.01] must be 2 numbers",
    ),
    "a distractor's id a number": (
        servo_oracle("{number_distractor}"),
        "distractor 0.object_id=5 must be a name",
    ),
    "a distractor a thousand km away": (
        servo_oracle("{far_distractor}"),
        "distractor 0.position=[1000000.0, -1000000.0] must be 2 numbers",
    ),
    "a distractor off the table": (
        servo_oracle("{off_table_distractor}"),
        "distractor 0.position=[1.5, 0.0] is off the table",
    ),
    "a distractor's yaw as text": (
        servo_oracle("{text_yaw}"),
        "distractor 0.yaw='x' must be a number",
    ),
    "the target as its own distractor": (
        servo_oracle("{target_as_distractor}"),
        "distractor 0 is the target object '002_master_chef_can'",
    ),
    "a distractor standing on the target": (
        servo_oracle("{distractor_on_target}"),
        "distractor 0 at [0.55, 0.0] stands on the target",
    ),
    "a distractor listed twice": (
        servo_oracle("{distractor_twice}"),
        "distractor(s) ['005_tomato_soup_can'] listed twice",
    ),
    "perturbation kinds a number": (
        servo_oracle("{number_kinds}"),
        "perturbation.kinds=5 must be a list of names",
    ),
    "a negative noise seed": (
        servo_oracle("{negative_noise_seed}"),
        "perturbation.seed=-1 must be an integer in [0,",
    ),
    "a noise seed as text": (
        servo_oracle("{text_noise_seed}"),
        "perturbation.seed='7' must be an integer",
    ),
    "an episode's object id a number": (
        servo_oracle("{number_object}"),
        "episode 0: object_id=5 must be a YCB id or a mesh file's path",
    ),
    "servo with a loop setting out of range": (
        ["servo", "--controller", "oracle", "--loop.min_progress", "1.5"],
        "min_progress=1.5 must lie in (0, 1]",
    ),
    "sweep with an empty grid": (["sweep", "{empty_grid}"], "sweep.grid is empty"),
    "sweep with an unknown key": (["sweep", "{unknown_grid}"], "lambda_gep"),
    "sweep with a bad value": (["sweep", "{unknown_grid}", "--jobs", "0"], "--jobs=0"),
    # second round: concurrency, files, limits, meaningless runs
    "servo into a folder another run holds": (
        ["servo", "--controller", "oracle", "--out", "{held}"],
        "is in use by process 12345",
    ),
    "episodes file a JSON list": (servo_oracle("{episodes_list}"), "holds a JSON list"),
    "episodes file a number": (servo_oracle("{episodes_number}"), "holds a JSON int"),
    "episodes not a list": (servo_oracle("{episodes_dict}"), "'episodes' must be a list"),
    "episode id not an integer": (servo_oracle("{text_id}"), "the id must be an integer"),
    "episodes file a directory": (servo_oracle("{folder}"), "is a directory"),
    "servo out at a file": (
        ["servo", "--controller", "oracle", "--out", "{a_file}"],
        "is not a writable folder",
    ),
    "servo out under a file": (
        ["servo", "--controller", "oracle", "--out", "{a_file}/run"],
        "is not a writable folder",
    ),
    "servo out unwritable": (
        ["servo", "--controller", "oracle", "--out", "/proc/wbvs_run"],
        "is not a writable folder",
    ),
    "servo checkpoint a directory": (
        ["servo", "--controller", "ours", "--ckpt", "{folder}"],
        "is a directory",
    ),
    "servo checkpoint of 0 bytes": (
        ["servo", "--controller", "ours", "--ckpt", "{zero}"],
        "is empty",
    ),
    "servo negative hand-over": (
        ["servo", "--controller", "oracle", "--handover-deg", "-5"],
        "handover_deg=-5.0, handover_m=0.03: both must be > 0",
    ),
    "servo unknown controller": (["servo", "--controller", "nothing"], "controller='nothing'"),
    "servo unknown fine stage": (
        ["servo", "--controller", "oracle", "--fine", "nothing"],
        "fine='nothing'",
    ),
    "servo with 0 loop steps": (
        ["servo", "--controller", "oracle", "--loop.max_steps", "0"],
        "max_steps=0 must be >= 1",
    ),
    "servo with a gain above 1": (
        ["servo", "--controller", "oracle", "--loop.coarse_gain", "2"],
        "coarse_gain=2.0 must lie in (0, 1]",
    ),
    "servo with no back-off": (
        ["servo", "--controller", "oracle", "--loop.backoff", "[]"],
        "must be fractions in (0, 1]",
    ),
    "servo with a Panda URDF without links": (
        ["servo", "--controller", "oracle"],
        "is not a URDF of the Panda",
        {"WBVS_PANDA_URDF": "{no_links}"},
    ),
    "fit that trains nothing": (fit("--trainer.max_steps=0"), "train nothing"),
    "fit resuming a missing checkpoint": (fit("--ckpt_path=/nowhere.ckpt"), "not found"),
    "fit resuming a 0-byte checkpoint": (fit("--ckpt_path={zero}"), "is empty"),
    "fit resuming another model's checkpoint": (
        fit("--ckpt_path={rpr}"),
        "holds a RPRModule, but this run's model is EquivariantModule",
    ),
    "fit at 4096 px": (fit("--data.render.image_size=4096"), "at most 2048"),
    "fit with a bank larger than memory": (
        fit("--data.views_per_object=100000000"),
        "use fewer views",
    ),
    "supersample 0": (fit("--data.render.supersample=0"), "supersample"),
    "mesh with its texture image missing": (
        fit("--data.objects=[{untextured}]"),
        "which is missing",
    ),
    "make-episodes a million per object": (
        ["make-episodes", "--out", "{folder}/e.json", "--per-object", "1000000"],
        "per_object=1000000 must lie in 1..500",
    ),
    "make-episodes 0 per object": (
        ["make-episodes", "--out", "{folder}/e.json", "--per-object", "0"],
        "per_object=0 must lie in 1..500",
    ),
    "make-episodes negative per object": (
        ["make-episodes", "--out", "{folder}/e.json", "--per-object", "-3"],
        "per_object=-3 must lie in 1..500",
    ),
    "make-episodes reversed baseline": (
        ["make-episodes", "--out", "{folder}/e.json", "--baseline-deg", "150", "30"],
        "must be LOW HIGH with 0 <= LOW < HIGH <= 180",
    ),
    "make-episodes baseline above 180": (
        ["make-episodes", "--out", "{folder}/e.json", "--baseline-deg", "170", "200"],
        "must be LOW HIGH with 0 <= LOW < HIGH <= 180",
    ),
    "make-episodes one candidate": (
        ["make-episodes", "--out", "{folder}/e.json", "--candidates", "1"],
        "candidates=1 must be at least 2",
    ),
    "make-episodes out a directory": (["make-episodes", "--out", "{folder}"], "is a directory"),
    "make-episodes unknown perturbation": (
        ["make-episodes", "--out", "{folder}/e.json", "--perturb", "light,fog"],
        "['fog'] unknown; kinds: light,distractors,occluder,noise,intrinsics",
    ),
    "make-episodes unknown protocol": (
        ["make-episodes", "--out", "{folder}/e.json", "--protocol", "cms"],
        "protocol='cms' must be one of hemisphere, cns",
    ),
    "make-episodes more distractors than objects": (
        [
            "make-episodes",
            "--out",
            "{folder}/e.json",
            "--base",
            "{short_base}",
            "--perturb",
            "distractors",
            "--distractors",
            "12",
            "12",
        ],
        "--distractors 12 12: the asset root holds 10 objects, so an episode can have 9",
    ),
    "make-episodes from a perturbed base": (
        [
            "make-episodes",
            "--out",
            "{folder}/e.json",
            "--base",
            "ycb6_perturbed.json",
            "--perturb",
            "light",
        ],
        "is perturbed already",
    ),
    "make-episodes a negative seed": (
        ["make-episodes", "--out", "{folder}/e.json", "--seed", "-1"],
        "--seed=-1 must be an integer >= 0",
    ),
    "make-episodes ten million candidates": (
        ["make-episodes", "--out", "{folder}/e.json", "--candidates", "10000000"],
        "--candidates=10000000 is more than 2000",
    ),
    "make-episodes an empty --perturb": (
        ["make-episodes", "--out", "{folder}/e.json", "--perturb", ""],
        "--perturb='' names no kind",
    ),
    "make-episodes no distractors with the distractors kind": (
        ["make-episodes", "--out", "{folder}/e.json", "--perturb", "distractors"]
        + ["--distractors", "0", "0"],
        "--distractors 0 0 must be LOW HIGH with 0 <= LOW <= HIGH <= 20 and HIGH >= 1",
    ),
    "make-episodes distractors without their kind": (
        ["make-episodes", "--out", "{folder}/e.json", "--distractors", "3", "3"],
        "--distractors 3 3 needs the distractors kind in --perturb",
    ),
    "make-episodes --base with options it ignores": (
        ["make-episodes", "--out", "{folder}/e.json", "--base", "ycb6.json", "--perturb"]
        + ["light", "--per_object", "4", "--protocol", "cns"],
        "so --per_object, --protocol would be ignored",
    ),
    "make-episodes --base without --perturb": (
        ["make-episodes", "--out", "{folder}/e.json", "--base", "ycb6.json"],
        "needs --perturb (without it the file is a copy)",
    ),
    "make-episodes --base missing": (
        ["make-episodes", "--out", "{folder}/e.json", "--base", "{folder}/no.json"]
        + ["--perturb", "light"],
        "no.json not found",
    ),
    "servo with a tiny wrist camera": (
        servo_oracle("ycb6.json") + ["--wrist_image_size", "8"],
        "--wrist_image_size=8 must be 16..2048 px",
    ),
    "make-episodes unknown object": (
        ["make-episodes", "--out", "{folder}/e.json", "--objects", "999_foo"],
        "999_foo",
    ),
    "export-views out at a file": (
        ["export-views", "--out", "{a_file}", "--objects", "003_cracker_box"],
        "is not a writable folder",
    ),
    "sweep with a value twice": (["sweep", "{twice}"], "lists 0 twice"),
    "report-training of no run": (
        ["report-training", "nothing", "--runs-dir", "{folder}"],
        "no version_* folder",
    ),
    "bench-train without a fit": (["bench-train", "--steps", "2"], "needs the fit's arguments"),
    "arguments after -- for a tool without a fit": (
        ["report-servo", "{folder}", "--", "-c", "x.yaml"],
        "takes no arguments after --",
    ),
    "servo on predicted masks without a segmenter": (
        servo_masks("--controller", "features"),
        "masks=predicted needs --segmenter",
    ),
    "servo with a segmenter and the simulator's masks": (
        ["servo", "--controller", "features", "--segmenter", "{rpr}"],
        "add --masks predicted",
    ),
    "servo with a pose checkpoint as the segmenter": (
        servo_masks("--controller", "features", "--segmenter", "{rpr}"),
        "holds a RPRModule, not a segmenter",
    ),
    "servo with a segmenter of other objects than the pose model": (
        servo_masks(
            "--controller", "ours+vs", "--ckpt", "{pose}", "--segmenter", "{mustard_segmenter}"
        ),
        "the segmenter was trained on ['006_mustard_bottle'], not on ['003_cracker_box'",
    ),
    "servo on objects the segmenter does not know": (
        servo_masks("--controller", "features", "--segmenter", "{segmenter}"),
        "not on ['002_master_chef_can', '005_tomato_soup_can'",
    ),
    "servo with no rolled copies": (
        ["servo", "--controller", "ours", "--ckpt", "{pose}", "--rolls", "0"],
        "rolls=0 must be 1, or more for a model trained on centred views",
    ),
    "servo with a visible share of 1 or more": (
        ["servo", "--controller", "ours", "--ckpt", "{pose}", "--min_visible", "1.5"],
        "min_visible=1.5 must lie in [0, 1): the learned stage does not act on a look",
    ),
    "bench-estimate with no rolled copies": (
        ["bench-estimate", "--ckpt", "{pose}", "--rolls", "[0]"],
        "--rolls=(0,) must list numbers of copies, each at least 1",
    ),
    "servo with an appearance agreement of 1": (
        ["servo", "--controller", "features", "--loop.agree_ncc", "1"],
        "agree_ncc=1.0 must lie in [0, 1) (0: no check)",
    ),
    "servo in an unknown world": (
        ["servo", "--controller", "features", "--world", "blender"],
        "--world='blender' must be one of sapien, mitsuba",
    ),
    "servo in the Mitsuba world with no LLVM library there": (
        ["servo", "--controller", "features", "--world", "mitsuba"],
        "DRJIT_LIBLLVM_PATH=/nowhere/libLLVM.so is not a file: point it at a libLLVM.so",
        {"DRJIT_LIBLLVM_PATH": "/nowhere/libLLVM.so"},
    ),
    "servo in the Mitsuba world at no samples a pixel": (
        ["servo", "--controller", "features", "--world", "mitsuba", "--mitsuba.samples", "0"],
        "samples=0 must be 1..4096 a pixel",
    ),
    "bench-segment in the Mitsuba world without an episodes file": (
        ["bench-segment", "--segmenter", "seg.ckpt", "--world", "mitsuba"],
        "--world=mitsuba renders an episodes file's images: give --episodes",
    ),
    "compare-worlds of an episode the file lacks": (
        ["compare-worlds", "--episodes", "ycb6.json", "--ids", "3", "480"],
        "ycb6.json has no episode [480]",
    ),
    "servo with an unknown mask source": (
        ["servo", "--controller", "features", "--masks", "drawn"],
        "masks='drawn' must be one of simulator, predicted, predicted-current",
    ),
    "segmenter input not a multiple of 8": (
        fit_segmenter_args("--data.image_size=100"),
        "data.image_size=100 must be a multiple of 8",
    ),
    "segmenter of an unknown architecture": (
        fit_segmenter_args("--model.init_args.net.init_args.arch=vgg"),
        "arch='vgg' must be 'unet' or one of",
    ),
    "segmenter refinement of a negative width": (
        fit_segmenter_args("--model.init_args.net.init_args.refine_channels=-1"),
        "refine_channels=-1 must be 0, or > 0 with stem_stride 2",
    ),
}


@contextlib.contextmanager
def environment(values: dict[str, str]):
    saved = {key: os.environ.get(key) for key in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key)
            else:
                os.environ[key] = value


def run_case(case: str, tmp_path: Path) -> tuple[list[str], int, list[str]]:
    """The command line of ``case`` (files made under ``tmp_path``), its exit status and the
    lines it printed on stderr, run in-process from the repository root."""
    argv, _, *env = CASES[case]
    paths = files(tmp_path)
    if any(f"{{{name}}}" in " ".join(argv) for name in ("pose", "segmenter", "mustard_segmenter")):
        paths |= trained()
    argv = [arg.format(**paths) for arg in argv]
    if argv[0] == "fit":
        argv += [f"--data.cache_dir={tmp_path / 'cache'}", f"--trainer.default_root_dir={tmp_path}"]
    if argv[0] == "servo" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "servo")]
    if argv[0] == "sweep":
        argv += ["--out", str(tmp_path / "sweeps")]
    held = "{held}" in CASES[case][0]
    holder = another_run_holding(paths["held"]) if held else contextlib.nullcontext()
    variables = {key: value.format(**paths) for key, value in (env[0] if env else {}).items()}
    stderr, cwd = io.StringIO(), os.getcwd()
    os.chdir(ROOT)
    try:
        with holder, environment(variables), contextlib.redirect_stderr(stderr):
            try:
                main(argv)
                code = 0
            except SystemExit as exit_info:
                code = exit_info.code
    finally:
        os.chdir(cwd)
    return argv, code, [line for line in stderr.getvalue().splitlines() if line.strip()]


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_input_is_one_line_and_exit_2(case, tmp_path):
    _, code, lines = run_case(case, tmp_path)
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert CASES[case][1] in lines[0]


def test_the_matrix_has_every_kind_of_bad_input():
    from tests.test_estimator import API_CASES

    assert len(CASES) + len(API_CASES) >= 150


def test_debug_keeps_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="must be at least 1"):
        main(fit("--data.batch_size=0", f"--data.cache_dir={tmp_path}", "--debug"))


def test_the_errors_page_lists_every_case():
    from tests.servo.test_api import SERVO_CASES
    from tests.test_estimator import API_CASES

    page = (ROOT / "docs" / "errors.md").read_text()
    cases = [*CASES, *API_CASES, *SERVO_CASES]
    assert [case for case in cases if f"| {case} |" not in page] == []


PAGE_HEAD = """# Bad inputs and what they get

Each is a case of `tests/test_errors.py` (which checks one line on stderr and exit status 2);
`{name}` stands for a file the test makes. This page is generated from the cases:
`.venv/bin/python -m tests.test_errors` rewrites it. `--debug` (or `WBVS_DEBUG=1`) keeps the
traceback; Ctrl-C in a command prints one line `interrupted: <what was kept and how to go on>`
and exits with status 130.

| input | command | the line |
|---|---|---|
"""


API_HEAD = """
## The Python API

Each is a case of `tests/test_estimator.py`: `relative_pose` of two rendered views with the one
input changed raises one `ValueError` (the message below), on a tiny model loaded with a tiny
segmenter of the cracker box and the gelatin box (`{pose}`, `{segmenter}`; `no mask and no
segmenter`: the model alone); `next_camera_pose` also refuses a `T_world_cam` that is not rigid
(`2 * np.eye(4)`, a NaN, a 3x3); the last row is `load(...)` itself.

| input | the ValueError |
|---|---|
"""


def without_checkpoint_paths(text: str) -> str:
    """``text`` with the trained checkpoints' paths written as their ``{name}``."""
    for name, path in (trained.cache_info().currsize and trained() or {}).items():
        text = text.replace(str(path), f"{{{name}}}")
    return text


def api_rows() -> list[str]:
    """The API cases' messages, from the tiny models of ``trained``."""
    import numpy as np

    import wbvs_lightning
    from tests.test_estimator import API_CASES, bad_inputs, relative_pose_of_case
    from wbvs_lightning.sim.assets import load_objects
    from wbvs_lightning.sim.scene import ObjectRenderer

    checkpoints = trained()
    estimator = wbvs_lightning.load(checkpoints["pose"], segmenter=checkpoints["segmenter"])
    renderer = ObjectRenderer(load_objects(["003_cracker_box"]), estimator.render)
    rng = np.random.default_rng(5)
    a, b = (renderer.sample_view(0, rng) for _ in range(2))
    K = estimator.render.render_K.numpy().astype(np.float64)
    cases = bad_inputs(a, K)
    rows = []
    for case in API_CASES:
        attempt = functools.partial(relative_pose_of_case, estimator, a, b, K, cases[case][0])
        rows.append(message_row(case, attempt))
    other = checkpoints["mustard_segmenter"]
    rows.append(
        message_row(
            "load with a segmenter of other objects",
            lambda: wbvs_lightning.load(checkpoints["pose"], segmenter=other),
        )
    )
    return rows


SERVO_HEAD = """
## The servo API

Each is a case of `tests/servo/test_api.py` (`ServoConfig`, `Servo`, `load_servo`), which
raises one `ValueError` (the message below); the last row is `load_servo` of the tiny pose model
with a segmenter of other objects.

| input | the ValueError |
|---|---|
"""


def message_row(case: str, attempt) -> str:
    """``| case | the ValueError's message |`` (``(accepted)`` where none is raised)."""
    try:
        attempt()
        message = "(accepted)"
    except ValueError as error:
        message = str(error).replace("|", "\\|")
    return f"| {case} | `{without_checkpoint_paths(message)}` |"


def servo_rows() -> list[str]:
    """The servo API's cases' messages."""
    from tests.servo.test_api import servo_cases
    from wbvs_lightning.servo.api import load_servo

    rows = [message_row(case, make) for case, (make, _) in servo_cases().items()]
    checkpoints = trained()
    other = checkpoints["mustard_segmenter"]
    rows.append(
        message_row(
            "load_servo with a segmenter of other objects",
            lambda: load_servo(checkpoints["pose"], segmenter=other),
        )
    )
    return rows


def errors_page() -> str:
    """``docs/errors.md``: every case's command and the line it prints now."""
    rows = []
    for case, (argv, _, *env) in CASES.items():
        with tempfile.TemporaryDirectory() as folder:
            _, _, lines = run_case(case, Path(folder))
            line = (lines or ["(nothing)"])[0].replace(f"{folder}/", "").replace(folder, ".")
        variables = [f"{key}={value}" for key, value in (env[0] if env else {}).items()]
        command = " ".join([*variables, *argv]).replace(f"{ROOT}/", "")
        line = without_checkpoint_paths(line.replace(f"{ROOT}/", "")).replace("|", "\\|")
        rows.append(f"| {case} | `{command}` | `{line}` |")
    api, servo = api_rows(), servo_rows()
    return (
        PAGE_HEAD
        + "\n".join(rows)
        + "\n"
        + API_HEAD
        + "\n".join(api)
        + "\n"
        + SERVO_HEAD
        + "\n".join(servo)
        + "\n"
    )


if __name__ == "__main__":
    page = ROOT / "docs" / "errors.md"
    page.write_text(errors_page())
    print(f"wrote {page}", file=sys.stderr)
