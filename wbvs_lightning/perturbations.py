"""What an episode may change in the servo scene besides its poses: the current images' light,
distractor objects on the table, an occluder crossing the current views, sensor noise, and an
error in the controller's intrinsics. Every value is drawn once, when the episode is made, and
stored in the episodes file, so a file replays exactly; the noise images are drawn from the
episode's ``seed`` and the image's index (``noise_rng``). This module is the format and the noise
(pure numpy); ``sim.draw`` draws the values, ``sim.robot.PandaScene`` stages them.

Frames: positions are metres in the world (= robot base) frame, table top at z = 0; image
points are normalised ``(u, v)`` in ``[0, 1]`` of the image width and height (OpenCV axes: u
right, v down).
"""

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch

PERTURBATION_KINDS = ("light", "distractors", "occluder", "noise", "intrinsics")
OCCLUDER_KINDS = ("capsule", "box", "sphere")
# the servo scene's own light, which every target image keeps
SCENE_AMBIENT = 0.4
SCENE_DIRECTIONAL = 0.7
SCENE_LIGHT_DIRECTION = (0.3, 0.2, -1.0)
TABLE_X, TABLE_Y = (-0.1, 1.1), (-0.8, 0.8)  # the table top's extent, world frame
ROBOT_CLEARANCE_X = 0.25  # nothing stands nearer the robot's base than this


class PerturbationError(ValueError):
    """A perturbation that cannot be staged or was stored wrong: the message names the field."""


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """``(3,)`` linear RGB of a black body at ``kelvin`` (1000-40000 K; Tanner Helland's fit of
    the CIE data), scaled to unit luminance (Rec. 709 weights), so that colour and intensity
    stay apart."""
    t = float(np.clip(kelvin, 1000.0, 40000.0)) / 100.0
    red = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    green = (
        99.4708025861 * math.log(t) - 161.1195681661
        if t <= 66
        else 288.1221695283 * (t - 60) ** -0.0755148492
    )
    blue = (
        255.0
        if t >= 66
        else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    )
    srgb = np.clip(np.array([red, green, blue]) / 255.0, 0.0, 1.0)
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return linear / float(linear @ np.array([0.2126, 0.7152, 0.0722]))


@dataclass(frozen=True)
class LightChange:
    """The current images' light: the scene's ambient and directional light times
    ``intensity``, coloured as a black body at ``kelvin``, the directional light shining along
    ``direction`` (world frame, unit, pointing down)."""

    intensity: float
    kelvin: float
    direction: tuple[float, float, float]

    def colors(self) -> tuple[np.ndarray, np.ndarray]:
        """Ambient and directional RGB."""
        rgb = self.intensity * kelvin_to_rgb(self.kelvin)
        return SCENE_AMBIENT * rgb, SCENE_DIRECTIONAL * rgb


