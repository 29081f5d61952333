"""The Franka Panda for Drake, converted once from example-robot-data's ``panda_description``.

Drake 1.51 parses neither STL nor DAE and needs OBJ files with normals, so
:func:`panda_urdf_path` converts the package's meshes with trimesh (collision
STL -> OBJ with vertex normals; visual DAE -> OBJ with one ``.mtl`` per mesh,
keeping the per-part colours), rewrites the URDF to point at them, and writes
the result into a user cache directory keyed by the example-robot-data version
and by :data:`CONVERTER_VERSION`. The converted meshes are never committed.

The rewritten URDF also

* adds a ``SimpleTransmission`` (actuator) for joints 1-7 and for each finger
  joint, and drops the URDF's ``<mimic>`` coupling of ``panda_finger_joint2``:
  Drake would turn it into a SAP coupler constraint, which doubles the cost of
  every 1 ms plant step even when nothing touches (measured 2x); the gripper
  controller (robot/gripper.py) drives both fingers to the same width instead,
* adds reflected rotor inertia (``drake:rotor_inertia``, ``drake:gear_ratio``)
  so that stiff impedance gains stay stable at 1 kHz with a one-tick delay,
  and a reflected mass of 0.5 kg to each finger drive (a 15 g finger under a
  stiff force-limited PD is unstable at 1 ms steps),
* drops ROS-only tags Drake would warn about (``safety_controller``, the
  franka-specific ``dynamics`` attributes),
* gives each fingertip four small spherical rubber pads (plus friction
  properties) that protrude 1 mm from the fingertip box, so a grasp has four
  point contacts per finger and resists torques about the grasp axis,
* filters the Panda's self-collisions (convex hulls of neighbouring links
  overlap; the task does not need self-collision checks).

Two URDFs are written: ``panda.urdf`` (9 joints: 7 arm + 2 fingers) for the
simulation, ``panda_arm.urdf`` (7 joints, fingers welded half open) for the
controller's model plant and for inverse kinematics without a scene.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import pathlib
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

__all__ = [
    "PandaModelError",
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "Q_LOWER",
    "Q_UPPER",
    "V_LIMIT",
    "TORQUE_LIMIT",
    "FINGER_UPPER",
    "FINGER_FORCE_LIMIT",
    "Q_HOME",
    "TCP_FRAME",
    "BASE_FRAME",
    "HAND_FRAME",
    "MODEL_INSTANCE_NAME",
    "CONVERTER_VERSION",
    "panda_urdf_path",
    "panda_arm_urdf_path",
    "panda_cache_dir",
    "add_panda",
    "example_robot_data_dir",
]


class PandaModelError(RuntimeError):
    """The Panda model cannot be found, converted or loaded as it is on disk."""


# Joint names, in the order of the plant's generalized positions and of the actuators.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
MODEL_INSTANCE_NAME = "panda"
BASE_FRAME = "panda_link0"
HAND_FRAME = "panda_hand"
TCP_FRAME = "panda_hand_tcp"

# Limits of franka_ros' panda.urdf (rad, rad/s, Nm), also read back from the URDF in a test.
Q_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
V_LIMIT = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
TORQUE_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
FINGER_UPPER = 0.04  # m, each finger; the opening width is twice the finger joint position.
FINGER_FORCE_LIMIT = 100.0  # N per finger, actuator effort limit written into the URDF.

# The franka_ros "ready" posture: hand above the table in front of the robot, pointing down.
Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])

# Reflected rotor inertia (kg m^2) = rotor_inertia * gear_ratio^2: the values Franka gives for the
# FR3 (as Drake's own franka_description uses them). Without it the light wrist is unstable at
# stiff gains with the controller's 1 ms delay.
_GEAR_RATIO = 100.0
_REFLECTED_INERTIA = np.array([0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064])
_FINGER_HALF_OPEN = 0.02  # finger position welded into panda_arm.urdf
# Reflected mass (kg) of each finger's drive (the fingers themselves weigh 15 g): it keeps the
# gripper's force-limited PD stable at 1 ms steps, as the real hand's geared drive does.
_FINGER_REFLECTED_MASS = 0.5

# Bump when the conversion's output changes, so old caches are not reused.
CONVERTER_VERSION = 4

_CACHE_ENV = "TPGP_CACHE_DIR"
_MANIFEST = "manifest.json"
_verified: dict[pathlib.Path, bool] = {}


# --------------------------------------------------------------------------- locating
def example_robot_data_dir() -> pathlib.Path:
    """The installed ``panda_description`` folder of example-robot-data.

    Raises :class:`PandaModelError` when the package is not installed or lacks the Panda.
    """
    candidates: list[pathlib.Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        for f in dist.files or ():
            if str(f).endswith("panda_description/urdf/panda.urdf"):
                candidates.append(pathlib.Path(dist.locate_file(f)).parents[1])
                break
    except importlib.metadata.PackageNotFoundError:
        pass
    for root in {sys.prefix, *map(str, _site_dirs())}:
        candidates.append(pathlib.Path(root) / "cmeel.prefix/share/example-robot-data/robots/panda_description")
    for c in candidates:
        if (c / "urdf" / "panda.urdf").is_file():
            return c.resolve()
    raise PandaModelError(
        "example-robot-data's panda_description was not found (looked in: "
        + ", ".join(str(c) for c in candidates)
        + "); install it with `.venv/bin/pip install example-robot-data`."
    )


def _site_dirs():
    import site

    dirs = list(getattr(site, "getsitepackages", lambda: [])())
    dirs.append(site.getusersitepackages() if hasattr(site, "getusersitepackages") else "")
    dirs += [p for p in sys.path if p.endswith("site-packages")]
    return [pathlib.Path(d) for d in dirs if d]


def _erd_version() -> str:
    try:
        return importlib.metadata.version("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _cache_root() -> pathlib.Path:
    env = os.environ.get(_CACHE_ENV)
    if env:
        return pathlib.Path(env).expanduser()
    import platformdirs

    return pathlib.Path(platformdirs.user_cache_dir("tpgp"))


def panda_cache_dir() -> pathlib.Path:
    """Where the converted model lives (need not exist yet)."""
    return _cache_root() / f"panda-erd{_erd_version()}-c{CONVERTER_VERSION}"


# --------------------------------------------------------------------------- public
def panda_urdf_path(*, rebuild: bool = False) -> pathlib.Path:
    """Path of the converted 9-joint Panda URDF, converting it first if needed.

    The conversion writes into a temporary folder next to the cache folder and
    renames it into place, so parallel pytest workers never see a half-written
    model: whoever loses the race discards its copy. An existing cache is
    checked against its manifest (size and SHA-256 of every file); a corrupt
    cache raises :class:`PandaModelError` saying how to rebuild it (``rebuild=True``
    or deleting the folder), it is never silently replaced.
    """
    return _ensure_cache(rebuild) / "urdf" / "panda.urdf"


def panda_arm_urdf_path(*, rebuild: bool = False) -> pathlib.Path:
    """Path of the 7-joint variant (fingers welded half open), for model-based controllers and IK."""
    return _ensure_cache(rebuild) / "urdf" / "panda_arm.urdf"


def add_panda(plant, parser=None, weld_to=None, X_PB=None, *, arm_only: bool = False, name: str = MODEL_INSTANCE_NAME):
    """Add the Panda to ``plant``, its base ``panda_link0`` welded to ``weld_to``.

    Args:
        plant: a MultibodyPlant not yet finalized (discrete, 1 ms, SAP in this project).
        parser: a Parser of ``plant`` (one is made if None).
        weld_to: the frame to weld the base to (default: the world frame).
        X_PB: pose of the base in ``weld_to`` (RigidTransform; default identity).
        arm_only: load ``panda_arm.urdf`` (7 joints, 7 actuators) instead of ``panda.urdf``
            (9 joints, 9 actuators: joints 1-7, then ``panda_finger_joint1``, ``panda_finger_joint2``).
        name: the model instance's name.

    Returns the ModelInstanceIndex.
    """
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser

    if parser is None:
        parser = Parser(plant)
    urdf = panda_arm_urdf_path() if arm_only else panda_urdf_path()
    try:
        text = urdf.read_text()
        if name != MODEL_INSTANCE_NAME:
            text = text.replace(f'<robot name="{MODEL_INSTANCE_NAME}"', f'<robot name="{name}"', 1)
        # AddModelsFromString resolves relative mesh paths against the current directory,
        # so parse the file itself when the name is the default.
        if name == MODEL_INSTANCE_NAME:
            (instance,) = parser.AddModels(str(urdf))
        else:
            renamed = urdf.with_name(f".{name}.{os.getpid()}.urdf")
            renamed.write_text(text)
            try:
                (instance,) = parser.AddModels(str(renamed))
            finally:
                renamed.unlink(missing_ok=True)
    except RuntimeError as e:
        raise PandaModelError(
            f"Drake could not load the Panda model {urdf}: {e}; rebuild it with "
            "robot.panda.panda_urdf_path(rebuild=True) or delete that folder."
        ) from e
    frame = plant.world_frame() if weld_to is None else weld_to
    plant.WeldFrames(frame, plant.GetFrameByName(BASE_FRAME, instance), X_PB if X_PB is not None else RigidTransform())
    return instance


# --------------------------------------------------------------------------- cache
def _sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _verify(folder: pathlib.Path) -> None:
    manifest = folder / _MANIFEST
    fix = (
        f"rebuild it with robot.panda.panda_urdf_path(rebuild=True) or delete {folder}"
    )
    try:
        entries = json.loads(manifest.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PandaModelError(f"the cached Panda model's manifest {manifest} is missing or unreadable ({e}); {fix}.") from e
    for rel, (size, digest) in entries.items():
        p = folder / rel
        if not p.is_file():
            raise PandaModelError(f"the cached Panda model file {p} is missing; {fix}.")
        if p.stat().st_size != size or _sha256(p) != digest:
            raise PandaModelError(f"the cached Panda model file {p} is corrupt (size or SHA-256 differs from the manifest); {fix}.")


def _ensure_cache(rebuild: bool) -> pathlib.Path:
    folder = panda_cache_dir()
    if rebuild and folder.exists():
        _verified.pop(folder, None)
        trash = folder.with_name(f".{folder.name}.old-{os.getpid()}")
        try:
            folder.rename(trash)
            shutil.rmtree(trash, ignore_errors=True)
        except OSError:
            pass  # another process rebuilt or removed it meanwhile
    if folder.exists():
        if not _verified.get(folder):
            _verify(folder)
            _verified[folder] = True
        return folder
    src = example_robot_data_dir()
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{folder.name}.tmp-", dir=folder.parent))
    try:
        _convert(src, tmp)
        try:
            tmp.rename(folder)
        except OSError:
            if not folder.exists():
                raise
            # Lost the race to a parallel worker; its copy is as good as ours.
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    _verify(folder)
    _verified[folder] = True
    return folder


# --------------------------------------------------------------------------- conversion
def _fmt(a: np.ndarray, prefix: str) -> str:
    # One %-format over the whole array: ~5x faster than a generator of f-strings.
    return (f"{prefix} %.6g %.6g %.6g\n" * len(a)) % tuple(a.ravel().tolist())


def _write_obj(path: pathlib.Path, parts, mtl_name: str | None = None) -> None:
    """Write meshes ``parts`` = [(trimesh, material name or None)] into one OBJ with vertex normals."""
    lines = [f"# converted by tpgp robot/panda.py from example-robot-data\n"]
    if mtl_name:
        lines.append(f"mtllib {mtl_name}\n")
    offset = 0
    for i, (mesh, mat) in enumerate(parts):
        v = np.asarray(mesh.vertices, dtype=float)
        n = np.asarray(mesh.vertex_normals, dtype=float)
        f = np.asarray(mesh.faces, dtype=np.int64) + 1 + offset
        lines.append(f"o part{i}\n")
        lines.append(_fmt(v, "v"))
        lines.append(_fmt(n, "vn"))
        if mat:
            lines.append(f"usemtl {mat}\n")
        lines.append(("f %d//%d %d//%d %d//%d\n" * len(f)) % tuple(np.repeat(f, 2, axis=1).ravel().tolist()))
        offset += len(v)
    path.write_text("".join(lines))


def _convert_collision(stl: pathlib.Path, obj: pathlib.Path) -> None:
    import trimesh

    mesh = trimesh.load(stl, force="mesh")
    if len(mesh.faces) == 0:
        raise PandaModelError(f"collision mesh {stl} has no faces; reinstall example-robot-data.")
    mesh.fix_normals()
    _write_obj(obj, [(mesh, None)])


def _convert_visual(dae: pathlib.Path, obj: pathlib.Path) -> None:
    import trimesh

    scene = trimesh.load(dae, force="scene")
    meshes = scene.dump(concatenate=False) if hasattr(scene, "dump") else list(scene.geometry.values())
    if not meshes:
        raise PandaModelError(f"visual mesh {dae} has no geometry; reinstall example-robot-data.")
    colours: dict[tuple, str] = {}
    parts = []
    for m in meshes:
        rgba = (200, 200, 200, 255)
        mat = getattr(m.visual, "material", None)
        if mat is not None:
            c = getattr(mat, "baseColorFactor", None)
            if c is None:
                c = getattr(mat, "diffuse", None)
            if c is not None:
                rgba = tuple(int(x) for x in np.asarray(c).ravel()[:4])
        elif hasattr(m.visual, "face_colors"):
            rgba = tuple(int(x) for x in np.asarray(m.visual.face_colors)[0][:4])
        name = colours.setdefault(rgba, f"mat{len(colours)}")
        parts.append((m, name))
    mtl = obj.with_suffix(".mtl")
    mtl.write_text(
        "".join(
            f"newmtl {name}\nKa 0 0 0\nKd {r / 255:.4f} {g / 255:.4f} {b / 255:.4f}\nKs 0.2 0.2 0.2\nNs 20\nd {a / 255:.4f}\nillum 2\n\n"
            for (r, g, b, a), name in colours.items()
        )
    )
    _write_obj(obj, parts, mtl.name)


def _pad_collisions(link: ET.Element, side: float) -> None:
    """Replace the fingertip ("rubber tip") box of a finger link by a slimmer box and four sphere pads.

    ``side`` is +1 for the left finger (inner face at y = 0, facing -y) and -1 for the right.
    """
    tip_z, half_x, half_z = 45.25e-3, 6.0e-3, 6.5e-3
    radius, protrude = 2.5e-3, 1.0e-3
    for x in (-half_x, half_x):
        for z in (tip_z - half_z, tip_z + half_z):
            c = ET.SubElement(link, "collision", name=f"{link.get('name')}_pad_{'n' if x < 0 else 'p'}{'l' if z < tip_z else 'h'}")
            ET.SubElement(c, "origin", xyz=f"{x:.6g} {side * (radius - protrude):.6g} {z:.6g}", rpy="0 0 0")
            g = ET.SubElement(c, "geometry")
            ET.SubElement(g, "sphere", radius=f"{radius}")
            props = ET.SubElement(c, "drake:proximity_properties")
            ET.SubElement(props, "drake:mu_dynamic", value="1.0")
            ET.SubElement(props, "drake:mu_static", value="1.0")
            ET.SubElement(props, "drake:point_contact_stiffness", value="2.0e5")
            ET.SubElement(props, "drake:hunt_crossley_dissipation", value="20.0")


def _rewrite_urdf(src_urdf: pathlib.Path, arm_only: bool) -> str:
    ET.register_namespace("drake", "http://drake.mit.edu")
    tree = ET.parse(src_urdf)
    robot = tree.getroot()
    robot.set("xmlns:drake", "http://drake.mit.edu")
    for mesh in robot.iter("mesh"):
        fn = mesh.get("filename", "")
        rel = fn.split("panda_description/", 1)[-1]  # meshes/visual/link0.dae
        stem = pathlib.PurePosixPath(rel)
        mesh.set("filename", "../" + str(stem.with_suffix(".obj")))
    for joint in robot.findall("joint"):
        for sc in joint.findall("safety_controller"):
            joint.remove(sc)
        dyn = joint.find("dynamics")
        if dyn is not None:
            for attr in ("D", "K", "mu_coulomb", "mu_viscous"):
                dyn.attrib.pop(attr, None)
        if joint.get("name") in FINGER_JOINTS and arm_only:
            joint.set("type", "fixed")
            origin = joint.find("origin")
            ax = joint.find("axis")
            sign = float(ax.get("xyz").split()[1])
            origin.set("xyz", f"0 {sign * _FINGER_HALF_OPEN} 0.0584")
            for tag in ("axis", "limit", "mimic", "dynamics"):
                for el in joint.findall(tag):
                    joint.remove(el)
        elif joint.get("name") in FINGER_JOINTS:
            for el in joint.findall("mimic"):
                joint.remove(el)
            lim = joint.find("limit")
            lim.set("effort", f"{FINGER_FORCE_LIMIT}")
            lim.set("velocity", "0.3")
    for link in robot.findall("link"):
        name = link.get("name")
        if name in ("panda_leftfinger", "panda_rightfinger"):
            side = 1.0 if name == "panda_leftfinger" else -1.0
            for i, col in enumerate(link.findall("collision")):
                col.set("name", f"{name}_box{i}")
                if i == 3:  # the rubber tip: give it the pads' friction too
                    props = ET.SubElement(col, "drake:proximity_properties")
                    ET.SubElement(props, "drake:mu_dynamic", value="1.0")
                    ET.SubElement(props, "drake:mu_static", value="1.0")
            _pad_collisions(link, side)
    # Transmissions and reflected rotor inertia.
    actuated = list(ARM_JOINTS) + ([] if arm_only else list(FINGER_JOINTS))
    for i, jname in enumerate(actuated):
        t = ET.SubElement(robot, "transmission", name=f"{jname}_tran")
        ET.SubElement(t, "type").text = "transmission_interface/SimpleTransmission"
        j = ET.SubElement(t, "joint", name=jname)
        ET.SubElement(j, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
        a = ET.SubElement(t, "actuator", name=f"{jname}_motor")
        ET.SubElement(a, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
        ET.SubElement(a, "mechanicalReduction").text = "1"
        reflected = _REFLECTED_INERTIA[i] if i < 7 else _FINGER_REFLECTED_MASS
        ET.SubElement(a, "drake:rotor_inertia", value=f"{reflected / _GEAR_RATIO**2:.8g}")
        ET.SubElement(a, "drake:gear_ratio", value=f"{_GEAR_RATIO:g}")
    # Self-collision filter: the whole Panda ignores itself.
    group = ET.SubElement(robot, "drake:collision_filter_group", name="panda_self")
    for link in robot.findall("link"):
        ET.SubElement(group, "drake:member", link=link.get("name"))
    ET.SubElement(group, "drake:ignored_collision_filter_group", name="panda_self")
    ET.indent(tree)
    text = ET.tostring(robot, encoding="unicode")
    # ElementTree writes the namespace declaration twice when it is also set by hand.
    return '<?xml version="1.0"?>\n' + text


def _convert(src: pathlib.Path, out: pathlib.Path) -> None:
    (out / "urdf").mkdir(parents=True)
    for kind, ext, conv in (("collision", ".stl", _convert_collision), ("visual", ".dae", _convert_visual)):
        (out / "meshes" / kind).mkdir(parents=True)
        files = sorted((src / "meshes" / kind).glob(f"*{ext}"))
        if not files:
            raise PandaModelError(f"no {ext} meshes in {src / 'meshes' / kind}; reinstall example-robot-data.")
        for f in files:
            conv(f, out / "meshes" / kind / (f.stem + ".obj"))
    for arm_only, name in ((False, "panda.urdf"), (True, "panda_arm.urdf")):
        (out / "urdf" / name).write_text(_rewrite_urdf(src / "urdf" / "panda.urdf", arm_only))
    files = {
        str(p.relative_to(out)): [p.stat().st_size, _sha256(p)]
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }
    (out / _MANIFEST).write_text(
        json.dumps({"source": str(src), "example_robot_data": _erd_version(), "converter": CONVERTER_VERSION, "files": files}, indent=1)
    )
