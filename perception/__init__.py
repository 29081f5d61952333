"""tpgp.perception: frame poses from rendered camera images (AprilTags).

    from perception import default_camera_configs, camera_views, estimate_frames
    views = camera_views(default_camera_configs())          # the cameras' intrinsics and X_WC
    (carton, goal), detections = estimate_frames(images, views)   # images: {camera name: RGBA}

Tags (tag36h11) are welded to the carton and the goal marker by
models/tags/tags.dmd.yaml (generated from perception/tags.py).
"""

from .cameras import (CameraView, camera_config, camera_view, camera_views, capture_images, default_camera_configs,
                      look_at)
from .detect import TagDetection, detect_tags, make_detector
from .errors import (DuplicateTagError, ImageError, InconsistentPoseError, NotUprightError, PerceptionError,
                     TagLayoutError, TagNotFoundError)
from .frames import (ObjectPose, estimate_frames, estimate_object_pose, estimate_object_poses, estimate_task_frames,
                     upright_frame)
from .tags import CARTON_TAGS, GOAL_TAGS, TAG_LAYOUT, TagSpec, tag_image

__all__ = [
    "CameraView", "camera_config", "camera_view", "camera_views", "capture_images", "default_camera_configs", "look_at",
    "TagDetection", "detect_tags", "make_detector",
    "PerceptionError", "ImageError", "TagNotFoundError", "DuplicateTagError", "InconsistentPoseError",
    "NotUprightError", "TagLayoutError",
    "ObjectPose", "estimate_frames", "estimate_task_frames", "estimate_object_pose", "estimate_object_poses", "upright_frame",
    "CARTON_TAGS", "GOAL_TAGS", "TAG_LAYOUT", "TagSpec", "tag_image",
]
