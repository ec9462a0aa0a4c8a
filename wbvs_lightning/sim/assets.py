"""Finding and checking the YCB object meshes. No SAPIEN here, so it is cheap to import."""

import hashlib
import os
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

ASSET_ENV_VAR = "WBVS_YCB_ROOT"
MESH_FILE = "textured.obj"
_REPO_ROOT = Path(__file__).resolve().parents[2]


class AssetError(RuntimeError):
    """A missing, unknown or unreadable asset: the message says how to fix it."""


def resolve_asset_root(asset_root: str | os.PathLike | None = None) -> Path:
    """The YCB folder: ``asset_root`` if given, else ``$WBVS_YCB_ROOT``, else
    ``../shared/assets/ycb`` beside the repository (or beside the working directory)."""
    how_to = (
        f"pass data.asset_root=<folder> or set {ASSET_ENV_VAR}=<folder>, where <folder> holds one "
        f"sub-folder per object id with {MESH_FILE} (+ .mtl and texture), as in shared/assets/ycb"
    )
    if asset_root is not None:
        candidates, source = [Path(asset_root)], "asset_root"
    elif os.environ.get(ASSET_ENV_VAR):
        candidates, source = [Path(os.environ[ASSET_ENV_VAR])], ASSET_ENV_VAR
    else:
        relative = Path("shared", "assets", "ycb")
        candidates = [_REPO_ROOT.parent / relative, Path.cwd().parent / relative]
        source = "the default location"
    for candidate in candidates:
        if candidate.is_dir():
            return candidate.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise AssetError(f"YCB assets not found ({source}: {tried}); {how_to}")


def available_objects(root: Path) -> list[str]:
    """Object ids under ``root``: the sub-folders that hold a ``textured.obj``."""
    return sorted(p.parent.name for p in root.glob(f"*/{MESH_FILE}"))


@dataclass(frozen=True)
class ObjectAsset:
    """One object's mesh file and the geometry the rest of the package needs."""

    object_id: str
    mesh_path: Path
    center: np.ndarray  # (3,) bounding-box centre in the object frame, metres
    radius: float  # half of the bounding-box diagonal, metres
    digest: str  # content hash of the mesh file, for cache keys

    @property
    def points(self) -> np.ndarray:
        """``(N, 3)`` mesh vertices in the object frame (metres), for ADD."""
        return _mesh_vertices(self.mesh_path)


@cache
def _mesh_vertices(mesh_path: Path) -> np.ndarray:
    import trimesh

    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False, skip_materials=True)
    except Exception as error:  # trimesh raises many types for a broken file
        raise AssetError(
            f"mesh {mesh_path} could not be read ({error}); replace it with a valid OBJ"
        ) from error
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float32)
    if len(vertices) == 0 or not np.isfinite(vertices).all():
        raise AssetError(f"mesh {mesh_path} has no valid vertices; replace it with a valid OBJ")
    return vertices


def load_objects(
    object_ids: list[str], asset_root: str | os.PathLike | None = None
) -> list[ObjectAsset]:
    """Check and describe ``object_ids``; raises ``AssetError`` naming the bad id or file."""
    if not object_ids:
        raise AssetError("data.objects is empty: name at least one YCB object id")
    root = resolve_asset_root(asset_root)
    known = available_objects(root)
    unknown = [o for o in object_ids if o not in known]
    if unknown:
        raise AssetError(f"unknown object id(s) {unknown} in {root}; available: {known}")
    assets = []
    for object_id in object_ids:
        mesh_path = root / object_id / MESH_FILE
        vertices = _mesh_vertices(mesh_path)
        low, high = vertices.min(0), vertices.max(0)
        assets.append(
            ObjectAsset(
                object_id=object_id,
                mesh_path=mesh_path,
                center=(0.5 * (low + high)).astype(np.float32),
                radius=float(0.5 * np.linalg.norm(high - low)),
                digest=hashlib.sha1(mesh_path.read_bytes()).hexdigest()[:16],
            )
        )
    return assets
