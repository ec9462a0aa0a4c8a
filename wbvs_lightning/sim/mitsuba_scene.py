"""The servo scene through Mitsuba 3, a path tracer no part of the project was fitted to: the
test domain that stands in for a user's camera. It replays any episodes file as
``PandaScene`` does (the same table, object, distractors, occluder, light change and sensor
noise), and the wrist camera's pose comes from the arm's kinematics, not from a simulator.

How its images differ from SAPIEN's (``docs/servo.md``): light is path traced (``max_depth``
bounces: light bounced off the table and between objects, the ambient term occluded by the
table and the neighbours); the scene light is a distant sphere of ``light_radius_deg`` angular
radius, so shadows are soft and cast by the object and its neighbours; surfaces are
Lambertian; ``samples`` Monte Carlo samples a pixel leave their noise in the image; a Gaussian
pixel filter softens edges; the output is sRGB-encoded. The mask and depth are Mitsuba's own
ray casts through the pixel centres (the mask of the object's mesh, depth along the optical
axis of whatever is hit, 0 where nothing is).

World frame as in ``robot``: the robot base, z up, the table top at z = 0; camera poses are
OpenCV ``T_world_cam`` (x right, y down, z forward). Mitsuba's camera looks along its +z with
+x to the left and +y up: ``T_world_mitsuba = T_world_cam @ diag(-1, -1, 1, 1)``.
"""

import glob
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..perturbations import (
    SCENE_AMBIENT,
    SCENE_DIRECTIONAL,
    SCENE_LIGHT_DIRECTION,
    LightChange,
    Occluder,
    Perturbation,
    add_sensor_noise,
    noise_rng,
    occluder_transform,
)
from ..recipe import View
from .assets import AssetError, ObjectAsset, load_objects
from .kinematics import PandaKinematics
from .props import TABLE_COLOR, table_box
from .robot import RobotSceneConfig

VARIANT = "llvm_ad_rgb"  # vectorised on the CPU; its ray casts give the mask and depth
LLVM_ENV_VAR = "DRJIT_LIBLLVM_PATH"
MIN_LLVM = 16  # Dr.Jit's code for LLVM 15 aborts the process ("Cannot select: fminimum")
CV_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])
LIGHT_DISTANCE_M = 10.0


class RendererMissing(RuntimeError):
    """Mitsuba, or the LLVM its CPU backend compiles with, is not installed: the message says
    how to install it."""


@dataclass(frozen=True)
class PathTracing:
    """How Mitsuba renders: ``samples`` a pixel, ``max_depth`` path length (2: direct light
    only), the scene light's angular radius (its shadows' softness)."""

    samples: int = 16
    max_depth: int = 4
    light_radius_deg: float = 3.0

    def __post_init__(self) -> None:
        if not 1 <= self.samples <= 4096:
            raise ValueError(f"samples={self.samples!r} must be 1..4096 a pixel")
        if not 2 <= self.max_depth <= 64:
            raise ValueError(f"max_depth={self.max_depth!r} must be 2..64 (2: direct light)")
        if not 0.1 <= self.light_radius_deg <= 30.0:
            raise ValueError(f"light_radius_deg={self.light_radius_deg!r} must be 0.1..30 deg")


