"""SAPIEN helpers shared by every scene (the training renders, the servo scene, the cluttered
segmentation renders): the render environment, camera poses between SAPIEN's and the OpenCV
frame (here and nowhere else), parking entities, pictures, the table, the scene light and an
episode's occluder. With the renderers, the only modules that import SAPIEN.

SAPIEN's camera axes: x forward, y left, z up; the package's are OpenCV's (x right, y down, z
forward). World frame: the robot base, z up, the table top at z = 0.
"""

import os

import numpy as np

from ..perturbations import (
    SCENE_AMBIENT,
    SCENE_DIRECTIONAL,
    TABLE_X,
    TABLE_Y,
    LightChange,
    Occluder,
)

# Columns: SAPIEN's camera axes (x forward, y left, z up) written in the OpenCV camera frame.
ROTATION_CV_SAPIEN = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
PARKED = [100.0, 100.0, -100.0]  # where unused objects and occluders wait, out of every view
TABLE_COLOR = (0.55, 0.45, 0.35)  # the servo scene's table
TABLE_THICKNESS_M = 0.05


def light_frame(direction: np.ndarray) -> np.ndarray:
    """``(4, 4)`` pose of a directional light entity shining along ``direction`` (SAPIEN's
    directional light shines along its entity's +x)."""
    forward = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left = left / max(np.linalg.norm(left), 1e-9)
    up = np.cross(forward, left)
    matrix = np.eye(4)
    matrix[:3, :3] = np.stack([forward, left, up], -1)
    return matrix


def opencv_to_sapien_pose(T_world_cam: np.ndarray):
    """SAPIEN ``Pose`` of a camera entity whose OpenCV pose is the ``(4, 4)`` ``T_world_cam``."""
    import sapien

    matrix = np.eye(4)
    matrix[:3, :3] = np.asarray(T_world_cam, dtype=np.float64)[:3, :3] @ ROTATION_CV_SAPIEN
    matrix[:3, 3] = np.asarray(T_world_cam, dtype=np.float64)[:3, 3]
    return sapien.Pose(matrix)


def sapien_to_opencv_pose(pose) -> np.ndarray:
    """OpenCV ``T_world_cam`` ``(4, 4)`` float64 of a camera entity's SAPIEN ``Pose``."""
    matrix = pose.to_transformation_matrix().astype(np.float64)
    matrix[:3, :3] = matrix[:3, :3] @ ROTATION_CV_SAPIEN.T
    return matrix


def place(entity, pose=None) -> None:
    """Put a kinematic ``entity`` at the SAPIEN ``pose`` and draw it, or park it (``None``): out
    of every view and left out of the renders, whose cost otherwise grows with every mesh in
    the scene, seen or not (the images are the same)."""
    import sapien

    body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
    if pose is None:
        entity.set_pose(sapien.Pose(PARKED))
        if body.is_enabled:
            body.disable()
        return
    if not body.is_enabled:
        body.enable()
    entity.set_pose(pose)


def take_picture(camera, object_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render ``camera``: uint8 RGB, the mask of entity ``object_id``, depth along the optical
    axis (0 on the background) and the background mask (nothing drawn there)."""
    camera.take_picture()
    rgb = np.clip(camera.get_picture("Color")[..., :3] * 255 + 0.5, 0, 255).astype(np.uint8)
    segmentation = camera.get_picture("Segmentation")[..., 1]
    background = segmentation == 0
    depth = np.where(background, 0.0, -camera.get_picture("Position")[..., 2]).astype(np.float32)
    return rgb, segmentation == object_id, depth, background


_RENDER_SYSTEM_KEEPALIVE = []


def ensure_render_environment() -> None:
    """Prepare SAPIEN's Vulkan rendering in this process.

    Vulkan needs an ``XDG_RUNTIME_DIR``: a private one is made when it is unset. SAPIEN frees
    its device, and with it several seconds of compiled pipelines (lavapipe), when its last
    scene dies; one render system kept for the process makes later scenes start at once.
    """
    if not os.environ.get("XDG_RUNTIME_DIR"):
        path = f"/tmp/xdg-runtime-{os.getuid()}"
        os.makedirs(path, mode=0o700, exist_ok=True)
        os.environ["XDG_RUNTIME_DIR"] = path
    if not _RENDER_SYSTEM_KEEPALIVE:
        import sapien

        try:
            _RENDER_SYSTEM_KEEPALIVE.append(sapien.render.RenderSystem())
        except RuntimeError as error:
            raise RuntimeError(
                f"SAPIEN found no Vulkan device ({error}). Install Mesa's lavapipe >= 23 "
                "(run scripts/setup.sh) or a GPU Vulkan driver."
            ) from error


def table_box() -> tuple[list[float], list[float]]:
    """The table's box: its centre and half sizes (m, world frame; its top at z = 0)."""
    centre = [(TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_Y[0] + TABLE_Y[1]) / 2, -TABLE_THICKNESS_M / 2]
    half = [(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, TABLE_THICKNESS_M / 2]
    return centre, half


def add_table(scene, color: tuple[float, float, float] = TABLE_COLOR):
    """The table (``TABLE_X`` x ``TABLE_Y``, its top at z = 0) as a kinematic entity, and its
    render material (to recolour it)."""
    import sapien

    material = sapien.render.RenderMaterial(base_color=[*color, 1.0])
    centre, half = table_box()
    builder = scene.create_actor_builder()
    builder.add_box_visual(sapien.Pose(centre), half_size=half, material=material)
    return builder.build_kinematic(name="table"), material


def set_light(scene, light, change: LightChange | None, default_pose) -> None:
    """Light a scene with its one directional ``light``: the scene's own (``SCENE_AMBIENT``,
    ``SCENE_DIRECTIONAL``, the entity at ``default_pose``) where ``change`` is ``None``, else
    the changed light's ambient, colour and direction."""
    import sapien

    if change is None:
        scene.set_ambient_light([SCENE_AMBIENT] * 3)
        light.set_color([SCENE_DIRECTIONAL] * 3)
        light.entity.set_pose(default_pose)
        return
    ambient, directional = change.colors()
    scene.set_ambient_light(ambient.tolist())
    light.set_color(directional.tolist())
    light.entity.set_pose(sapien.Pose(light_frame(np.asarray(change.direction))))


def build_occluder(scene, occluder: Occluder, fov_deg: float):
    """A kinematic entity of the occluder's shape and size (its thickness along the image's
    axes; a capsule and a box are three and two times as long, along their x axis)."""
    import sapien

    size = occluder.size_m(fov_deg)
    material = sapien.render.RenderMaterial(base_color=[*occluder.color, 1.0])
    builder = scene.create_actor_builder()
    if occluder.shape == "capsule":
        builder.add_capsule_visual(radius=size / 2, half_length=size, material=material)
    elif occluder.shape == "box":
        builder.add_box_visual(half_size=[size, size / 2, size / 4], material=material)
    else:
        builder.add_sphere_visual(radius=size / 2, material=material)
    entity = builder.build_kinematic(name="occluder")
    place(entity)
    return entity
