"""Object poses and the task's reference frames from tag detections in several cameras.

For each object (the carton, the goal) every detected tag gives a pose
``X_WO = X_WC @ X_CT @ X_TO``. Per camera, the object's pose is then refined by
minimising the reprojection error of all its tags' corners in that image (tags
on two faces fix depth far better than one tag alone), and every tag must fit
it; then one pose is fitted to the corners in all cameras together, and every
camera must agree with it within a tolerance in pixels, or
`InconsistentPoseError` is raised. The output `skills.Frame`
objects are the task parameters of the skill (eq. 1-2 of the TPGP paper).

Frames are *upright* by default: the carton stands on the table and the goal
lies on a shelf board, so their rotation is a yaw about the world z-axis. The
measured 3-D rotation is projected to its yaw (dropping the measurement noise in
roll and pitch) after checking that the measured tilt is below
`tilt_tolerance_deg` (`NotUprightError` otherwise, e.g. a carton that fell
over). With ``upright=False`` the full measured rotation is returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from skills import Frame

from .cameras import CameraView, camera_views
from .detect import TagDetection, detect_in_views
from .errors import InconsistentPoseError, NotUprightError, PerceptionError, TagNotFoundError
from .tags import OBJECTS, TAG_LAYOUT, check_layout


# A camera that alone sees an upright object tilted more than this, while the cameras disagree, is
# left out: a correct camera's tilt stays within ~0.1 deg under image noise, a turned one shows its turn.
UPRIGHT_CAMERA_DEG = 0.4


@dataclass(frozen=True)
class ObjectPose:
    """Fused pose of one object.

    Attributes:
        object_name: "carton" or "goal".
        X_WO: full 3-D pose of the object's frame in the world.
        tag_ids: ids of the tags that were used.
        cameras: cameras that saw at least one of them.
        reprojection_px: RMS corner reprojection error of X_WO over all used corners.
        per_camera: the pose fitted to each camera's corners alone (the cameras used).
        rejected: {camera: why} for cameras that saw the object but were left out (a camera that
            disagreed with the others and alone saw an upright object tilted).

    ``spread_mm`` and ``spread_deg`` are the pose's uncertainty: the largest distance and angle
    between a camera's own pose and the fused one (0 when one camera saw the object).
    """

    object_name: str
    X_WO: RigidTransform
    tag_ids: tuple[int, ...]
    cameras: tuple[str, ...]
    reprojection_px: float
    per_camera: dict[str, RigidTransform] = field(default_factory=dict)
    rejected: dict[str, str] = field(default_factory=dict)

    @property
    def spread_mm(self) -> float:
        return max((1e3 * _difference(X, self.X_WO)[0] for X in self.per_camera.values()), default=0.0)

    @property
    def spread_deg(self) -> float:
        return max((_difference(X, self.X_WO)[1] for X in self.per_camera.values()), default=0.0)


def _camera_arrays(view: CameraView):
    X_CW = view.X_WC.inverse()
    return X_CW.rotation().matrix(), X_CW.translation(), view.K


def _project(X_WO_R, X_WO_p, points_O, view):
    """Pixels (n, 2) and depths (n,) of object points; `view` is a CameraView or _camera_arrays()."""
    R_CW, p_CW, K = _camera_arrays(view) if isinstance(view, CameraView) else view
    P_C = (points_O @ X_WO_R.T + X_WO_p) @ R_CW.T + p_CW
    z = P_C[:, 2]
    uv = np.column_stack([K[0, 0] * P_C[:, 0] / z + K[0, 2], K[1, 1] * P_C[:, 1] / z + K[1, 2]])
    return uv, z


def _fit(X_init: RigidTransform, groups) -> tuple[RigidTransform, np.ndarray]:
    """Refine X_WO by Gauss-Newton/LM on the reprojection error of the corners.

    groups: list of (view, corners_O (n, 3), corners_px (n, 2)).
    Returns the refined pose and the per-point pixel residual norms (in group order).
    """
    R0 = X_init.rotation().matrix()
    p0 = X_init.translation()
    groups = [(_camera_arrays(view), pts_O, px) for view, pts_O, px in groups]

    def unpack(x):
        return R0 @ Rotation.from_rotvec(x[:3]).as_matrix(), p0 + x[3:]

    def residuals(x):
        R, p = unpack(x)
        res = []
        for view, pts_O, px in groups:
            uv, z = _project(R, p, pts_O, view)
            r = uv - px
            r[z <= 1e-6] = 1e4          # behind the camera: far from any solution
            res.append(r.ravel())
        return np.concatenate(res)

    sol = least_squares(residuals, np.zeros(6), method="lm", x_scale=np.array([1e-2] * 3 + [1e-2] * 3))
    R, p = unpack(sol.x)
    U, _, Vt = np.linalg.svd(R)
    X = RigidTransform(RotationMatrix(U @ Vt), p)
    return X, np.linalg.norm(sol.fun.reshape(-1, 2), axis=1)


def _quad_area(c: np.ndarray) -> float:
    """Area (px^2) of a quadrilateral from its diagonals."""
    a, b = c[2] - c[0], c[3] - c[1]
    return 0.5 * abs(a[0] * b[1] - a[1] * b[0])


def _difference(A: RigidTransform, B: RigidTransform) -> tuple[float, float]:
    """(distance between the origins in m, angle of A^-1 B in degrees)."""
    d = float(np.linalg.norm(A.translation() - B.translation()))
    angle = float(np.degrees(A.rotation().InvertAndCompose(B.rotation()).ToAngleAxis().angle()))
    return d, angle


def _tilt_deg(X: RigidTransform) -> float:
    return float(np.degrees(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1.0, 1.0))))


def estimate_object_pose(detections, views: dict[str, CameraView], object_name: str, *, layout=TAG_LAYOUT,
                         max_reprojection_px: float = 3.0, max_camera_px: float = 2.0,
                         upright_camera_deg: float | None = None) -> ObjectPose:
    """Fuse the detections of one object's tags over all cameras into one pose.

    Args:
        detections: TagDetections from detect_tags (any cameras, any objects).
        views: the cameras the detections came from (all cameras tried).
        object_name: which object of the layout to localise.
        max_reprojection_px: largest allowed RMS corner error of any one tag under the
            pose fitted to its camera (a larger one means a misplaced or misidentified tag).
        max_camera_px: largest allowed RMS corner error of any one camera under the pose
            fitted to all cameras: the tolerance on cameras' disagreement. It is measured in
            pixels, where the measurements live, because a camera that sees one small tag
            from afar fixes the object's depth along its axis to a few cm only, while a wrong
            calibration (a few mm or a fraction of a degree) moves corners by many pixels.
        upright_camera_deg: for an object known to stand upright: when the cameras disagree, a
            camera whose own pose tilts the object by more than this (its orientation is off) is
            left out, provided the others see it upright within this and agree among themselves.
            None: cameras that disagree always raise.

    Raises:
        TagNotFoundError: none of the object's tags was seen; names the ids and cameras.
        InconsistentPoseError: cameras or tags disagree beyond the tolerances.
    """
    by_id = check_layout(layout)
    ids = sorted(i for i, s in by_id.items() if s.object_name == object_name)
    if not ids:
        raise PerceptionError(f"the tag layout has no tags on '{object_name}'; objects in it: "
                              f"{sorted({s.object_name for s in by_id.values()})}")
    mine = [d for d in detections if d.tag_id in ids and d.X_CT is not None]
    if not mine:
        raise TagNotFoundError(
            f"{object_name}: none of its tags {ids} was detected by the cameras {sorted(views)}; "
            "check that the object is in view and not occluded (e.g. by the arm), then capture again",
            tag_ids=ids, cameras=sorted(views), object_name=object_name)
    unknown = sorted({d.camera for d in mine} - set(views))
    if unknown:
        raise PerceptionError(f"detections from cameras {unknown} that are not among the views {sorted(views)}")

    def group(d: TagDetection):
        return (views[d.camera], by_id[d.tag_id].corners_O(), d.corners_px)

    per_camera: dict[str, RigidTransform] = {}
    for cam in sorted({d.camera for d in mine}):
        cam_dets = [d for d in mine if d.camera == cam]
        # Start from the tag that looks largest (most accurate alone), then fit all of them.
        area = [_quad_area(d.corners_px) for d in cam_dets]
        seed = cam_dets[int(np.argmax(area))]
        X_init = seed.X_WT @ by_id[seed.tag_id].X_OT.inverse()
        X_cam, res = _fit(X_init, [group(d) for d in cam_dets])
        for k, d in enumerate(cam_dets):
            rms = float(np.sqrt(np.mean(res[4 * k:4 * k + 4] ** 2)))
            if rms > max_reprojection_px:
                raise InconsistentPoseError(
                    f"{object_name}: in camera '{cam}' tag {d.tag_id} is {rms:.1f} px (RMS) off the pose fitted "
                    f"to tags {[x.tag_id for x in cam_dets]} (limit {max_reprojection_px} px); the tag is not "
                    "where the layout puts it, or it is misidentified: check models/tags against perception/tags.py")
        per_camera[cam] = X_cam
    rejected: dict[str, str] = {}
    X_WO, res, camera_rms, cams = _fuse(mine, per_camera, group)
    worst = max(cams, key=camera_rms.get)
    if camera_rms[worst] > max_camera_px and upright_camera_deg is not None and len(cams) > 1:
        tilts = {c: _tilt_deg(per_camera[c]) for c in cams}
        keep = [c for c in cams if tilts[c] <= upright_camera_deg]
        if 0 < len(keep) < len(cams):
            rejected = {c: (f"disagreed with {keep} by {camera_rms[c]:.1f} px and alone sees the {object_name} "
                            f"tilted {tilts[c]:.2f} deg (upright within {upright_camera_deg} deg): its calibration "
                            "is off") for c in cams if c not in keep}
            mine = [d for d in mine if d.camera in keep]
            per_camera = {c: per_camera[c] for c in keep}
            X_WO, res, camera_rms, cams = _fuse(mine, per_camera, group)
            worst = max(cams, key=camera_rms.get)
    if camera_rms[worst] > max_camera_px:
        d, ang = _difference(per_camera[worst], X_WO)
        raise InconsistentPoseError(
            f"{object_name}: cameras disagree: the pose fitted to cameras {cams} together is "
            f"{camera_rms[worst]:.1f} px (RMS) off camera '{worst}'s corners (tolerance {max_camera_px} px); "
            f"'{worst}' alone puts the {object_name} {1e3 * d:.1f} mm and {ang:.2f} deg away. A camera's "
            "calibration (X_WC or intrinsics) does not match its image, or the object moved between images")
    return ObjectPose(object_name, X_WO, tuple(sorted({d.tag_id for d in mine})), tuple(cams),
                      float(np.sqrt(np.mean(res ** 2))), per_camera, rejected)


def _fuse(detections, per_camera, group):
    """One pose fitted to every camera's corners, started from the camera that sees the most:
    (pose, residuals, {camera: RMS px}, cameras)."""
    cams = sorted(per_camera)
    area = {c: sum(_quad_area(d.corners_px) for d in detections if d.camera == c) for c in cams}
    X_WO, res = _fit(per_camera[max(cams, key=area.get)], [group(d) for d in detections])
    point_camera = np.repeat([d.camera for d in detections], 4)
    camera_rms = {c: float(np.sqrt(np.mean(res[point_camera == c] ** 2))) for c in cams}
    return X_WO, res, camera_rms, cams


def upright_frame(X_WO: RigidTransform, *, tilt_tolerance_deg: float = 5.0, name: str = "object") -> Frame:
    """3-D Frame at X_WO's origin rotated by X_WO's yaw only (z stays the world's z).

    Raises:
        NotUprightError: X_WO's z-axis is tilted from the world's by more than the tolerance.
    """
    R = X_WO.rotation().matrix()
    tilt = float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))
    if tilt > tilt_tolerance_deg:
        raise NotUprightError(
            f"{name} is tilted {tilt:.1f} deg from upright (tolerance {tilt_tolerance_deg} deg); it must stand "
            "upright for the skill: set it upright, or pass upright=False to get the full 3-D rotation")
    yaw = float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))     # yaw of the closest z-rotation
    return Frame.from_yaw(X_WO.translation(), yaw)


def estimate_object_poses(images, cameras, *, objects=OBJECTS, layout=TAG_LAYOUT, detector=None,
                          timings: dict | None = None, **tolerances) -> tuple[dict[str, ObjectPose], list[TagDetection]]:
    """Detect tags in every camera's image and fuse them per object (see estimate_frames)."""
    views = cameras if isinstance(cameras, dict) else camera_views(cameras)
    detections = detect_in_views(images, views, layout=layout, detector=detector, timings=timings)
    poses = {name: estimate_object_pose(detections, views, name, layout=layout, **tolerances) for name in objects}
    return poses, detections


def estimate_frames(images, cameras, *, objects=OBJECTS, layout=TAG_LAYOUT, upright: bool = True,
                    tilt_tolerance_deg: float = 5.0, detector=None, timings: dict | None = None,
                    **tolerances) -> tuple[list[Frame], list[TagDetection]]:
    """The task's reference frames from camera images: [carton, goal] by default.

    Args:
        images: {camera name: colour image (ImageRgba8U or (h, w, 4) uint8)}, one per camera.
        cameras: {name: CameraView} or a list of CameraConfig (world-fixed cameras).
        objects: which objects' frames to return, in this order.
        layout: the tag layout (default: perception.tags.TAG_LAYOUT).
        upright: project each rotation to its yaw (see the module docstring).
        tilt_tolerance_deg: largest measured tilt accepted when upright.
        detector: a pupil-apriltags detector (default: detect.make_detector()).
        timings: if a dict, per-camera detection timings are stored in it.
        **tolerances: max_reprojection_px, max_camera_px, upright_camera_deg of estimate_object_pose
            (upright: a camera that disagrees and alone sees an object tilted more than
            `UPRIGHT_CAMERA_DEG` is left out).

    Returns:
        (frames, detections): one 3-D skills.Frame per object, origin at the object's
        frame (carton: its geometric centre; goal: the goal point on the board), and
        all raw tag detections.

    Raises:
        ImageError, TagNotFoundError, DuplicateTagError, InconsistentPoseError, NotUprightError.
    """
    if upright:
        tolerances.setdefault("upright_camera_deg", UPRIGHT_CAMERA_DEG)
    poses, detections = estimate_object_poses(images, cameras, objects=objects, layout=layout,
                                              detector=detector, timings=timings, **tolerances)
    frames = []
    for name in objects:
        X = poses[name].X_WO
        if upright:
            frames.append(upright_frame(X, tilt_tolerance_deg=tilt_tolerance_deg, name=name))
        else:
            frames.append(Frame(X.translation(), X.rotation().matrix()))
    return frames, detections


def estimate_task_frames(images, cameras, **kwargs) -> tuple[list[Frame], list[TagDetection]]:
    """[base, carton, goal] as robot.scenario.task_frames gives them from the plant.

    The world frame is the Panda's base frame, so frame 0 is the identity; the carton and
    the goal come from estimate_frames (upright, yaw only). Keyword arguments go to
    estimate_frames (not `objects`).
    """
    if "objects" in kwargs:
        raise PerceptionError("estimate_task_frames always estimates ('carton', 'goal'); use estimate_frames "
                              "to choose the objects")
    frames, detections = estimate_frames(images, cameras, objects=("carton", "goal"), **kwargs)
    return [Frame.identity(3), *frames], detections
