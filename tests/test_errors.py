"""Bad inputs a user can make: each is one line ``error: ...`` on stderr and exit status 2,
before any long work; ``--debug`` keeps the traceback."""

import json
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


def broken_episodes(tmp_path: Path, name: str, change) -> Path:
    """The shipped episodes file with its first episode (or its scene) changed."""
    content = json.loads((ROOT / "wbvs_lightning" / "servo" / "episodes" / "ycb6.json").read_text())
    change(content)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(content))
    return path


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
    }
    made = {name: broken_episodes(tmp_path, name, change) for name, change in episodes.items()}
    return {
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


def servo_oracle(episodes: str) -> list[str]:
    return ["servo", "--controller", "oracle", "--episodes", episodes]


CASES = {
    "missing config": (["fit", "-c", "sweeps/nowhere.yaml"], "does not exist"),
    "unknown key": (fit("--data.no_such_key=1"), "no_such_key"),
    "wrong type": (fit("--data.render.image_size=abc"), "image_size"),
    "image size too small": (fit("--data.render.image_size=8"), "image_size"),
    "batch size 0": (fit("--data.batch_size=0"), "data.batch_size=0 must be at least 1"),
    "object size out of range": (fit("--data.pair.object_size=2"), "object_size=2"),
    "angles reversed": (fit("--data.pair.min_angle_deg=90", "--data.pair.max_angle_deg=30"), "min"),
    "lambda below 0": (fit("--model.init_args.lambda_geo=-1"), "lambda_geo=-1"),
    "feature_dim not a multiple of 3": (
        fit("--model.init_args.extractor.init_args.feature_dim=10"),
        "multiple of 3",
    ),
    "unknown backbone": (fit("--model.init_args.extractor.init_args.backbone=vgg"), "vgg"),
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
    "servo with a loop setting out of range": (
        ["servo", "--controller", "oracle", "--loop.min_progress", "1.5"],
        "min_progress=1.5 must lie in (0, 1]",
    ),
    "sweep with an empty grid": (["sweep", "{empty_grid}"], "sweep.grid is empty"),
    "sweep with an unknown key": (["sweep", "{unknown_grid}"], "lambda_gep"),
    "sweep with a bad value": (["sweep", "{unknown_grid}", "--jobs", "0"], "--jobs=0"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    argv, expected = CASES[case]
    paths = files(tmp_path)
    argv = [arg.format(**paths) for arg in argv]
    if argv[0] == "fit":
        argv += [f"--data.cache_dir={tmp_path / 'cache'}", f"--trainer.default_root_dir={tmp_path}"]
    if argv[0] == "servo":
        argv += ["--out", str(tmp_path / "servo")]
    if argv[0] == "sweep":
        argv += ["--out", str(tmp_path / "sweeps")]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert exit_info.value.code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert expected in lines[0]


def test_the_matrix_has_every_kind_of_bad_input():
    assert len(CASES) >= 25


def test_debug_keeps_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="must be at least 1"):
        main(fit("--data.batch_size=0", f"--data.cache_dir={tmp_path}", "--debug"))


def test_the_errors_page_lists_every_case():
    page = (ROOT / "docs" / "errors.md").read_text()
    assert [case for case in CASES if f"| {case} |" not in page] == []