@dataclass(frozen=True)
class Distractor:
    """Another object standing on the table: its frame at ``position`` (x, y), turned by
    ``yaw`` (rad) about the vertical."""

    object_id: str
    position: tuple[float, float]
    yaw: float

    def transform(self) -> np.ndarray:
        """``T_world_object`` ``(4, 4)``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        matrix = np.eye(4)
        matrix[:2, :2] = [[c, -s], [s, c]]
        matrix[:2, 3] = self.position
        return matrix


@dataclass(frozen=True)
class Occluder:
    """A shape ``depth_m`` in front of the camera that crosses the current views from image
    point ``start`` to ``end`` over ``steps`` images, the first being current image
    ``first_step`` (0: the start image). Its thickness covers ``width_fraction`` of the
    image width; ``angle`` (rad) turns its long axis in the image."""

    shape: str
    width_fraction: float
    depth_m: float
    first_step: int
    steps: int
    start: tuple[float, float]
    end: tuple[float, float]
    angle: float
    color: tuple[float, float, float]

    def image_point(self, step: int) -> tuple[float, float] | None:
        """Where it is in current image ``step``, or ``None`` when it is out of the episode."""
        if not self.first_step <= step < self.first_step + self.steps:
            return None
        t = (step - self.first_step) / max(self.steps - 1, 1)
        return tuple(float(a + t * (b - a)) for a, b in zip(self.start, self.end, strict=True))

    def size_m(self, fov_deg: float) -> float:
        """Its thickness in metres: ``width_fraction`` of the image width at ``depth_m``."""
        return self.width_fraction * 2 * self.depth_m * math.tan(math.radians(fov_deg) / 2)


def occluder_transform(
    occluder: Occluder, point: tuple[float, float], T_world_cam: np.ndarray, K
) -> np.ndarray:
    """``(4, 4)`` world pose of ``occluder`` seen at image point ``point`` (fractions of the
    image's width and height) of the camera at OpenCV ``T_world_cam`` with intrinsics ``K``
    ``(3, 3)`` (square image), ``depth_m`` in front of it, its long axis turned by ``angle``."""
    K = np.asarray(K, np.float64)
    size = 2 * K[0, 2]
    in_camera = np.linalg.solve(K, [point[0] * size, point[1] * size, 1.0]) * occluder.depth_m
    c, s = math.cos(occluder.angle), math.sin(occluder.angle)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotation = np.asarray(T_world_cam, np.float64)[:3, :3]
    matrix = np.eye(4)
    matrix[:3, :3] = rotation @ turn
    matrix[:3, 3] = rotation @ in_camera + np.asarray(T_world_cam, np.float64)[:3, 3]
    return matrix


@dataclass(frozen=True)
class SensorNoise:
    """An RGB-D camera's noise: Gaussian RGB noise of ``rgb_sigma`` grey levels; depth noise of
    standard deviation ``depth_k * z**2`` (a structured-light camera's); no depth within
    ``edge_hole_px`` px of a depth edge (a jump of over ``EDGE_JUMP_M``) and at a random
    ``dropout`` share of the pixels."""

    rgb_sigma: float
    depth_k: float
    edge_hole_px: int
    dropout: float


EDGE_JUMP_M = 0.02


@dataclass(frozen=True)
class IntrinsicsError:
    """The controller's ``K`` against the camera's: focal lengths times ``focal_scale`` (x, y)
    and the principal point moved by ``center_shift`` (fractions of the image width, height)."""

    focal_scale: tuple[float, float]
    center_shift: tuple[float, float]

    def apply(self, K: np.ndarray, image_size: int) -> np.ndarray:
        wrong = np.array(K, dtype=np.float64, copy=True)
        wrong[0, 0] *= self.focal_scale[0]
        wrong[1, 1] *= self.focal_scale[1]
        wrong[:2, 2] += np.asarray(self.center_shift) * image_size
        return wrong


@dataclass(frozen=True)
class Perturbation:
    """What an episode changes; ``None`` / empty: that kind is absent. ``seed`` draws the
    noise images."""

    seed: int
    light: LightChange | None = None
    distractors: tuple[Distractor, ...] = ()
    occluder: Occluder | None = None
    noise: SensorNoise | None = None
    intrinsics: IntrinsicsError | None = None

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds present, in ``PERTURBATION_KINDS`` order."""
        return tuple(kind for kind in PERTURBATION_KINDS if getattr(self, kind))

    def to_json(self) -> dict:
        """JSON-ready: lists for tuples, ``kinds`` first."""

        def listed(value):
            if isinstance(value, dict):
                return {k: listed(v) for k, v in value.items()}
            return [listed(v) for v in value] if isinstance(value, tuple | list) else value

        return {"kinds": list(self.kinds), **listed(asdict(self))}

    @classmethod
    def from_json(cls, raw, where: str) -> "Perturbation":
        """Read what ``to_json`` wrote; ``PerturbationError`` naming the bad field."""
        if not isinstance(raw, dict):
            raise PerturbationError(f"{where}: 'perturbation' must be an object")
        known = {f.name for f in fields(cls)} | {"kinds"}
        if unknown := sorted(set(raw) - known):
            raise PerturbationError(f"{where}: unknown perturbation key(s) {unknown}")
        seed = raw.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise PerturbationError(f"{where}: perturbation.seed must be an integer")
        parts = {
            "light": LightChange,
            "occluder": Occluder,
            "noise": SensorNoise,
            "intrinsics": IntrinsicsError,
        }
        values = {
            name: None if raw.get(name) is None else _build(kind, raw[name], f"{where}: {name}")
            for name, kind in parts.items()
        }
        if not isinstance(raw.get("distractors", []), list):
            raise PerturbationError(f"{where}: distractors must be a list")
        distractors = tuple(
            _build(Distractor, d, f"{where}: distractor {i}")
            for i, d in enumerate(raw.get("distractors", []))
        )
        perturbation = cls(seed=seed, distractors=distractors, **values)
        check_perturbation(perturbation, where)
        if "kinds" in raw and list(raw["kinds"]) != list(perturbation.kinds):
            raise PerturbationError(
                f"{where}: perturbation.kinds {raw['kinds']} do not match its fields "
                f"{list(perturbation.kinds)}"
            )
        return perturbation


def _build(kind, raw, where: str):
    """A frozen dataclass from a JSON object, lists as tuples, numbers checked finite."""
    names = {f.name for f in fields(kind)}
    if not isinstance(raw, dict) or set(raw) != names:
        raise PerturbationError(f"{where} must be an object with the keys {sorted(names)}")

    def tupled(value):
        return tuple(tupled(v) for v in value) if isinstance(value, list) else value

    values = {k: tupled(v) for k, v in raw.items()}
    for key, value in values.items():
        numbers = np.asarray(value if key not in ("object_id", "shape") else 0, dtype=object)
        try:
            finite = np.isfinite(numbers.astype(np.float64)).all()
        except (TypeError, ValueError):
            finite = False
        if not finite:
            raise PerturbationError(f"{where}: {key}={value!r} must be finite numbers")
    return kind(**values)


def check_perturbation(perturbation: Perturbation, where: str = "perturbation") -> None:
    """``PerturbationError`` for values no scene can stage."""
    light, occluder = perturbation.light, perturbation.occluder
    noise, intrinsics = perturbation.noise, perturbation.intrinsics
    problems = []
    if light is not None:
        if not (
            light.intensity > 0 and 1000 <= light.kelvin <= 40000 and len(light.direction) == 3
        ):
            problems.append("light needs intensity > 0, kelvin in 1000..40000, a 3D direction")
        elif np.linalg.norm(light.direction) < 1e-6:
            problems.append("light.direction must not be zero")
    if occluder is not None and not (
        occluder.shape in OCCLUDER_KINDS
        and 0 < occluder.width_fraction < 1
        and occluder.depth_m > 0.02
        and occluder.first_step >= 0
        and occluder.steps >= 1
        and len(occluder.start) == len(occluder.end) == 2
        and len(occluder.color) == 3
    ):
        problems.append(
            f"occluder needs shape in {OCCLUDER_KINDS}, 0 < width_fraction < 1, depth_m > "
            "0.02, first_step >= 0, steps >= 1, 2D start and end, an RGB color"
        )
    if noise is not None and not (
        noise.rgb_sigma >= 0
        and noise.depth_k >= 0
        and noise.edge_hole_px >= 0
        and 0 <= noise.dropout < 1
    ):
        problems.append("noise needs rgb_sigma, depth_k, edge_hole_px >= 0 and 0 <= dropout < 1")
    if intrinsics is not None and not (
        len(intrinsics.focal_scale) == len(intrinsics.center_shift) == 2
        and min(intrinsics.focal_scale) > 0
    ):
        problems.append("intrinsics needs two positive focal_scale values and two center_shift")
    if any(len(d.position) != 2 for d in perturbation.distractors):
        problems.append("a distractor's position must be (x, y)")
    if problems:
        raise PerturbationError(f"{where}: " + "; ".join(problems))


def noise_rng(seed: int, image: int) -> np.random.Generator:
    """The noise of image ``image`` of an episode: 0 the target image, ``k + 1`` current image
    ``k``."""
    return np.random.default_rng([seed, image, 0x5E45])


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    grown = mask.copy()
    for _ in range(radius):
        step = grown.copy()
        step[1:] |= grown[:-1]
        step[:-1] |= grown[1:]
        step[:, 1:] |= grown[:, :-1]
        step[:, :-1] |= grown[:, 1:]
        grown = step
    return grown


def depth_edges(depth: np.ndarray, jump_m: float = EDGE_JUMP_M) -> np.ndarray:
    """``(H, W)`` bool: pixels next to a depth jump of over ``jump_m`` (or to no depth)."""
    padded = np.pad(depth, 1, mode="edge")
    edges = np.zeros(depth.shape, dtype=bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        shifted = padded[1 + dy : 1 + dy + depth.shape[0], 1 + dx : 1 + dx + depth.shape[1]]
        other = padded[1 - dy : 1 - dy + depth.shape[0], 1 - dx : 1 - dx + depth.shape[1]]
        edges |= (np.abs(shifted - depth) > jump_m) | (np.abs(other - depth) > jump_m)
    return edges


# standard normal quantiles at the centres of 2**16 equal-probability bins (|z| <= 4.3)
_NORMAL_QUANTILES = (
    torch.special.ndtri((torch.arange(2**16, dtype=torch.float64) + 0.5) / 2**16)
    .numpy()
    .astype(np.float32)
)


def _quantile_indices(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Equally likely indices into ``_NORMAL_QUANTILES``, 16-bit integers of ``shape``."""
    return rng.integers(0, 2**16, size=shape, dtype=np.uint16)


def standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal float32 samples of ``shape``, quantised to 2**16 equally likely values:
    drawn as 16-bit integers, several times cheaper than ``rng.standard_normal`` for the
    images of every render."""
    return _NORMAL_QUANTILES[_quantile_indices(rng, shape)]


def add_rgb_noise(rgb: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of a uint8 RGB image ``(H, W, 3)``: Gaussian, ``rgb_sigma`` grey levels,
    rounded (``standard_normal``'s samples, as whole grey levels)."""
    levels = np.rint(noise.rgb_sigma * _NORMAL_QUANTILES).astype(np.int16)
    offsets = levels[_quantile_indices(rng, rgb.shape)]
    return np.clip(rgb.astype(np.int16) + offsets, 0, 255).astype(np.uint8)


def add_sensor_noise(
    rgb: np.ndarray, depth: np.ndarray, noise: SensorNoise, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy copies of a uint8 RGB ``(H, W, 3)`` and a depth image ``(H, W)`` (metres, 0: none)."""
    noisy_rgb = add_rgb_noise(rgb, noise, rng)
    valid = depth > 0
    scale = np.float32(noise.depth_k) * depth * depth
    noisy_depth = depth + standard_normal(rng, depth.shape) * scale
    holes = _dilate(depth_edges(depth), noise.edge_hole_px) if noise.edge_hole_px else 0
    holes = holes | (rng.random(depth.shape) < noise.dropout)
    return noisy_rgb, np.where(valid & ~holes, noisy_depth, 0.0).astype(np.float32)