def find_llvm() -> str:
    """The LLVM library Dr.Jit's CPU backend loads: ``$DRJIT_LIBLLVM_PATH`` if set, else the
    newest ``libLLVM-<N>.so`` with ``N >= 16`` in the system's library folders."""
    if os.environ.get(LLVM_ENV_VAR):
        if not Path(os.environ[LLVM_ENV_VAR]).is_file():
            raise RendererMissing(
                f"{LLVM_ENV_VAR}={os.environ[LLVM_ENV_VAR]} is not a file: point it at a "
                f"libLLVM.so of version {MIN_LLVM} or newer, or unset it to search the system's"
            )
        return os.environ[LLVM_ENV_VAR]
    found = {}
    for pattern in (
        "/usr/lib/*/libLLVM-*.so*",
        "/usr/lib/libLLVM-*.so*",
        "/usr/lib/llvm-*/lib/libLLVM*.so*",
    ):
        for path in glob.glob(pattern):
            digits = "".join(c if c.isdigit() else " " for c in Path(path).name).split()
            if digits and int(digits[0]) >= MIN_LLVM:
                found.setdefault(int(digits[0]), path)
    if not found:
        raise RendererMissing(
            f"Mitsuba's CPU backend needs LLVM >= {MIN_LLVM} and none was found (on Debian 12: "
            f"apt-get install libllvm19, as scripts/setup.sh does); or set {LLVM_ENV_VAR} to a "
            "libLLVM.so of version 16 or newer"
        )
    return found[max(found)]


def import_mitsuba():
    """Mitsuba with its vectorised CPU variant set (once a process), rendering on as many
    threads as ``OMP_NUM_THREADS`` says where it is set (Dr.Jit's pool takes every core
    otherwise, which starves a job beside it)."""
    os.environ[LLVM_ENV_VAR] = find_llvm()
    try:
        import mitsuba as mi
    except ImportError as error:
        raise RendererMissing(
            f"the Mitsuba world needs the mitsuba package ({error}): pip install mitsuba "
            "(scripts/setup.sh installs it)"
        ) from error
    if mi.variant() != VARIANT:
        mi.set_variant(VARIANT)
    threads = os.environ.get("OMP_NUM_THREADS", "")
    if threads.isdigit() and int(threads) > 0:
        import drjit

        drjit.set_thread_count(int(threads))
    return mi


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """uint8 sRGB of linear RGB (clipped to [0, 1])."""
    linear = np.clip(linear, 0.0, 1.0)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    return (encoded * 255 + 0.5).astype(np.uint8)


