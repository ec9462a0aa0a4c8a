import subprocess
import sys
from pathlib import Path

import pytest

from tests.meshes import textured_box
from wbvs_lightning.sim.assets import (
    ASSET_ENV_VAR,
    AssetError,
    available_objects,
    load_objects,
    resolve_asset_root,
)


def test_default_root_holds_the_paper_objects():
    root = resolve_asset_root()
    assert {"003_cracker_box", "035_power_drill"} <= set(available_objects(root))


def test_object_geometry(assets):
    cracker = assets[0]
    assert cracker.object_id == "003_cracker_box"
    assert 0.1 < cracker.radius < 0.2  # a 21 cm tall box
    assert cracker.points.shape[1] == 3 and cracker.center[2] == pytest.approx(0.1035, abs=2e-3)


def test_missing_root_explains_how_to_supply_assets(tmp_path, monkeypatch):
    monkeypatch.setenv(ASSET_ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(AssetError, match=ASSET_ENV_VAR):
        resolve_asset_root()
    with pytest.raises(AssetError, match="asset_root"):
        load_objects(["003_cracker_box"], tmp_path / "absent")


def test_env_var_and_unknown_id(tmp_path, monkeypatch):
    textured_box(tmp_path / "my_object" / "textured.obj", extents=(0.3, 0.4, 0.0))
    monkeypatch.setenv(ASSET_ENV_VAR, str(tmp_path))
    assert resolve_asset_root() == tmp_path.resolve()
    assert load_objects(["my_object"])[0].radius == pytest.approx(0.25, rel=1e-5)
    with pytest.raises(AssetError, match=r"unknown object id\(s\) \['banana'\].*my_object"):
        load_objects(["banana"])


def test_corrupt_mesh_is_named(tmp_path):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "textured.obj").write_bytes(b"\x00\xffnot an obj")
    with pytest.raises(AssetError, match="broken/textured.obj"):
        load_objects(["broken"], tmp_path)


@pytest.mark.parametrize("suffix", [".glb", ".obj", ".ply"])
def test_a_mesh_file_is_an_object_named_by_its_stem(tmp_path, suffix):
    path = textured_box(tmp_path / f"my_box{suffix}")
    [box] = load_objects([str(path)])
    assert box.object_id == "my_box" and box.mesh_path == path.resolve()
    assert box.radius == pytest.approx(0.5 * (0.08**2 + 0.05**2 + 0.12**2) ** 0.5, rel=1e-5)
    assert [a.object_id for a in load_objects(["003_cracker_box", str(path)])] == [
        "003_cracker_box",
        "my_box",
    ]


def test_meshes_that_cannot_be_learnt_are_refused_with_the_fix(tmp_path):
    cases = {
        "no faces": (tmp_path / "points.obj", "has no faces"),
        "no texture": (textured_box(tmp_path / "grey.obj", textured=False), "no texture"),
        "millimetres": (textured_box(tmp_path / "mm.glb", (80, 50, 120)), "apply_scale"),
        "missing": (tmp_path / "nowhere.glb", "not found"),
    }
    cases["no faces"][0].write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n")
    for path, message in cases.values():
        with pytest.raises(AssetError, match=message):
            load_objects([str(path)])
    twice = textured_box(tmp_path / "a" / "box.glb")
    with pytest.raises(AssetError, match="twice"):
        load_objects([str(twice), str(textured_box(tmp_path / "b" / "box.glb"))])


CTRL_C_AS_TRIMESH_LOADS_NETWORKX = """
import signal, sys
from pathlib import Path

# a process started with Ctrl-C ignored (a background job) keeps it ignored; a terminal's does not
signal.signal(signal.SIGINT, signal.default_int_handler)

class CtrlCAtNetworkxsShortestPaths:  # the moment of the CI failure
    def find_spec(self, name, path=None, target=None):
        if name == "networkx.algorithms.shortest_paths":
            sys.meta_path.remove(self)
            signal.raise_signal(signal.SIGINT)

sys.meta_path.insert(0, CtrlCAtNetworkxsShortestPaths())
from wbvs_lightning.sim.assets import _mesh_vertices
try:
    _mesh_vertices(Path(sys.argv[1]))
    print("not interrupted")
except KeyboardInterrupt:
    print("interrupted")
import networkx
print(hasattr(networkx, "single_source_shortest_path"))
"""


def test_a_ctrl_c_as_trimesh_loads_its_libraries_interrupts_and_leaves_them_whole(tmp_path):
    mesh = textured_box(tmp_path / "box.glb")
    child = subprocess.run(
        [sys.executable, "-c", CTRL_C_AS_TRIMESH_LOADS_NETWORKX, str(mesh)],
        capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2], timeout=120,
    )  # fmt: skip
    assert child.stdout.split() == ["interrupted", "True"], child.stderr
