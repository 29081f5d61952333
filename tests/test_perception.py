"""Perception without rendering: tag images and conventions, detection, pose, fusion, errors."""

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from conftest import assert_generated_files_current
from perception import tags
from perception.cameras import CameraView, look_at
from perception.detect import (APRILTAG_PIXEL_OFFSET, CORNER_OFFSET, TagDetection, as_gray, detect_corners,
                               detect_tags, make_detector, tag_pose)
from perception.errors import (DuplicateTagError, ImageError, InconsistentPoseError, NotUprightError,
                               TagLayoutError, TagNotFoundError)
from perception.frames import estimate_object_pose, upright_frame
from perception.tags import TAG_LAYOUT, TagSpec, opencv_tag_image, tag_corners, tag_image

# The first codewords of tag36h11 and its bit layout (bit i of the 36, MSB first, sits at
# data cell (x, y), counted from the black border's top-left), both as in AprilRobotics'
# tag36h11.c. An independent definition of the official images.
TAG36H11_CODES = [0x0000000D7E00984B, 0x0000000DDA664CA7, 0x0000000DC4A1C821, 0x0000000E17B470E9]
TAG36H11_BITS = [(1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (2, 2), (3, 2), (4, 2), (3, 3),
                 (6, 1), (6, 2), (6, 3), (6, 4), (6, 5), (5, 2), (5, 3), (5, 4), (4, 3),
                 (6, 6), (5, 6), (4, 6), (3, 6), (2, 6), (5, 5), (4, 5), (3, 5), (4, 4),
                 (1, 6), (1, 5), (1, 4), (1, 3), (1, 2), (2, 5), (2, 4), (2, 3), (3, 4)]

W, H = 1280, 720
INFO = CameraInfo(W, H, np.radians(40.0))
K = np.asarray(INFO.intrinsic_matrix())


def official_from_code(code: int) -> np.ndarray:
    img = np.full((10, 10), 255, np.uint8)
    img[1:9, 1:9] = 0
    for i, (x, y) in enumerate(TAG36H11_BITS):
        if (code >> (35 - i)) & 1:
            img[y + 1, x + 1] = 255
    return img


def warp_tag(tag_id, dst_corners, *, image=None, cell_px=16):
    """Paste the official tag so its black square's corners (tag_corners order, OpenCV
    pixel-centre coordinates) land on `dst_corners`."""
    src = tag_image(tag_id, cell_px)
    a, b = cell_px - 0.5, 9 * cell_px - 0.5       # black square edges in the source image
    src_c = np.array([[a, b], [b, b], [b, a], [a, a]], np.float32)     # bl, br, tr, tl
    Hm = cv2.getPerspectiveTransform(src_c, np.asarray(dst_corners, np.float32))
    base = np.full((H, W), 128, np.uint8) if image is None else image
    mask = cv2.warpPerspective(np.full_like(src, 255), Hm, (W, H), flags=cv2.INTER_NEAREST) > 0
    warped = cv2.warpPerspective(src, Hm, (W, H), flags=cv2.INTER_LINEAR)
    out = base.copy()
    out[mask] = warped[mask]
    return out


def square(centre, half, angle=0.0):
    c, s = np.cos(angle), np.sin(angle)
    pts = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])     # bl, br, tr, tl (y down)
    return pts @ np.array([[c, s], [-s, c]]) + centre


# -- tag images and conventions -------------------------------------------------------
@pytest.mark.parametrize("tag_id", range(4))
def test_opencv_tag36h11_is_the_official_tag_rotated_180(tag_id):
    official = official_from_code(TAG36H11_CODES[tag_id])
    assert np.array_equal(tag_image(tag_id), official)
    assert np.array_equal(np.rot90(opencv_tag_image(tag_id), 2), official)
    assert not np.array_equal(opencv_tag_image(tag_id), official)


def test_detected_corners_start_bottom_left_and_opencv_image_reads_rotated():
    det = make_detector()
    corners = square((400.0, 300.0), 100.0, 0.2)
    (d,) = detect_corners(warp_tag(3, corners), det)
    assert d.tag_id == 3
    # AprilTag's pixel centres sit at i + 0.5; the corners are in tag_corners() order.
    assert np.abs(d.corners_px - CORNER_OFFSET - APRILTAG_PIXEL_OFFSET - corners).max() < 0.15
    # The same cells drawn as OpenCV draws them decode to the same id, corners turned by 180 deg.
    src = np.kron(opencv_tag_image(3), np.ones((16, 16), np.uint8))
    a, b = 15.5, 143.5
    Hm = cv2.getPerspectiveTransform(np.array([[a, b], [b, b], [b, a], [a, a]], np.float32),
                                     corners.astype(np.float32))
    img = cv2.warpPerspective(src, Hm, (W, H), borderValue=128)
    (d2,) = detect_corners(img, det)
    assert d2.tag_id == 3
    assert np.abs(d2.corners_px - np.roll(d.corners_px, 2, axis=0)).max() < 0.15


