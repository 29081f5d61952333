"""AprilTag detection and per-tag pose in one camera image.

Corners come from pupil-apriltags (the AprilTag 3 library: quad fit on a
decimated image, edges refined on the full image). Two half-pixel conventions
meet here, and cancel:

* AprilTag reports pixel coordinates in which pixel (0, 0) covers [0, 1) x [0, 1),
  i.e. pixel centres at i + 0.5 (APRILTAG_PIXEL_OFFSET);
* Drake's RenderEngineVtk samples pixel i at i + 0.5 of its own `CameraInfo`'s
  coordinates (whose principal point is (w - 1) / 2, OpenCV's convention), so
  rendered content lies half a pixel up-left of where `CameraInfo` projects it
  (RENDER_PIXEL_OFFSET; cf. drake PR #10190).

tests/test_perception.py measures both, so a change in either library shows.
The corners given to the geometry are ``apriltag - APRILTAG_PIXEL_OFFSET -
RENDER_PIXEL_OFFSET``, in `CameraInfo` coordinates. The pose of each tag in the camera comes from
`cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)`, which returns both poses of a
planar square; the one whose tag normal agrees with the layout's expected normal
(the objects stand upright, so a side tag's z is horizontal and a top tag's z
points up) is kept, which removes the flip that distant flat tags suffer.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np
import pupil_apriltags
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from .cameras import CameraView, intrinsic_matrix
from .errors import DuplicateTagError, ImageError
from .tags import FAMILY, TAG_LAYOUT, TagSpec, check_layout, tag_corners

APRILTAG_PIXEL_OFFSET = 0.5      # AprilTag pixel centre minus OpenCV pixel centre
RENDER_PIXEL_OFFSET = -0.5       # rendered position minus CameraInfo projection (RenderEngineVtk)
CORNER_OFFSET = -(APRILTAG_PIXEL_OFFSET + RENDER_PIXEL_OFFSET)


@dataclass(frozen=True)
class TagDetection:
    """One decoded tag in one image.

    Attributes:
        tag_id: tag36h11 id.
        camera: name of the camera whose image it was found in.
        corners_px: (4, 2) black-square corners in the camera's CameraInfo
            coordinates (see the module docstring), in tag_corners() order.
        decision_margin, hamming: AprilTag decoding quality (hamming = corrected bits).
        X_CT: pose of the tag in the camera (None for an id not in the layout).
        X_WT: pose of the tag in the world, X_WC @ X_CT (None likewise).
        reprojection_px: RMS corner reprojection error of X_CT (pixels).
        alternative_X_CT: the other IPPE solution (None if only one).
    """

    tag_id: int
    camera: str
    corners_px: np.ndarray
    decision_margin: float
    hamming: int
    X_CT: RigidTransform | None = None
    X_WT: RigidTransform | None = None
    reprojection_px: float = float("nan")
    alternative_X_CT: RigidTransform | None = None


def as_gray(image, width: int | None = None, height: int | None = None, *, camera: str = "camera") -> np.ndarray:
    """A camera image (Drake ImageRgba8U or an (h, w, 4|3) / (h, w) uint8 array) as (h, w) uint8 grey.

    Raises:
        ImageError: the image is not uint8, has the wrong number of dimensions or
            channels, or is not `width` x `height` pixels.
    """
    data = image if isinstance(image, np.ndarray) else getattr(image, "data", image)
    if not isinstance(data, np.ndarray):
        raise ImageError(f"camera '{camera}': the image is a {type(image).__name__}, not an array or a Drake "
                         "image; pass the RGBA colour image (ImageRgba8U or an (h, w, 4) uint8 array)")
    if data.dtype != np.uint8:
        raise ImageError(f"camera '{camera}': image dtype is {data.dtype}; detection needs uint8 pixels "
                         "(the colour image of an RgbdSensor is RGBA uint8; convert floats with "
                         "(255 * img).astype(np.uint8) yourself if that is what they mean)")
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[..., 0]
    if not (data.ndim == 2 or (data.ndim == 3 and data.shape[2] in (3, 4))):
        raise ImageError(f"camera '{camera}': image has shape {data.shape}; expected (h, w, 4) RGBA, "
                         "(h, w, 3) RGB or (h, w) grey")
    h, w = data.shape[:2]
    if (width is not None and w != width) or (height is not None and h != height):
        raise ImageError(f"camera '{camera}': image is {w} x {h} pixels but the camera is {width} x {height}; "
                         "pass the image this camera rendered")
    if data.ndim == 2:
        return np.ascontiguousarray(data)
    code = cv2.COLOR_RGBA2GRAY if data.shape[2] == 4 else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(np.ascontiguousarray(data), code)


class _Detector(pupil_apriltags.Detector):
    """pupil-apriltags' Detector, freed in the right order.

    Its ``__del__`` frees the tag families before the detector, whose destroy still reads
    them (``apriltag_detector_clear_families`` -> ``quick_decode_uninit``): an intermittent
    segfault when a process exits (pupil-labs/apriltags#46; seen here as a demo-recording
    worker dying after its last demo). Detector first, then the families, as the AprilTag
    example and duckietown/lib-dt-apriltags#26 do."""

    def __del__(self):
        ptr = getattr(self, "tag_detector_ptr", None)
        if ptr is None:
            return
        self.tag_detector_ptr = None
        self.libc.apriltag_detector_destroy.restype = None
        self.libc.apriltag_detector_destroy(ptr)
        for family, tf in self.tag_families.items():
            destroy = getattr(self.libc, f"{family}_destroy")
            destroy.restype = None
            destroy(tf)


