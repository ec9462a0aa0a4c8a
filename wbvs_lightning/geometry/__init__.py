"""Pure, batched torch geometry. Frames and conventions: ``shared/DESIGN.md``; each module's
docstring restates the ones it uses. Imports nothing else of the package."""

from .camera import (
    camera_points_to_pixels,
    intrinsics_from_fov,
    look_at_to_pose,
    pixels_to_rays,
    rotation_about_z,
)
from .centering import (
    Centering,
    centering_to_homography,
    centred_camera_pose,
    homography_apply,
    masks_to_centering,
    rays_to_centering_rotation,
    warp_images,
)
from .poses import (
    pose7_to_transform,
    poses_to_relative,
    rotation_translation_to_transform,
    transform_compose,
    transform_invert,
    transform_points,
    transform_to_pose7,
)
from .rotations import (
    axis_angle_to_matrix,
    geodesic_angle,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    quaternion_angle,
    quaternion_canonical,
    quaternion_to_matrix,
    random_rotation,
    rotation_angle,
)
from .sampling import sample_camera_poses, sample_hemisphere, sample_poses_near, sample_roll

__all__ = [
    "Centering",
    "axis_angle_to_matrix",
    "camera_points_to_pixels",
    "centering_to_homography",
    "centred_camera_pose",
    "geodesic_angle",
    "homography_apply",
    "intrinsics_from_fov",
    "look_at_to_pose",
    "masks_to_centering",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "pixels_to_rays",
    "pose7_to_transform",
    "poses_to_relative",
    "quaternion_angle",
    "quaternion_canonical",
    "quaternion_to_matrix",
    "random_rotation",
    "rays_to_centering_rotation",
    "rotation_about_z",
    "rotation_angle",
    "rotation_translation_to_transform",
    "sample_camera_poses",
    "sample_hemisphere",
    "sample_poses_near",
    "sample_roll",
    "transform_compose",
    "transform_invert",
    "transform_points",
    "transform_to_pose7",
    "warp_images",
]