def test_tag_corners_follow_the_tag_frame():
    c = tag_corners(0.1)
    assert np.allclose(c[0], [-0.05, -0.05, 0]) and np.allclose(c[2], [0.05, 0.05, 0])
    # counter-clockwise seen from the front (+z)
    assert np.cross(c[1] - c[0], c[2] - c[1])[2] > 0


# -- layout and model files ---------------------------------------------------------------
def test_layout_rejects_duplicate_ids_and_bad_sizes():
    spec = TAG_LAYOUT[0]
    with pytest.raises(TagLayoutError, match="twice"):
        tags.check_layout([spec, spec])
    with pytest.raises(TagLayoutError, match="size"):
        tags.check_layout([TagSpec(7, "carton", spec.body, spec.X_OT, -0.01)])
    with pytest.raises(TagLayoutError, match="tag36h11 id"):
        tag_image(600)


def test_model_files_match_the_layout():
    assert_generated_files_current(tags.model_files(), tags.TAGS_DIR, "python -m perception.tags")


def test_every_carton_yaw_shows_a_side_tag_frontally():
    # Side-tag normals every 90 deg: at any yaw some side faces a horizontal viewer within 45 deg.
    normals = [s.X_OT.rotation().matrix()[:, 2] for s in tags.CARTON_TAGS]
    side = [n for n in normals if abs(n[2]) < 1e-9]
    assert len(side) == 4
    for yaw in np.radians(np.arange(-180, 180, 7.5)):
        view = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        assert max(n @ view for n in side) >= np.cos(np.radians(45)) - 1e-9


# -- images -------------------------------------------------------------------------------
def test_corrupt_images_raise_image_error():
    good = np.zeros((H, W, 4), np.uint8)
    assert as_gray(good, W, H).shape == (H, W)
    with pytest.raises(ImageError, match="dtype"):
        detect_tags(good.astype(np.float32), INFO, RigidTransform())
    with pytest.raises(ImageError, match="shape"):
        detect_tags(np.zeros((H, W, 2), np.uint8), INFO, RigidTransform())
    with pytest.raises(ImageError, match="640 x 480"):
        detect_tags(np.zeros((480, 640, 4), np.uint8), INFO, RigidTransform())
    with pytest.raises(ImageError, match="list"):
        detect_tags([[0]], INFO, RigidTransform())


def test_duplicate_tag_raises():
    img = warp_tag(2, square((300.0, 300.0), 60.0))
    img = warp_tag(2, square((800.0, 350.0), 60.0), image=img)
    with pytest.raises(DuplicateTagError, match="tag 2 is detected twice"):
        detect_tags(img, INFO, RigidTransform(), camera="cam")


def test_tag_outside_the_layout_gets_no_pose():
    img = warp_tag(100, square((300.0, 300.0), 60.0))
    img = warp_tag(4, square((800.0, 350.0), 60.0), image=img)
    dets = {d.tag_id: d for d in detect_tags(img, INFO, RigidTransform())}
    assert set(dets) == {4, 100}
    assert dets[100].X_CT is None and dets[4].X_CT is not None