_DETECTORS: dict[tuple, pupil_apriltags.Detector] = {}


def make_detector(*, quad_decimate: float = 4.0, nthreads: int = 1, refine_edges: bool = True,
                  decode_sharpening: float = 0.25) -> pupil_apriltags.Detector:
    """A cached tag36h11 pupil-apriltags detector (building one allocates the decoding tables).

    ``quad_decimate=4`` finds the quads on a quarter of the resolution and ``refine_edges`` fits
    the edges on the full image, so the accuracy comes from the full image. On
    ``python -m benchmarks.perception --n 100`` (4 cameras, 1280 x 720):
    decimation 2 / 3 / 4 took 8.3 / 5.6 / 4.4 ms median per image, every frame was estimated
    with each, position error median 0.096 / 0.092 / 0.090 mm (max 0.33 / 0.32 / 0.85 mm),
    rotation max 0.15 / 0.16 / 0.28 deg. Decimation 4 finds fewer of the small, distant tags
    (each frame still has several in view), so pass 3 where the margin matters more than the
    time. A second thread made detection slower on a 2-core machine."""
    key = (float(quad_decimate), int(nthreads), bool(refine_edges), float(decode_sharpening))
    if key not in _DETECTORS:
        _DETECTORS[key] = _Detector(
            families=FAMILY, nthreads=key[1], quad_decimate=key[0], quad_sigma=0.0,
            refine_edges=int(key[2]), decode_sharpening=key[3])
    return _DETECTORS[key]


def detect_corners(gray: np.ndarray, detector: pupil_apriltags.Detector | None = None, *,
                   camera: str = "camera", max_hamming: int = 0) -> list[TagDetection]:
    """Decode tag36h11 tags in a grey image; corners in CameraInfo coordinates.

    Decodes that needed more than `max_hamming` corrected bits are rejected: on these
    clean renders a corrected bit means a false quad (e.g. a patch of another tag),
    not a worn print, and a false tag would bend the fused pose.

    Raises:
        DuplicateTagError: one id is decoded twice in the image.
    """
    detector = detector or make_detector()
    found: dict[int, TagDetection] = {}
    for r in detector.detect(gray):
        if r.hamming > max_hamming:
            continue
        if r.tag_id in found:
            raise DuplicateTagError(
                f"camera '{camera}': tag {r.tag_id} is detected twice (at pixels "
                f"{np.round(found[r.tag_id].corners_px.mean(0), 1).tolist()} and "
                f"{np.round(r.corners.mean(0) + CORNER_OFFSET, 1).tolist()}); "
                "every physical tag needs its own id")
        found[r.tag_id] = TagDetection(
            tag_id=int(r.tag_id), camera=camera,
            corners_px=np.asarray(r.corners, float) + CORNER_OFFSET,
            decision_margin=float(r.decision_margin), hamming=int(r.hamming))
    return [found[k] for k in sorted(found)]


def _rt(rvec, tvec) -> RigidTransform:
    R, _ = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))
    return RigidTransform(RotationMatrix(R), np.asarray(tvec, float).reshape(3))


