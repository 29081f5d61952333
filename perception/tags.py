"""tag36h11 AprilTags: images, their layout on the task's objects, and the decal models.

Tag frame T (used everywhere in perception): origin at the centre of the tag on
the decal surface; x to the right and y up as the printed tag is viewed from the
front in the official AprilTag orientation; z out of the tag, towards the viewer.
The tag's *size* is the edge of its black square (8 of its 10 cells); the decal
also carries the 1-cell white quiet border, so the decal edge is ``size * 10 / 8``.

OpenCV draws tag36h11 markers (``cv2.aruco.generateImageMarker``) rotated by
180 deg against the official AprilTag images: the ids agree, the corner order and
hence the tag frame do not. `tag_image` returns the official orientation, which
is what pupil-apriltags decodes with corner 0 at the bottom-left.

The decal files under ``models/tags/`` are generated from `CARTON_TAGS` and
`GOAL_TAGS` by ``python -m perception.tags`` (a test checks they are in sync).
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from models import MODELS_DIR
from .errors import TagLayoutError

FAMILY = "tag36h11"
GRID_CELLS = 10       # official image: 1 white + 1 black + 6 data + 1 black + 1 white cells
BLACK_CELLS = 8       # the black square whose edge is the tag "size"
DECAL_LIFT = 0.001    # decal above the object's outermost visual (m), so it never z-fights
TAGS_DIR = MODELS_DIR / "tags"
PACKAGE = "tpgp_models"

# Milk carton (models/scene/milk_carton.sdf): a 6.8 x 6.8 x 20 cm box, frame at its
# geometric centre, z up, wearing a 6.9 cm wide colour band around its upper part.
CARTON_SIZE = (0.068, 0.068, 0.20)
CARTON_BAND = 0.069


def _check_id(tag_id: int) -> int:
    if not isinstance(tag_id, (int, np.integer)) or not 0 <= int(tag_id) < 587:
        raise TagLayoutError(f"tag id {tag_id!r} is not a tag36h11 id; use an integer in [0, 587)")
    return int(tag_id)


def opencv_tag_image(tag_id: int) -> np.ndarray:
    """(10, 10) uint8 tag36h11 image as OpenCV draws it (with the white border added).

    This is the official AprilTag image rotated by 180 deg; see the module docstring.
    """
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, _check_id(tag_id), BLACK_CELLS, borderBits=1)
    return np.pad(marker, 1, constant_values=255)


def tag_image(tag_id: int, cell_px: int = 1) -> np.ndarray:
    """Official tag36h11 image, (10 * cell_px, 10 * cell_px) uint8, 0 black and 255 white."""
    if int(cell_px) < 1:
        raise TagLayoutError(f"cell_px={cell_px}; it must be a positive integer")
    official = np.ascontiguousarray(np.rot90(opencv_tag_image(tag_id), 2))
    return np.kron(official, np.ones((int(cell_px), int(cell_px)), np.uint8))


def tag_corners(size: float) -> np.ndarray:
    """(4, 3) corners of the black square in the tag frame T, in detection order.

    pupil-apriltags returns corners counter-clockwise starting at the bottom-left
    of the upright official image: bottom-left, bottom-right, top-right, top-left.
    """
    h = 0.5 * size
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


@dataclass(frozen=True)
class TagSpec:
    """One tag on one object.

    Attributes:
        tag_id: tag36h11 id.
        object_name: the task object it localises ("carton" or "goal").
        body: scoped name of the body it is welded to, e.g. "milk_carton::carton".
        X_OT: pose of the tag frame T in the object's (body's) frame O.
        size: edge of the black square (m).
    """

    tag_id: int
    object_name: str
    body: str
    X_OT: RigidTransform
    size: float

    @property
    def decal_size(self) -> float:
        return self.size * GRID_CELLS / BLACK_CELLS

    def corners_O(self) -> np.ndarray:
        """(4, 3) black-square corners in the object frame, in detection order."""
        return self.X_OT.multiply(tag_corners(self.size).T).T


def _face_frame(normal_O, up_O, centre_O) -> RigidTransform:
    """Tag frame with z along `normal_O`, y along `up_O`, x = y cross z."""
    z = np.asarray(normal_O, float)
    y = np.asarray(up_O, float)
    x = np.cross(y, z)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), np.asarray(centre_O, float))


def carton_tags(first_id: int = 0, size_xyz=CARTON_SIZE, band=CARTON_BAND) -> tuple[TagSpec, ...]:
    """Five tags on the carton: one on each side face (upper half) and one on the top.

    The side tags make at least one face a frontal view for any yaw; the top tag
    is seen from above at every yaw. Black square 0.8 of the decal, decal 92 % of
    the face width.
    """
    hx, hy = (0.5 * max(s, band) for s in size_xyz[:2])
    hz = 0.5 * size_xyz[2]
    decal = 0.92 * min(size_xyz[0], size_xyz[1])
    size = decal * BLACK_CELLS / GRID_CELLS
    z_side = hz - 0.5 * decal - 0.004       # as high on the face as the decal fits
    up = (0.0, 0.0, 1.0)
    faces = [
        _face_frame((1, 0, 0), up, (hx + DECAL_LIFT, 0, z_side)),
        _face_frame((0, 1, 0), up, (0, hy + DECAL_LIFT, z_side)),
        _face_frame((-1, 0, 0), up, (-hx - DECAL_LIFT, 0, z_side)),
        _face_frame((0, -1, 0), up, (0, -hy - DECAL_LIFT, z_side)),
        _face_frame((0, 0, 1), (1, 0, 0), (0, 0, hz + DECAL_LIFT)),
    ]
    return tuple(TagSpec(first_id + i, "carton", "milk_carton::carton", X, size) for i, X in enumerate(faces))


def box_tags(first_id: int, size_xyz, body: str, *, margin: float = 0.0,
             object_name: str = "carton") -> tuple[TagSpec, ...]:
    """Five tags on an upright box (frame at its centre, z up): one high on each side face, one on top.

    Each side decal is 92 % of its face's width, at most 46 % of the box's height; the top one
    92 % of the top's shorter edge. ``margin``: how far the box's outermost side visuals stand
    out of ``size_xyz`` (m), so the side decals lie on them. For the milk carton
    (`CARTON_SIZE`, its band 0.5 mm proud) this is `carton_tags`' layout.
    """
    sx, sy, sz = (float(s) for s in size_xyz)
    hx, hy, hz = 0.5 * (sx + 2 * margin), 0.5 * (sy + 2 * margin), 0.5 * sz
    up = (0.0, 0.0, 1.0)
    faces = []
    for normal, width, centre in (((1, 0, 0), sy, (hx, 0.0)), ((0, 1, 0), sx, (0.0, hy)),
                                  ((-1, 0, 0), sy, (-hx, 0.0)), ((0, -1, 0), sx, (0.0, -hy))):
        decal = min(0.92 * width, 0.46 * sz)
        lift = np.asarray(normal[:2], float) * DECAL_LIFT
        faces.append((_face_frame(normal, up, (centre[0] + lift[0], centre[1] + lift[1], hz - 0.5 * decal - 0.004)),
                      decal))
    faces.append((_face_frame((0, 0, 1), (1, 0, 0), (0, 0, hz + DECAL_LIFT)), 0.92 * min(sx, sy)))
    return tuple(TagSpec(first_id + i, object_name, body, X, decal * BLACK_CELLS / GRID_CELLS)
                 for i, (X, decal) in enumerate(faces))


def cylinder_tags(first_id: int, diameter: float, height: float, body: str, *,
                  object_name: str = "carton") -> tuple[TagSpec, ...]:
    """One tag on the lid of an upright cylinder (frame at its centre, z its axis), its edges along
    the frame's x and y: the black square is 96 % of the square the lid's circle holds, so only the
    corners of the decal's white border reach past the rim."""
    decal = 0.96 * float(diameter) / np.sqrt(2.0) * GRID_CELLS / BLACK_CELLS
    X = _face_frame((0, 0, 1), (1, 0, 0), (0, 0, 0.5 * float(height) + DECAL_LIFT))
    return (TagSpec(first_id, object_name, body, X, decal * BLACK_CELLS / GRID_CELLS),)