# -- single-tag pose ----------------------------------------------------------------------
def project(X_CT, pts_T):
    P = X_CT.multiply(np.asarray(pts_T).T).T
    return P[:, :2] / P[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def test_tag_pose_recovers_a_projected_pose():
    X_CT = RigidTransform(RollPitchYaw(2.6, 0.3, -0.4), [0.05, -0.03, 0.8])
    est, other, err = tag_pose(project(X_CT, tag_corners(0.05)), 0.05, K)
    assert err < 1e-6
    assert np.allclose(est.GetAsMatrix4(), X_CT.GetAsMatrix4(), atol=1e-6)
    assert other is not None


def test_tag_pose_chooses_the_planar_flip_by_the_expected_normal():
    # A flat tag (z up) seen from 1.5 m at 60 deg elevation: with 0.3 px corner noise the
    # lower-reprojection solution is the flipped one in a good share of the draws.
    X_WT = RigidTransform()
    e = np.radians(60.0)
    X_WC = look_at((1.5 * np.cos(e), 0.0, 1.5 * np.sin(e)), (0, 0, 0))
    uv = project(X_WC.inverse() @ X_WT, tag_corners(0.05))
    rng = np.random.default_rng(0)

    def tilt(X_CT):
        return np.degrees(np.arccos(min(1.0, (X_WC.rotation() @ X_CT.rotation()).matrix()[2, 2])))

    flipped_by_error = 0
    for _ in range(200):
        noisy = uv + rng.normal(0.0, 0.3, uv.shape)
        by_err, alt_err, _ = tag_pose(noisy, 0.05, K)
        by_normal, alt, _ = tag_pose(noisy, 0.05, K, R_WC=X_WC.rotation(), expected_normal_z_W=1.0)
        assert tilt(by_normal) <= tilt(alt) + 1e-9
        if tilt(by_err) > tilt(alt_err):
            flipped_by_error += 1
            assert tilt(by_normal) < tilt(by_err)
    assert flipped_by_error >= 10


# -- fusion -------------------------------------------------------------------------------
def fake_detections(X_WO, views, specs, noise=0.0, seed=0):
    """Detections as detect_tags would give them for an object at X_WO (corners projected)."""
    rng = np.random.default_rng(seed)
    out = []
    for v in views.values():
        for s in specs:
            X_CT = v.X_WC.inverse() @ X_WO @ s.X_OT
            n_C = X_CT.rotation().matrix()[:, 2]
            if n_C @ X_CT.translation() > 0:          # back face: not visible
                continue
            px = project(X_CT, tag_corners(s.size)) + rng.normal(0.0, noise, (4, 2))
            X_est, alt, err = tag_pose(px, s.size, K, R_WC=v.X_WC.rotation(),
                                       expected_normal_z_W=s.X_OT.rotation().matrix()[2, 2])
            out.append(TagDetection(s.tag_id, v.name, px, 100.0, 0, X_est, v.X_WC @ X_est, err, alt))
    return out


VIEWS = {
    "a": CameraView("a", INFO, look_at((1.1, -0.05, 0.7), (0.5, -0.05, 0.08))),
    "b": CameraView("b", INFO, look_at((0.5, -0.8, 0.65), (0.5, -0.05, 0.08))),
}
X_CARTON = RigidTransform(RollPitchYaw(0, 0, 0.4), [0.52, -0.07, 0.1])


def test_fusion_recovers_the_carton_pose_from_two_cameras():
    dets = fake_detections(X_CARTON, VIEWS, tags.CARTON_TAGS)
    assert {d.camera for d in dets} == {"a", "b"}
    pose = estimate_object_pose(dets, VIEWS, "carton")
    assert pose.cameras == ("a", "b")
    assert np.allclose(pose.X_WO.GetAsMatrix4(), X_CARTON.GetAsMatrix4(), atol=1e-6)
    noisy = estimate_object_pose(fake_detections(X_CARTON, VIEWS, tags.CARTON_TAGS, noise=0.2), VIEWS, "carton")
    assert np.linalg.norm(noisy.X_WO.translation() - X_CARTON.translation()) < 2e-3
    assert noisy.reprojection_px < 0.5


def test_cameras_that_disagree_raise():
    dets = fake_detections(X_CARTON, VIEWS, tags.CARTON_TAGS)
    # camera b's calibration is 4 cm off the truth the detections were made with
    shifted = dict(VIEWS, b=CameraView("b", INFO, RigidTransform([0.0, 0.04, 0.0]) @ VIEWS["b"].X_WC))
    with pytest.raises(InconsistentPoseError, match="cameras disagree.*px.*off camera 'b'.*'b' alone puts the carton"):
        estimate_object_pose(dets, shifted, "carton")


def test_a_turned_camera_that_sees_an_upright_carton_tilted_is_left_out():
    from pydrake.math import RotationMatrix

    dets = fake_detections(X_CARTON, VIEWS, tags.CARTON_TAGS, noise=0.1, seed=2)
    # camera b is believed turned 1 deg about a horizontal axis and 1 cm off: it sees the carton tilted
    turned = RigidTransform(RotationMatrix.MakeXRotation(np.radians(1.0)), [0.01, 0.0, 0.0])
    bad = dict(VIEWS, b=CameraView("b", INFO, VIEWS["b"].X_WC @ turned))
    with pytest.raises(InconsistentPoseError, match="cameras disagree"):
        estimate_object_pose(dets, bad, "carton")  # nothing known about the object: refused
    pose = estimate_object_pose(dets, bad, "carton", upright_camera_deg=0.4)
    assert pose.cameras == ("a",) and set(pose.rejected) == {"b"}
    assert "tilted" in pose.rejected["b"] and "calibration" in pose.rejected["b"]
    assert np.linalg.norm(pose.X_WO.translation() - X_CARTON.translation()) < 3e-3
    # a camera turned about the vertical only shows no tilt: the disagreement is still refused
    yawed = dict(VIEWS, b=CameraView("b", INFO, RigidTransform(RotationMatrix.MakeZRotation(np.radians(1.5)))
                                     @ VIEWS["b"].X_WC))
    with pytest.raises(InconsistentPoseError, match="cameras disagree"):
        estimate_object_pose(dets, yawed, "carton", upright_camera_deg=0.4)


def test_a_distant_camera_with_a_poor_depth_does_not_spoil_or_veto_the_fused_pose():
    far = dict(VIEWS, far=CameraView("far", INFO, look_at((0.52, 3.5, 1.0), (0.52, -0.07, 0.1))))
    dets = fake_detections(X_CARTON, far, tags.CARTON_TAGS, noise=0.3, seed=3)
    alone = estimate_object_pose([d for d in dets if d.camera == "far"], far, "carton")
    fused = estimate_object_pose(dets, far, "carton")
    assert "far" in fused.cameras
    error = lambda X: np.linalg.norm(X.translation() - X_CARTON.translation())
    assert error(alone.X_WO) > 4 * error(fused.X_WO)
    assert error(fused.X_WO) < 2e-3


def test_misplaced_tag_raises():
    dets = fake_detections(X_CARTON, {"a": VIEWS["a"]}, tags.CARTON_TAGS)
    assert len(dets) >= 2
    moved = tuple(TagSpec(s.tag_id, s.object_name, s.body, RigidTransform([0, 0, -0.03]) @ s.X_OT, s.size)
                  if s.tag_id == dets[0].tag_id else s for s in tags.TAG_LAYOUT)
    with pytest.raises(InconsistentPoseError, match="px"):
        estimate_object_pose(dets, {"a": VIEWS["a"]}, "carton", layout=moved)


def test_unseen_object_raises_tag_not_found_naming_ids_and_cameras():
    dets = fake_detections(X_CARTON, VIEWS, tags.CARTON_TAGS)
    with pytest.raises(TagNotFoundError) as info:
        estimate_object_pose(dets, VIEWS, "goal")
    assert info.value.tag_ids == tuple(s.tag_id for s in tags.GOAL_TAGS)
    assert info.value.cameras == ("a", "b")
    assert "goal" in str(info.value) and "10" in str(info.value) and "'a'" in str(info.value)


def test_upright_frame_keeps_yaw_and_rejects_tilt():
    X = RigidTransform(RollPitchYaw(0.01, -0.02, 0.7), [0.5, 0.1, 0.1])
    f = upright_frame(X)
    assert np.allclose(f.origin, [0.5, 0.1, 0.1])
    assert f.rotation[2, 2] == 1.0 and abs(np.arctan2(f.rotation[1, 0], f.rotation[0, 0]) - 0.7) < 0.01
    with pytest.raises(NotUprightError, match="tilted"):
        upright_frame(RigidTransform(RollPitchYaw(0.0, np.radians(30), 0.0), [0.5, 0.1, 0.1]))


def test_images_must_match_the_cameras():
    from perception.detect import detect_in_views
    img = np.zeros((H, W, 4), np.uint8)
    with pytest.raises(ImageError, match=r"no image for cameras \['b'\]"):
        detect_in_views({"a": img}, VIEWS)
    with pytest.raises(ImageError, match="unknown cameras"):
        detect_in_views({"a": img, "b": img, "c": img}, VIEWS)


def test_default_cameras_are_vtk_1280x720_without_shadows():
    from pydrake.geometry import RenderEngineVtkParams
    from perception.cameras import DEFAULT_VIEWS, camera_views, default_camera_configs
    configs = default_camera_configs()
    assert len({c.name for c in configs}) == len(configs) >= 2
    for c in configs:
        assert (c.width, c.height) == (1280, 720)
        assert isinstance(c.renderer_class, RenderEngineVtkParams)
        assert c.renderer_class.cast_shadows is False and len(c.renderer_class.lights) >= 1
    for v in camera_views(configs).values():
        # FovDegrees(y=...) and CameraInfo.fov_y are both the vertical field of view
        assert v.info.width() == 1280 and abs(v.info.fov_y() - np.radians(DEFAULT_VIEWS[v.name][2])) < 1e-9


def test_detectors_free_cleanly_in_a_fresh_process():
    # pupil-apriltags frees the families before the detector (an intermittent segfault at exit);
    # ours frees the detector first: build, use and drop many in a child process
    import subprocess
    import sys

    code = ("import gc, numpy as np\n"
            "from perception.detect import _Detector, FAMILY, make_detector\n"
            "assert isinstance(make_detector(), _Detector)\n"
            "img = np.zeros((64, 64), np.uint8)\n"
            "for _ in range(20):\n"
            "    d = _Detector(families=FAMILY, quad_decimate=2.0)\n"
            "    d.detect(img)\n"
            "    del d\n"
            "    gc.collect()\n"
            "make_detector().detect(img)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