class MitsubaScene:
    """A ``servo.world.World`` rendered by Mitsuba: the table, ``asset`` at the config's
    ``object_position`` and a staged episode's perturbation, seen by the wrist camera at the
    arm's joints. The arm itself is not drawn (``render_robot`` must be false)."""

    def __init__(
        self,
        asset: ObjectAsset,
        config: RobotSceneConfig = RobotSceneConfig(),
        tracing: PathTracing = PathTracing(),
        urdf_path: str | os.PathLike | None = None,
        asset_root: str | os.PathLike | None = None,
    ) -> None:
        if config.render_robot:
            raise ValueError("the Mitsuba world does not draw the arm: set render_robot false")
        self.asset, self.config, self.tracing = asset, config, tracing
        self.asset_root = asset_root
        self.kinematics = PandaKinematics(urdf_path)
        self.mi = import_mitsuba()
        self._object = self._mesh(asset, self.T_world_object)
        self._table = self._build_table()
        self.perturbation: Perturbation | None = None
        self._distractors: list[object] = []
        self._renders = 0

    @property
    def T_world_object(self) -> np.ndarray:
        """The object's frame (``RobotSceneConfig.T_world_object``)."""
        return self.config.T_world_object

    def _mesh(self, asset: ObjectAsset, T_world_object: np.ndarray):
        folder = Path(asset.mesh_path).parent
        textures = sorted(folder.glob("*.png")) + sorted(folder.glob("*.jpg"))
        if not textures:
            raise AssetError(
                f"{folder} has no texture image (.png or .jpg) beside {asset.mesh_path.name}"
            )
        return self.mi.load_dict(
            {
                "type": "obj",
                "filename": str(asset.mesh_path),
                "to_world": self.mi.ScalarTransform4f(np.asarray(T_world_object, np.float64)),
                "bsdf": {
                    "type": "diffuse",
                    "reflectance": {"type": "bitmap", "filename": str(textures[0])},
                },
            }
        )

    def _build_table(self):
        centre, half = table_box()
        transform = np.diag([*half, 1.0])
        transform[:3, 3] = centre
        return self.mi.load_dict(
            {
                "type": "cube",
                "to_world": self.mi.ScalarTransform4f(transform),
                "bsdf": {
                    "type": "diffuse",
                    "reflectance": {"type": "rgb", "value": list(TABLE_COLOR)},
                },
            }
        )

    def stage(self, perturbation: Perturbation | None) -> None:
        """Set the scene for an episode: its distractors on the table, its occluder, light and
        noise; ``None``: the scene alone. The Monte Carlo seeds restart, so an episode renders
        the same images every time."""
        self.perturbation = perturbation
        self._renders = 0
        distractors = [] if perturbation is None else perturbation.distractors
        ids = sorted({d.object_id for d in distractors})
        assets = {a.object_id: a for a in load_objects(ids, self.asset_root)} if ids else {}
        self._distractors = [self._mesh(assets[d.object_id], d.transform()) for d in distractors]

    def render(self, q: np.ndarray, step: int | None = None, image_size: int | None = None) -> View:
        """The wrist camera's view at joints ``q`` ``(7,)``: sRGB uint8 RGB, the object's mask,
        depth along the optical axis (metres, 0 where no surface is hit), the OpenCV pose.
        ``step`` ``None``: the target image under the scene's light; ``k``: current image
        ``k`` under the staged light change and occluder. Staged sensor noise goes on both."""
        T_world_cam = self.kinematics.camera_pose(np.asarray(q, np.float64))
        return self.render_at(T_world_cam, step, image_size)

    def render_at(
        self, T_world_cam: np.ndarray, step: int | None = None, image_size: int | None = None
    ) -> View:
        """``render`` from a free-flying camera at ``T_world_cam`` ``(4, 4)`` (OpenCV, world
        frame), with no arm to carry it."""
        size = image_size or self.config.image_size
        T_world_cam = np.asarray(T_world_cam, np.float64)
        perturbation = self.perturbation
        light = None if perturbation is None or step is None else perturbation.light
        occluder = None
        if perturbation is not None and perturbation.occluder is not None and step is not None:
            point = perturbation.occluder.image_point(step)
            if point is not None:
                occluder = (perturbation.occluder, point)
        scene = self.mi.load_dict(self._scene_dict(T_world_cam, size, light, occluder))
        self._renders += 1
        seed = (
            self._renders + 7919 * (0 if perturbation is None else int(perturbation.seed))
        ) % 2**31
        rgb = srgb_encode(np.asarray(self.mi.render(scene, seed=seed)))
        mask, depth = self._cast(scene, T_world_cam, size)
        if perturbation is not None and perturbation.noise is not None:
            image = 0 if step is None else step + 1
            rgb, depth = add_sensor_noise(
                rgb, depth, perturbation.noise, noise_rng(perturbation.seed, image)
            )
        return View(rgb, mask, depth, T_world_cam.astype(np.float32))

    def _scene_dict(self, T_world_cam, size, light: LightChange | None, occluder) -> dict:
        mi = self.mi
        if light is None:
            ambient, directional = np.full(3, SCENE_AMBIENT), np.full(3, SCENE_DIRECTIONAL)
            direction = np.asarray(SCENE_LIGHT_DIRECTION, np.float64)
        else:
            (ambient, directional), direction = (
                light.colors(),
                np.asarray(light.direction, np.float64),
            )
        direction = direction / np.linalg.norm(direction)
        # A rasteriser's directional light of colour c lights a Lambertian albedo a as a * c *
        # cos: irradiance pi * c. A sphere of angular radius r gives pi * L * sin(r)^2 of it.
        sin_radius = math.sin(math.radians(self.tracing.light_radius_deg))
        centre = np.append(self.T_world_object[:2, 3], 0.0) - LIGHT_DISTANCE_M * direction
        scene = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": self.tracing.max_depth},
            "sensor": {
                "type": "perspective",
                "fov": self.config.fov_deg,
                "fov_axis": "x",
                "near_clip": 0.01,
                "far_clip": 10.0,
                "to_world": mi.ScalarTransform4f(T_world_cam @ CV_TO_MITSUBA),
                "film": {
                    "type": "hdrfilm",
                    "width": size,
                    "height": size,
                    "pixel_format": "rgb",
                    "rfilter": {"type": "gaussian"},
                },
                "sampler": {"type": "independent", "sample_count": self.tracing.samples},
            },
            "ambient": {"type": "constant", "radiance": {"type": "rgb", "value": ambient.tolist()}},
            "light": {
                "type": "sphere",
                "center": centre.tolist(),
                "radius": LIGHT_DISTANCE_M * sin_radius,
                "emitter": {
                    "type": "area",
                    "radiance": {"type": "rgb", "value": (directional / sin_radius**2).tolist()},
                },
            },
            "table": self._table,
            "object": self._object,
        }
        for index, mesh in enumerate(self._distractors):
            scene[f"distractor_{index}"] = mesh
        if occluder is not None:
            scene |= self._occluder_shapes(*occluder, T_world_cam)
        return scene

    def _occluder_shapes(self, occluder: Occluder, point, T_world_cam) -> dict:
        """The occluder at image ``point``, ``depth_m`` in front of the camera (its long axis the
        camera's x turned by ``angle``), as Mitsuba shapes of its colour."""
        mi = self.mi
        pose = occluder_transform(occluder, point, T_world_cam, self.config.K)
        size = occluder.size_m(self.config.fov_deg)
        bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(occluder.color)}}

        def at(local: np.ndarray) -> "mi.ScalarTransform4f":
            return mi.ScalarTransform4f(pose @ local)

        if occluder.shape == "sphere":
            return {
                "occluder": {
                    "type": "sphere",
                    "to_world": at(np.diag([size / 2] * 3 + [1.0])),
                    "bsdf": bsdf,
                }
            }
        if occluder.shape == "box":
            return {
                "occluder": {
                    "type": "cube",
                    "to_world": at(np.diag([size, size / 2, size / 4, 1.0])),
                    "bsdf": bsdf,
                }
            }
        # a capsule along x: a cylinder of half length ``size`` and two spherical caps
        along_x = np.array([[0.0, 0, 1, -size], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]])
        shapes = {
            "occluder": {
                "type": "cylinder",
                "radius": size / 2,
                "p0": [0, 0, 0],
                "p1": [0, 0, 2 * size],
                "to_world": at(along_x),
                "bsdf": bsdf,
            }
        }
        for end in (-1, 1):
            cap = np.diag([size / 2] * 3 + [1.0])
            cap[0, 3] = end * size
            shapes[f"occluder_cap{end}"] = {"type": "sphere", "to_world": at(cap), "bsdf": bsdf}
        return shapes

    def _cast(self, scene, T_world_cam: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        """The object's mask and the depth along the optical axis, from one ray through each
        pixel centre."""
        mi = self.mi
        v, u = np.mgrid[0:size, 0:size].astype(np.float64) + 0.5
        pixels = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        in_camera = np.linalg.solve(
            np.asarray(self.config.with_image_size(size).K, np.float64), pixels
        )
        in_camera /= np.linalg.norm(in_camera, axis=0)
        directions = T_world_cam[:3, :3] @ in_camera
        origin = T_world_cam[:3, 3]
        rays = mi.Ray3f(
            mi.Point3f(*(np.full(u.size, c, np.float32) for c in origin)),
            mi.Vector3f(*(d.astype(np.float32) for d in directions)),
        )
        hit = scene.ray_intersect(rays)
        valid = np.asarray(hit.is_valid())
        on_object = np.asarray(hit.shape == mi.ShapePtr(self._object)) & valid
        depth = np.where(valid, np.asarray(hit.t) * in_camera[2], 0.0)
        return on_object.reshape(size, size), depth.reshape(size, size).astype(np.float32)
