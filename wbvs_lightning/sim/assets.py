"""Finding and checking the YCB object meshes. No SAPIEN here, so it is cheap to import."""

import hashlib
import os
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..interrupts import interrupts_held
from ..recipe import MESH_SUFFIXES, is_mesh_path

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


SIZE_RANGE_M = (0.01, 1.0)  # bounding-box diagonal of a plausible object, metres


def _has_appearance(mesh) -> bool:
    """A texture image, or colours that are not all one."""
    visual = getattr(mesh, "visual", None)
    material = getattr(visual, "material", None)
    for image in ("image", "baseColorTexture"):
        if getattr(material, image, None) is not None:
            return True
    if getattr(visual, "kind", None) in ("vertex", "face"):
        colors = visual.vertex_colors if visual.kind == "vertex" else visual.face_colors
        return len(np.unique(np.asarray(colors), axis=0)) > 1
    return False


def _missing_textures(mesh_path: Path) -> list[Path]:
    """The texture images that an ``.obj``'s ``.mtl`` files name (``map_Kd``) but that do not
    exist."""
    if mesh_path.suffix.lower() != ".obj":
        return []
    missing = []
    for line in mesh_path.read_text(errors="replace").splitlines():
        if line.startswith("mtllib "):
            library = mesh_path.parent / line.split(maxsplit=1)[1].strip()
            if not library.is_file():
                missing.append(library)
                continue
            for entry in library.read_text(errors="replace").splitlines():
                if entry.strip().startswith("map_Kd "):
                    image = library.parent / entry.split()[-1]
                    if not image.is_file():
                        missing.append(image)
    return missing


@cache
def _mesh_vertices(mesh_path: Path) -> np.ndarray:
    """The mesh's vertices, once it is known to be renderable: faces, finite vertices, and a
    texture or colours to learn from."""
    fix = "replace it with a textured mesh (.obj with its .mtl and image, .glb, .ply)"
    try:
        with interrupts_held():  # trimesh imports its libraries as it loads
            import trimesh

            mesh = trimesh.load(mesh_path, force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for a broken file
        raise AssetError(f"mesh {mesh_path} could not be read ({error}); {fix}") from error
    vertices = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float32)
    if len(getattr(mesh, "faces", ())) == 0 or not np.isfinite(vertices).all():
        raise AssetError(f"mesh {mesh_path} has no faces or no valid vertices; {fix}")
    if not _has_appearance(mesh):
        missing = _missing_textures(mesh_path)
        if missing:
            raise AssetError(
                f"mesh {mesh_path}: its material names the texture {missing[0]}, which is "
                "missing; put the image there (or fix the map_Kd line of the .mtl)"
            )
        raise AssetError(
            f"mesh {mesh_path} has no texture or colours: the model learns from appearance; {fix}"
        )
    return vertices


def _mesh_file(object_id: str, root_or_none: Path | None) -> Path:
    if is_mesh_path(object_id):
        path = Path(object_id).expanduser()
        if not path.is_file():
            raise AssetError(
                f"mesh file {path} not found (data.objects takes packaged ids or paths to mesh "
                f"files ending in {', '.join(MESH_SUFFIXES)})"
            )
        return path.resolve()
    return root_or_none / object_id / MESH_FILE


def load_objects(
    object_ids: list[str], asset_root: str | os.PathLike | None = None
) -> list[ObjectAsset]:
    """Check and describe ``object_ids``: packaged ids (sub-folders of the asset root) or paths
    to mesh files in metres (any format trimesh reads; the id is the file's stem). Raises
    ``AssetError`` naming the bad id or file."""
    if not object_ids:
        raise AssetError("data.objects is empty: name at least one YCB object id or mesh file")
    packaged = [o for o in object_ids if not is_mesh_path(o)]
    root = resolve_asset_root(asset_root) if packaged else None
    if packaged:
        known = available_objects(root)
        unknown = [o for o in packaged if o not in known]
        if unknown:
            raise AssetError(
                f"unknown object id(s) {unknown} in {root}; available: {known} (or a path to"
                " a mesh file)"
            )
    assets = []
    for object_id in object_ids:
        mesh_path = _mesh_file(object_id, root)
        vertices = _mesh_vertices(mesh_path)
        low, high = vertices.min(0), vertices.max(0)
        size = float(np.linalg.norm(high - low))
        if not SIZE_RANGE_M[0] <= size <= SIZE_RANGE_M[1]:
            raise AssetError(
                f"mesh {mesh_path} is {size:.4g} units across (bounding-box diagonal): meshes are"
                f" read in metres and an object should be {SIZE_RANGE_M[0]}-{SIZE_RANGE_M[1]} m;"
                " rescale it (e.g. trimesh's mesh.apply_scale(0.001) for millimetres)"
            )
        name = mesh_path.stem if is_mesh_path(object_id) else object_id
        assets.append(
            ObjectAsset(
                object_id=name,
                mesh_path=mesh_path,
                center=(0.5 * (low + high)).astype(np.float32),
                radius=0.5 * size,
                digest=hashlib.sha1(mesh_path.read_bytes()).hexdigest()[:16],
            )
        )
    ids = [asset.object_id for asset in assets]
    if len(set(ids)) < len(ids):
        raise AssetError(f"data.objects names one object twice ({ids}): give each once")
    return assets
