import pytest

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
    (tmp_path / "my_object").mkdir()
    (tmp_path / "my_object" / "textured.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    monkeypatch.setenv(ASSET_ENV_VAR, str(tmp_path))
    assert resolve_asset_root() == tmp_path.resolve()
    assert load_objects(["my_object"])[0].radius == pytest.approx(0.5**0.5, rel=1e-5)
    with pytest.raises(AssetError, match=r"unknown object id\(s\) \['banana'\].*my_object"):
        load_objects(["banana"])


def test_corrupt_mesh_is_named(tmp_path):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "textured.obj").write_bytes(b"\x00\xffnot an obj")
    with pytest.raises(AssetError, match="broken/textured.obj"):
        load_objects(["broken"], tmp_path)