# The goal marker (models/scene/goal_marker.sdf) is a 1 mm thick disc on the board.
GOAL_MARKER_TOP = 0.001


def goal_tags(first_id: int = 10, decal: float = 0.10) -> tuple[TagSpec, ...]:
    """One flat tag centred on the goal point, lying on the goal marker's disc (z up)."""
    size = decal * BLACK_CELLS / GRID_CELLS
    X = _face_frame((0, 0, 1), (1, 0, 0), (0, 0, GOAL_MARKER_TOP + DECAL_LIFT))
    return (TagSpec(first_id, "goal", "goal::goal_marker", X, size),)


CARTON_TAGS = carton_tags()
GOAL_TAGS = goal_tags()
TAG_LAYOUT: tuple[TagSpec, ...] = CARTON_TAGS + GOAL_TAGS
OBJECTS = ("carton", "goal")


def check_layout(layout) -> dict[int, TagSpec]:
    """Layout as {id: spec}; raises TagLayoutError on a duplicate id or a bad size."""
    by_id: dict[int, TagSpec] = {}
    for spec in layout:
        _check_id(spec.tag_id)
        if spec.tag_id in by_id:
            raise TagLayoutError(f"tag id {spec.tag_id} appears twice in the layout; every tag needs its own id")
        size = spec.size
        if isinstance(size, (bool, np.bool_)) or not isinstance(size, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(size) and size > 0):
            raise TagLayoutError(f"tag {spec.tag_id} has size {spec.size}; it must be a positive length in metres")
        by_id[spec.tag_id] = spec
    return by_id


# -- decal model files --------------------------------------------------------------
TEXTURE_CELL_PX = 32


def _stem(tag_id: int) -> str:
    return f"tag36h11_{tag_id:05d}"