def tag_pose(corners_px: np.ndarray, size: float, K: np.ndarray, *, R_WC: RotationMatrix | None = None,
             expected_normal_z_W: float | None = None) -> tuple[RigidTransform, RigidTransform | None, float]:
    """Pose X_CT of one square tag from its corners (IPPE-square), the flip chosen by the normal.

    Args:
        corners_px: (4, 2) corners in tag_corners() order.
        size: black-square edge (m).
        K: 3x3 camera matrix.
        R_WC, expected_normal_z_W: if given, of the two planar solutions the one whose
            tag z-axis has world z-component closest to `expected_normal_z_W` wins;
            otherwise the one with the lower reprojection error.

    Returns:
        (X_CT, the other solution or None, RMS reprojection error in pixels).
    """
    # SOLVEPNP_IPPE_SQUARE wants the corners as (-h, h), (h, h), (h, -h), (-h, -h): reversed order.
    ippe = [3, 2, 1, 0]
    obj = tag_corners(size)[ippe].astype(np.float64)
    img = np.ascontiguousarray(np.asarray(corners_px, dtype=np.float64)[ippe]).reshape(4, 1, 2)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    poses = [_rt(r, t) for r, t in zip(rvecs, tvecs)]
    errs = [float(e) for e in np.asarray(errs).reshape(-1)]
    order = list(range(len(poses)))
    if R_WC is not None and expected_normal_z_W is not None and len(poses) == 2:
        def miss(i):
            z_W = (R_WC @ poses[i].rotation()).matrix()[:, 2]
            return abs(z_W[2] - expected_normal_z_W)
        order.sort(key=miss)
    else:
        order.sort(key=lambda i: errs[i])
    best = order[0]
    other = poses[order[1]] if len(order) > 1 else None
    return poses[best], other, errs[best]


def detect_tags(image, camera_info: CameraInfo, X_WC: RigidTransform, *, camera: str = "camera",
                layout=TAG_LAYOUT, detector: pupil_apriltags.Detector | None = None,
                max_hamming: int = 0, timing: dict | None = None) -> list[TagDetection]:
    """Detect the layout's tags in one colour image and estimate each tag's pose.

    Args:
        image: the camera's colour image (Drake ImageRgba8U or (h, w, 4) uint8).
        camera_info: the camera's intrinsics; the image must match its size.
        X_WC: the camera's pose in the world.
        camera: the camera's name (for messages and the detections).
        layout: TagSpecs with the known sizes and expected normals. Tags whose id is
            not in the layout are returned without a pose (X_CT is None).
        detector: a pupil-apriltags detector (default: make_detector()).
        max_hamming: most corrected bits a decode may need (see detect_corners).
        timing: if a dict, "detect_ms" (decode + corners, wall clock), "detect_cpu_ms" (the
            same in CPU time of this process, which other processes' load does not inflate)
            and "pose_ms" are stored in it.

    Returns:
        TagDetections sorted by id.

    Raises:
        ImageError: the image's dtype, shape or size is wrong.
        DuplicateTagError: one id is decoded twice in this image.
    """
    by_id = check_layout(layout)
    gray = as_gray(image, camera_info.width(), camera_info.height(), camera=camera)
    detector = detector or make_detector()
    t0, c0 = time.perf_counter(), time.process_time()
    raw = detect_corners(gray, detector, camera=camera, max_hamming=max_hamming)
    t1, c1 = time.perf_counter(), time.process_time()
    K = intrinsic_matrix(camera_info)
    out = []
    for d in raw:
        spec: TagSpec | None = by_id.get(d.tag_id)
        if spec is None:
            out.append(d)
            continue
        normal_z = float(spec.X_OT.rotation().matrix()[2, 2])     # objects stand upright
        X_CT, other, err = tag_pose(d.corners_px, spec.size, K, R_WC=X_WC.rotation(),
                                    expected_normal_z_W=normal_z)
        out.append(TagDetection(d.tag_id, camera, d.corners_px, d.decision_margin, d.hamming,
                                X_CT=X_CT, X_WT=X_WC @ X_CT, reprojection_px=err, alternative_X_CT=other))
    if timing is not None:
        timing["detect_ms"] = 1e3 * (t1 - t0)
        timing["detect_cpu_ms"] = 1e3 * (c1 - c0)
        timing["pose_ms"] = 1e3 * (time.perf_counter() - t1)
    return out


def detect_in_views(images, views: dict[str, CameraView], *, layout=TAG_LAYOUT, detector=None,
                    timings: dict | None = None) -> list[TagDetection]:
    """detect_tags over several cameras: `images` maps camera name -> image."""
    missing = sorted(set(views) - set(images))
    extra = sorted(set(images) - set(views))
    if extra:
        raise ImageError(f"images given for unknown cameras {extra}; known cameras: {sorted(views)}")
    if missing:
        raise ImageError(f"no image for cameras {missing}; pass one image per camera (known: {sorted(views)})")
    detections = []
    for name, view in views.items():
        t = {} if timings is not None else None
        detections += detect_tags(images[name], view.info, view.X_WC, camera=name, layout=layout,
                                  detector=detector, timing=t)
        if timings is not None:
            timings[name] = t
    return detections
