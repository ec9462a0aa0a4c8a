"""Drawing an episode's perturbation (``perturbations``): the ranges of every kind and one draw
from a seeded generator; the distractors stand on the table around the target, from their
meshes' footprints. No SAPIEN here: the same draws stage the servo scene and the segmenter's
cluttered renders.

Frames: positions are metres in the world (= robot base) frame, table top at z = 0.
"""

import math
from dataclasses import dataclass, fields

import numpy as np

from ..perturbations import (
    OCCLUDER_KINDS,
    PERTURBATION_KINDS,
    ROBOT_CLEARANCE_X,
    SCENE_LIGHT_DIRECTION,
    TABLE_X,
    TABLE_Y,
    Distractor,
    IntrinsicsError,
    LightChange,
    Occluder,
    Perturbation,
    PerturbationError,
    SensorNoise,
)
from .assets import ObjectAsset


@dataclass(frozen=True)
class DrawRanges:
    """The ranges every kind is drawn from (vsbench-style suites: light 0.3-2x at 2700-6500 K,
    2-5 distractors, an occluder of 10-18 % of the image width)."""

    intensity: tuple[float, float] = (0.3, 2.0)
    kelvin: tuple[float, float] = (2700.0, 6500.0)
    light_elevation_deg: tuple[float, float] = (20.0, 80.0)
    distractors: tuple[int, int] = (2, 5)
    distractor_gap_m: tuple[float, float] = (-0.01, 0.10)  # between footprints; <= 0 touches
    occluder_width: tuple[float, float] = (0.10, 0.18)
    occluder_depth_m: tuple[float, float] = (0.12, 0.25)
    occluder_first_step: tuple[int, int] = (1, 6)
    occluder_steps: tuple[int, int] = (3, 8)
    rgb_sigma: tuple[float, float] = (2.0, 6.0)
    depth_k: tuple[float, float] = (0.002, 0.006)
    edge_hole_px: tuple[int, int] = (1, 3)
    dropout: tuple[float, float] = (0.002, 0.01)
    focal_error: tuple[float, float] = (0.02, 0.05)
    center_shift: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple) and not value[0] <= value[1]:
                raise ValueError(f"{f.name}={value} must be (low, high) with low <= high")
        low, high = self.distractors
        if low < 0:
            raise ValueError(f"distractors={self.distractors} must be counts >= 0")


DEFAULT_RANGES = DrawRanges()


def footprint(asset: ObjectAsset) -> tuple[np.ndarray, float]:
    """The object's centre on the table ``(2,)`` in its frame, and the radius of the circle
    about it that holds its vertices seen from above."""
    points = asset.points[:, :2]
    centre = asset.center[:2].astype(np.float64)
    return centre, float(np.linalg.norm(points - centre, axis=1).max())


def draw_light(rng: np.random.Generator, ranges: DrawRanges = DEFAULT_RANGES) -> LightChange:
    """Another light than the scene's: intensity, colour temperature, and a direction at least
    20 deg from the scene light's."""
    default = -np.asarray(SCENE_LIGHT_DIRECTION) / np.linalg.norm(SCENE_LIGHT_DIRECTION)
    while True:
        azimuth = rng.uniform(0, 2 * math.pi)
        elevation = math.radians(rng.uniform(*ranges.light_elevation_deg))
        towards = np.array(
            [
                math.cos(elevation) * math.cos(azimuth),
                math.cos(elevation) * math.sin(azimuth),
                math.sin(elevation),
            ]
        )
        if math.degrees(math.acos(float(np.clip(towards @ default, -1, 1)))) >= 20:
            break
    return LightChange(
        intensity=float(math.exp(rng.uniform(*np.log(ranges.intensity)))),
        kelvin=float(rng.uniform(*ranges.kelvin)),
        direction=tuple(float(v) for v in -towards),
    )


