"""Cameras of the re-shelving scene: Drake `CameraConfig`s, intrinsics and extrinsics.

Camera frame C (Drake's convention, also OpenCV's): origin at the optical
centre, z along the optical axis, x right and y down in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.schema import Transform
from pydrake.geometry import LightParameter, RenderEngineVtkParams, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraConfig, CameraInfo

from .errors import PerceptionError

WIDTH, HEIGHT = 1280, 720
FOV_Y_DEG = 45.0          # CameraInfo / FovDegrees take the vertical field of view
RENDERER = "perception_vtk"


def render_engine_params() -> RenderEngineVtkParams:
    """VTK renderer lit without shadows: a head light in every camera plus a soft key
    light from above. With `cast_shadows=False` no shadow ever falls on a tag."""
    return RenderEngineVtkParams(
        lights=[
            LightParameter(type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=1.0),
            LightParameter(type="directional", frame="world", direction=[0.2, 0.3, -1.0], intensity=0.3),
        ],
        cast_shadows=False,
    )


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> RigidTransform:
    """X_WC of a camera at `eye` whose optical axis (C's z) points at `target`, image up ~ `up`."""
    eye, target, up = (_point(v, name) for v, name in ((eye, "eye"), (target, "target"), (up, "up")))
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise PerceptionError("look_at: eye and target coincide; give a camera position away from its target")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)           # image right
    if np.linalg.norm(x) < 1e-9:
        raise PerceptionError("look_at: the optical axis is parallel to `up`; pass another up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)            # image down
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), eye)


def _point(value, name: str) -> np.ndarray:
    """`value` as a finite (3,) float array, else a PerceptionError naming it."""
    try:
        p = np.asarray(value)
        ok = p.shape == (3,) and p.dtype.kind in "iuf" and bool(np.all(np.isfinite(p.astype(float))))
    except (ValueError, TypeError, OverflowError):
        ok = False
    if not ok:
        raise PerceptionError(f"look_at: {name} = {value!r}; pass three finite coordinates (m, world frame)")
    return p.astype(float)


def camera_config(name: str, X_WC: RigidTransform, *, width: int = WIDTH, height: int = HEIGHT,
                  fov_y_deg: float = FOV_Y_DEG, renderer_name: str = RENDERER) -> CameraConfig:
    """A colour-only `CameraConfig` rendered by RenderEngineVtk, posed in the world. A bad name,
    size or field of view is a PerceptionError."""
    if not isinstance(name, str) or not name:
        raise PerceptionError(f"camera name {name!r}: name the camera with a non-empty text")
    for what, v in (("width", width), ("height", height)):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 16384:
            raise PerceptionError(f"camera '{name}': {what} = {v!r}; pass a whole number of pixels in [1, 16384]")
    if isinstance(fov_y_deg, (bool, np.bool_)) or not isinstance(fov_y_deg, (int, float, np.integer, np.floating)) \
            or not 0 < float(fov_y_deg) < 180:
        raise PerceptionError(f"camera '{name}': fov_y_deg = {fov_y_deg!r}; pass a vertical field of view in (0, 180) "
                              "degrees")
    if not isinstance(X_WC, RigidTransform):
        raise PerceptionError(f"camera '{name}': X_WC is a {type(X_WC).__name__}; pass a pydrake RigidTransform "
                              "(e.g. from look_at)")
    config = CameraConfig()
    config.name = name
    config.width, config.height = int(width), int(height)
    config.focal = CameraConfig.FovDegrees(y=float(fov_y_deg))
    config.X_PB = Transform(X_WC)
    config.renderer_name = renderer_name
    config.renderer_class = render_engine_params()
    config.rgb, config.depth, config.label = True, False, False
    config.background = Rgba(0.8, 0.9, 1.0, 1.0)
    return config


# Default views of the scene (world frame of robot/scenario.py: the Panda's base, the
# table top at z = 0). Two cameras look at the carton's region on the table (from the
# front and from the robot's right), two at the goal tag on the top shelf board (from
# the robot's side and from behind the shelf), so each object is triangulated from two
# directions; none looks through the Panda at its home pose (checked by
# benchmarks/perception.py and tests/test_perception_render.py).
# name: (eye, target, vertical field of view in degrees)
DEFAULT_VIEWS = {
    "camera_front": ((1.10, -0.05, 0.70), (0.50, -0.05, 0.08), 32.0),
    "camera_side": ((0.50, -0.80, 0.65), (0.50, -0.05, 0.08), 32.0),
    "camera_shelf": ((0.85, 0.05, 1.00), (0.30, 0.47, 0.20), 28.0),
    "camera_shelf_back": ((0.30, 1.25, 0.95), (0.30, 0.47, 0.20), 28.0),
}


def default_camera_configs() -> list[CameraConfig]:
    """The scene's cameras: 1280 x 720, VTK, no shadows; see DEFAULT_VIEWS."""
    return [camera_config(name, look_at(eye, target), fov_y_deg=fov)
            for name, (eye, target, fov) in DEFAULT_VIEWS.items()]


@dataclass(frozen=True)
class CameraView:
    """What detection needs to know about one camera: intrinsics and world pose.

    Attributes:
        name: the camera's name (as in its CameraConfig).
        info: Drake `CameraInfo` (pinhole, no distortion).
        X_WC: pose of the camera frame C in the world.
    """

    name: str
    info: CameraInfo
    X_WC: RigidTransform

    @property
    def K(self) -> np.ndarray:
        return intrinsic_matrix(self.info)


def intrinsic_matrix(info: CameraInfo) -> np.ndarray:
    """3x3 camera matrix K of a `CameraInfo`, in Drake's (= OpenCV's) pixel convention,
    where pixel (0, 0)'s centre is at (0, 0)."""
    return np.asarray(info.intrinsic_matrix(), dtype=float)


def camera_view(config: CameraConfig) -> CameraView:
    """Intrinsics and world pose of a camera from its `CameraConfig` (world-parented X_PB)."""
    if config.X_PB.base_frame not in (None, "", "world", "WorldBody"):
        raise PerceptionError(
            f"camera '{config.name}' is posed in frame '{config.X_PB.base_frame}'; camera_view needs a "
            "world-fixed camera (use the sensor's body_pose_in_world port for a moving one)")
    color, _ = config.MakeCameras()
    X_WB = config.X_PB.GetDeterministicValue()
    X_BC = config.X_BC.GetDeterministicValue()
    return CameraView(config.name, color.core().intrinsics(), X_WB @ X_BC)


def camera_views(configs) -> dict[str, CameraView]:
    views = {}
    for config in configs:
        if config.name in views:
            raise PerceptionError(f"two cameras are named '{config.name}'; give every camera its own name")
        views[config.name] = camera_view(config)
    return views


def capture_images(station, cameras=None, root_context=None) -> dict[str, np.ndarray]:
    """{camera: (h, w, 4) uint8 RGBA} rendered now by a robot.station.Station's cameras.

    Reads the station's exported ``<camera>.color_image`` ports in its current (or the
    given root) context; `cameras` defaults to all of the station's cameras.
    """
    names = list(station.camera_names if cameras is None else cameras)
    if not names:
        raise PerceptionError("the station has no cameras; build it with "
                              "camera_configs=perception.cameras.default_camera_configs()")
    context = station.context if root_context is None else root_context
    return {name: np.array(station.camera_image_port(name).Eval(context).data, copy=True) for name in names}
