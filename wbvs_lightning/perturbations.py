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

        return {"kinds": list(self.kinds), **listed(asdict(self))}

    @classmethod
    def from_json(cls, raw, where: str) -> "Perturbation":
        """Read what ``to_json`` wrote; ``PerturbationError`` naming the bad field."""
        if not isinstance(raw, dict):
            raise PerturbationError(f"{where}: 'perturbation' must be an object")
        known = {f.name for f in fields(cls)} | {"kinds"}
        if unknown := sorted(set(raw) - known):
            raise PerturbationError(f"{where}: unknown perturbation key(s) {unknown}")
        seed = SEED.read(raw.get("seed"), f"{where}: perturbation.seed")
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
            raise PerturbationError(f"{where}: perturbation.distractors must be a list")
        distractors = tuple(
            _build(Distractor, d, f"{where}: distractor {i}")
            for i, d in enumerate(raw.get("distractors", []))
        )
        kinds = raw.get("kinds", [])
        if not isinstance(kinds, list) or not all(isinstance(k, str) for k in kinds):
            raise PerturbationError(
                f"{where}: perturbation.kinds={kinds!r} must be a list of names"
            )
        perturbation = cls(seed=seed, distractors=distractors, **values)
        _check_scene_rules(perturbation, where)  # every field was read by its Field above
        if "kinds" in raw and list(raw["kinds"]) != list(perturbation.kinds):
            raise PerturbationError(
                f"{where}: perturbation.kinds {raw['kinds']} do not match its fields "
                f"{list(perturbation.kinds)}"
            )
        return perturbation


@dataclass(frozen=True)
class Field:
    """One stored value's type and range: a number (``float``; an integer is one too), an
    ``int`` or a ``str``; ``size`` numbers in a list when given; within ``low``..``high``
    (open at an end whose ``open_low`` / ``open_high`` is set); a ``str`` one of ``choices``
    when given, else not empty."""

    kind: type
    low: float = -math.inf
    high: float = math.inf
    size: int | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()

    def describe(self) -> str:
        if self.kind is str:
            return f"one of {', '.join(self.choices)}" if self.choices else "a name"
        what = "an integer" if self.kind is int else "a number"
        if self.size is not None:
            what = f"{self.size} numbers in a list, each"
        if math.isinf(self.low) and math.isinf(self.high):
            return f"{what} (finite)"
        return (
            f"{what} in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}"
            f"{')' if self.open_high else ']'}"
        )

    def _scalar_ok(self, value) -> bool:
        if self.kind is str:
            return isinstance(value, str) and (
                value in self.choices if self.choices else value != ""
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.kind is int and not isinstance(value, int):
            return False
        above = value > self.low if self.open_low else value >= self.low
        below = value < self.high if self.open_high else value <= self.high
        return math.isfinite(value) and above and below

    def read(self, value, path: str):
        """``value`` (a list as a tuple) when it fits; else ``PerturbationError`` naming
        ``path``."""
        if self.size is None:
            ok = self._scalar_ok(value)
        else:
            ok = isinstance(value, list | tuple) and len(value) == self.size
            ok = ok and all(self._scalar_ok(v) for v in value)
        if not ok:
            raise PerturbationError(f"{path}={value!r} must be {self.describe()}")
        return tuple(value) if self.size is not None else value


MAX_STEP = 1000  # no episode runs longer than this many steps
# every stored field: its type, shape and range (the drawn values lie well inside)
SCHEMA: dict[type, dict[str, Field]] = {
    LightChange: {
        "intensity": Field(float, 0.0, 10.0, open_low=True),
        "kelvin": Field(float, 1000.0, 40000.0),
        "direction": Field(float, -1.0, 1.0, size=3),
    },
    Distractor: {
        "object_id": Field(str),
        "position": Field(float, -2.0, 2.0, size=2),
        "yaw": Field(float, -4 * math.pi, 4 * math.pi),
    },
    Occluder: {
        "shape": Field(str, choices=OCCLUDER_KINDS),
        "width_fraction": Field(float, 0.0, 1.0, open_low=True, open_high=True),
        "depth_m": Field(float, 0.02, 2.0, open_low=True),
        "first_step": Field(int, 0, MAX_STEP),
        "steps": Field(int, 1, MAX_STEP),
        "start": Field(float, -1.0, 2.0, size=2),
        "end": Field(float, -1.0, 2.0, size=2),
        "angle": Field(float, -4 * math.pi, 4 * math.pi),
        "color": Field(float, 0.0, 1.0, size=3),
    },
    SensorNoise: {
        "rgb_sigma": Field(float, 0.0, 64.0),
        "depth_k": Field(float, 0.0, 0.1),
        "edge_hole_px": Field(int, 0, 16),
        "dropout": Field(float, 0.0, 1.0, open_high=True),
    },
    IntrinsicsError: {
        "focal_scale": Field(float, 0.5, 2.0, size=2),
        "center_shift": Field(float, -0.25, 0.25, size=2),
    },
}
SEED = Field(int, 0, 2**63 - 1)


def _build(kind: type, raw, where: str):
    """A frozen dataclass of ``SCHEMA`` from its JSON object, every field read by its
    ``Field``."""
    schema = SCHEMA[kind]
    if not isinstance(raw, dict) or set(raw) != set(schema):
        raise PerturbationError(f"{where} must be an object with the keys {sorted(schema)}")
    return kind(**{key: field.read(raw[key], f"{where}.{key}") for key, field in schema.items()})


def check_perturbation(perturbation: Perturbation, where: str = "perturbation") -> None:
    """``PerturbationError`` naming the field for a value ``SCHEMA`` does not allow or no scene
    can stage (``_check_scene_rules``): what ``from_json`` refuses, for a perturbation built in
    code (``save_episodes`` checks every one before it writes)."""
    SEED.read(perturbation.seed, f"{where}: perturbation.seed")
    parts = [(name, getattr(perturbation, name)) for name in ("light", "occluder", "noise")]
    parts += [("intrinsics", perturbation.intrinsics)]
    parts += [(f"distractor {i}", d) for i, d in enumerate(perturbation.distractors)]
    for name, part in parts:
        if part is not None:
            for key, field in SCHEMA[type(part)].items():
                field.read(listed(getattr(part, key)), f"{where}: {name}.{key}")
    _check_scene_rules(perturbation, where)


def _check_scene_rules(perturbation: Perturbation, where: str) -> None:
    """The rules across fields: a light from below the table, a distractor off the table or
    listed twice."""
    light = perturbation.light
    if light is not None and not light.direction[2] < -0.05:
        raise PerturbationError(
            f"{where}: light.direction={list(light.direction)} must point down (z < -0.05): "
            "a light from below the table lights nothing the camera sees"
        )
    for index, distractor in enumerate(perturbation.distractors):
        x, y = distractor.position
        if not (TABLE_X[0] <= x <= TABLE_X[1] and TABLE_Y[0] <= y <= TABLE_Y[1]):
            raise PerturbationError(
                f"{where}: distractor {index}.position={list(distractor.position)} is off the "
                f"table (x in {list(TABLE_X)}, y in {list(TABLE_Y)})"
            )
    ids = [d.object_id for d in perturbation.distractors]
    if twice := sorted({i for i in ids if ids.count(i) > 1}):
        raise PerturbationError(f"{where}: distractor(s) {twice} listed twice: name each once")


def listed(value):
    """Tuples as lists, all the way down (JSON's shape)."""
    if isinstance(value, dict):
        return {k: listed(v) for k, v in value.items()}
    return [listed(v) for v in value] if isinstance(value, tuple | list) else value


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