def draw_distractors(
    target: ObjectAsset,
    target_position: tuple[float, float],
    pool: list[ObjectAsset],
    rng: np.random.Generator,
    count: int,
    ranges: DrawRanges = DEFAULT_RANGES,
    tries: int = 200,
) -> tuple[Distractor, ...]:
    """``count`` of the ``pool`` objects (not the target) standing around the target, each
    ``distractor_gap_m`` from its footprint (wider where the table is crowded), none
    overlapping another, all on the table."""
    others = [a for a in pool if a.object_id != target.object_id]
    if count > len(others):
        raise PerturbationError(
            f"{count} distractors asked for {target.object_id}, but the pool has {len(others)} "
            "other objects"
        )
    centre, radius = footprint(target)
    target_centre = np.asarray(target_position, np.float64) + centre
    placed: list[tuple[np.ndarray, float]] = [(target_centre, radius)]
    chosen = rng.choice(len(others), size=count, replace=False)
    distractors = []
    for index in chosen:
        asset = others[int(index)]
        own_centre, own_radius = footprint(asset)
        for attempt in range(tries):
            azimuth, yaw = rng.uniform(0, 2 * math.pi, size=2)
            low, high = ranges.distractor_gap_m
            # a crowded table spreads out: the widest gap grows by 1 cm every 10 tries
            reach = radius + own_radius + rng.uniform(low, high + 0.001 * attempt)
            point = target_centre + reach * np.array([math.cos(azimuth), math.sin(azimuth)])
            free = all(np.linalg.norm(point - c) >= r + own_radius - 0.01 for c, r in placed[1:])
            on_table = (
                max(TABLE_X[0], ROBOT_CLEARANCE_X) + own_radius
                <= point[0]
                <= TABLE_X[1] - own_radius
                and TABLE_Y[0] + own_radius <= point[1] <= TABLE_Y[1] - own_radius
            )
            if free and on_table:
                break
        else:
            raise PerturbationError(
                f"no free place on the table for {asset.object_id} beside {target.object_id} "
                f"in {tries} tries: ask for fewer distractors"
            )
        c, s = math.cos(yaw), math.sin(yaw)
        origin = point - np.array([[c, -s], [s, c]]) @ own_centre
        placed.append((point, own_radius))
        distractors.append(
            Distractor(asset.object_id, (float(origin[0]), float(origin[1])), float(yaw))
        )
    return tuple(distractors)


def draw_occluder(rng: np.random.Generator, ranges: DrawRanges = DEFAULT_RANGES) -> Occluder:
    """A shape that crosses the image near its centre, along a random line."""
    centre = 0.5 + rng.uniform(-0.1, 0.1, size=2)
    heading = rng.uniform(0, 2 * math.pi)
    along = 0.55 * np.array([math.cos(heading), math.sin(heading)])
    return Occluder(
        shape=str(rng.choice(OCCLUDER_KINDS)),
        width_fraction=float(rng.uniform(*ranges.occluder_width)),
        depth_m=float(rng.uniform(*ranges.occluder_depth_m)),
        first_step=int(
            rng.integers(ranges.occluder_first_step[0], ranges.occluder_first_step[1] + 1)
        ),
        steps=int(rng.integers(ranges.occluder_steps[0], ranges.occluder_steps[1] + 1)),
        start=tuple(float(v) for v in centre - along),
        end=tuple(float(v) for v in centre + along),
        angle=float(rng.uniform(0, math.pi)),
        color=tuple(float(v) for v in rng.uniform(0.05, 0.95, size=3)),
    )


def draw_noise(rng: np.random.Generator, ranges: DrawRanges = DEFAULT_RANGES) -> SensorNoise:
    return SensorNoise(
        rgb_sigma=float(rng.uniform(*ranges.rgb_sigma)),
        depth_k=float(rng.uniform(*ranges.depth_k)),
        edge_hole_px=int(rng.integers(ranges.edge_hole_px[0], ranges.edge_hole_px[1] + 1)),
        dropout=float(rng.uniform(*ranges.dropout)),
    )


def draw_intrinsics(
    rng: np.random.Generator, ranges: DrawRanges = DEFAULT_RANGES
) -> IntrinsicsError:
    scale = 1 + rng.choice([-1.0, 1.0], size=2) * rng.uniform(*ranges.focal_error, size=2)
    shift = rng.uniform(-ranges.center_shift, ranges.center_shift, size=2)
    return IntrinsicsError(
        focal_scale=tuple(float(v) for v in scale), center_shift=tuple(float(v) for v in shift)
    )


def draw_perturbation(
    kinds: tuple[str, ...],
    rng: np.random.Generator,
    target: ObjectAsset,
    target_position: tuple[float, float],
    pool: list[ObjectAsset],
    ranges: DrawRanges = DEFAULT_RANGES,
) -> Perturbation:
    """One episode's ``kinds``, each drawn from ``ranges``; distractors come from ``pool`` and
    stand around ``target`` (its frame at ``target_position``)."""
    if unknown := sorted(set(kinds) - set(PERTURBATION_KINDS)):
        raise PerturbationError(f"unknown perturbation kind(s) {unknown}: use {PERTURBATION_KINDS}")
    seed = int(rng.integers(2**31))
    count = int(rng.integers(ranges.distractors[0], ranges.distractors[1] + 1))
    return Perturbation(
        seed=seed,
        light=draw_light(rng, ranges) if "light" in kinds else None,
        distractors=draw_distractors(target, target_position, pool, rng, count, ranges)
        if "distractors" in kinds
        else (),
        occluder=draw_occluder(rng, ranges) if "occluder" in kinds else None,
        noise=draw_noise(rng, ranges) if "noise" in kinds else None,
        intrinsics=draw_intrinsics(rng, ranges) if "intrinsics" in kinds else None,
    )