def decal_obj_text(spec: TagSpec) -> str:
    """OBJ quad of the decal in the tag frame, textured with the official image."""
    a = 0.5 * spec.decal_size
    stem = _stem(spec.tag_id)
    return (f"# tag36h11 id {spec.tag_id}: decal {spec.decal_size:.6f} m, black square {spec.size:.6f} m\n"
            f"mtllib {stem}.mtl\n"
            f"o {stem}\n"
            f"v {-a:.6f} {-a:.6f} 0\nv {a:.6f} {-a:.6f} 0\nv {a:.6f} {a:.6f} 0\nv {-a:.6f} {a:.6f} 0\n"
            "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
            "vn 0 0 1\n"
            "usemtl tag\n"
            "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")


def decal_mtl_text(spec: TagSpec) -> str:
    return ("newmtl tag\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
            f"map_Kd {_stem(spec.tag_id)}.png\n")


def _pose_text(X: RigidTransform) -> str:
    rpy = RollPitchYaw(X.rotation()).vector()
    return " ".join(f"{v:.9g}" for v in (*X.translation(), *rpy))


def tags_sdf_text(model_name: str, specs) -> str:
    """SDF model: one link of negligible mass carrying the decals as visuals (no collision)."""
    visuals = "".join(
        f"""      <visual name="{_stem(s.tag_id)}">
        <pose>{_pose_text(s.X_OT)}</pose>
        <geometry><mesh><uri>package://{PACKAGE}/tags/{_stem(s.tag_id)}.obj</uri></mesh></geometry>
      </visual>
""" for s in specs)
    return f"""<?xml version="1.0"?>
<!-- Generated by `python -m perception.tags`; edit perception/tags.py instead. -->
<sdf version="1.7">
  <model name="{model_name}">
    <link name="{model_name}">
      <inertial>
        <mass>1e-6</mass>
        <inertia><ixx>1e-12</ixx><iyy>1e-12</iyy><izz>1e-12</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
{visuals}    </link>
  </model>
</sdf>
"""


def directives_text(groups) -> str:
    lines = ["# Generated by `python -m perception.tags`: AprilTag decals welded to the task's objects.",
             "directives:"]
    for model_name, parent in groups:
        lines += [f"- add_model:",
                  f"    name: {model_name}",
                  f"    file: package://{PACKAGE}/tags/{model_name}.sdf",
                  f"- add_weld:",
                  f"    parent: {parent}",
                  f"    child: {model_name}::{model_name}"]
    return "\n".join(lines) + "\n"


TAG_MODELS = (("carton_tags", "milk_carton::carton", CARTON_TAGS), ("goal_tags", "goal::goal_marker", GOAL_TAGS))


def decal_files(model_name: str, parent: str, specs) -> dict[str, str | np.ndarray]:
    """The decal model of one body: ``<model_name>.sdf`` and each tag's OBJ, MTL and PNG (name ->
    text, or an RGB image for PNGs); ``parent`` is the body the decals are welded to."""
    if any(s.body != parent for s in specs):
        raise TagLayoutError(f"{model_name} mixes tags of several bodies; one model per body")
    files: dict[str, str | np.ndarray] = {}
    for spec in specs:
        stem = _stem(spec.tag_id)
        files[f"{stem}.obj"] = decal_obj_text(spec)
        files[f"{stem}.mtl"] = decal_mtl_text(spec)
        files[f"{stem}.png"] = np.repeat(tag_image(spec.tag_id, TEXTURE_CELL_PX)[..., None], 3, axis=2)
    files[f"{model_name}.sdf"] = tags_sdf_text(model_name, specs)
    return files


def model_files() -> dict[str, str | np.ndarray]:
    """Every generated file of the default layout under models/tags/: name -> text, or an RGB
    image for PNGs. ``tags.dmd.yaml`` welds the carton's and the goal's decals, ``goal_tags.dmd.yaml``
    the goal's alone (for a scenario with an object of its own, `robot.objects`)."""
    files: dict[str, str | np.ndarray] = {}
    for model_name, parent, specs in TAG_MODELS:
        files.update(decal_files(model_name, parent, specs))
    files["tags.dmd.yaml"] = directives_text([(m, p) for m, p, _ in TAG_MODELS])
    files["goal_tags.dmd.yaml"] = directives_text([("goal_tags", "goal::goal_marker")])
    return files


def write_files(files: dict, directory: pathlib.Path = TAGS_DIR) -> list[pathlib.Path]:
    """Write `model_files`-like {name: text or RGB image} into ``directory``."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, content in files.items():
        path = directory / name
        if isinstance(content, np.ndarray):
            cv2.imwrite(str(path), content)
        else:
            path.write_text(content)
        written.append(path)
    return written


def write_model_files(directory: pathlib.Path = TAGS_DIR) -> list[pathlib.Path]:
    return write_files(model_files(), directory)


if __name__ == "__main__":
    for p in write_model_files():
        print(f"wrote {p}")
