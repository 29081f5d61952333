"""Meshcat for the station: live on localhost, or recorded into one standalone HTML file.

    meshcat = start_meshcat()                       # binds localhost only, prints nothing
    station = build_station(scenario, config, meshcat=meshcat)
    draw_attractors(meshcat, plan.sequence)         # the attractor points, coloured by gripper
    with EpisodeRecording(station, fps=25) as rec:  # records every published frame
        execute(station, plan.sequence)
    rec.save("episode.html")                        # Meshcat's StaticHtml, no server needed

The station shows the scene's own colours and tag textures with the Panda as its
collision hulls by default (``visual_role="light"``): the hulls are a few hundred kB,
its visual meshes ~30 MB, and a standalone HTML embeds every mesh it shows.
`frame_workspace` points the camera at the table and shelf and hides the grid;
`draw_triad`, `draw_tube` and `draw_path` draw what `tpgp inspect` shows.
"""

from __future__ import annotations

import pathlib

import numpy as np

__all__ = ["VisualizationError", "start_meshcat", "frame_workspace", "draw_attractors", "draw_goal", "draw_triad",
           "draw_path", "draw_tube", "draw_points", "EpisodeRecording"]

# Where the camera looks from and at (world = the Panda's base): the table, carton and shelf fill the view.
WORKSPACE_EYE = (1.30, -0.80, 0.72)
WORKSPACE_TARGET = (0.42, 0.18, 0.12)

ATTRACTOR_PATH = "/attractors"
_OPEN_RGBA = (0.1, 0.8, 0.2, 1.0)
_CLOSED_RGBA = (0.9, 0.15, 0.1, 1.0)


class VisualizationError(RuntimeError):
    """Meshcat could not be started or a recording could not be written."""


def start_meshcat(port: int | None = None):
    """A Drake Meshcat server bound to localhost (never all interfaces)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = int(port)
    try:
        return Meshcat(params)
    except RuntimeError as e:
        raise VisualizationError(f"Meshcat could not start on localhost{'' if port is None else f':{port}'}: {e}") from e


def frame_workspace(meshcat, eye=WORKSPACE_EYE, target=WORKSPACE_TARGET) -> None:
    """Point Meshcat's camera from ``eye`` at ``target`` (world, m) and hide the grid and axes."""
    meshcat.SetCameraPose(np.asarray(eye, float), np.asarray(target, float))
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)


def _rgba(rgb, alpha: float = 1.0):
    from pydrake.geometry import Rgba

    return Rgba(*(float(c) for c in rgb[:3]), float(alpha))


def draw_triad(meshcat, path: str, X_WF, length: float = 0.1, radius: float = 0.004, label: str | None = None,
               label_rgb=(0.1, 0.1, 0.1), opacity: float = 1.0, facing=WORKSPACE_EYE) -> None:
    """A frame as three cylinders (x red, y green, z blue) at ``X_WF`` (``path/axes``), with an optional
    text label above its origin (``path/label``) turned towards the point ``facing``."""
    from pydrake.geometry import Cylinder
    from pydrake.math import RigidTransform, RotationMatrix

    X_WF = X_WF if isinstance(X_WF, RigidTransform) else RigidTransform(X_WF)
    meshcat.SetTransform(f"{path}/axes", X_WF)
    axes = (("x", RotationMatrix.MakeYRotation(np.pi / 2), [length / 2, 0, 0], (0.9, 0.1, 0.1)),
            ("y", RotationMatrix.MakeXRotation(np.pi / 2), [0, length / 2, 0], (0.1, 0.75, 0.1)),
            ("z", RotationMatrix(), [0, 0, length / 2], (0.1, 0.2, 0.9)))
    for name, R, p, rgb in axes:
        meshcat.SetObject(f"{path}/axes/{name}", Cylinder(radius, length), _rgba(rgb, opacity))
        meshcat.SetTransform(f"{path}/axes/{name}", RigidTransform(R, p))
    if label:
        from pydrake.geometry import Mesh

        p_label = X_WF.translation() + [0.0, 0.0, length + 0.03]
        d = np.asarray(facing, float)[:2] - p_label[:2]
        yaw = np.arctan2(d[1], d[0]) + np.pi / 2  # the quad faces -y of its frame
        meshcat.SetObject(f"{path}/label", Mesh(str(_label_mesh(label, label_rgb))))
        meshcat.SetTransform(f"{path}/label", RigidTransform(RotationMatrix.MakeZRotation(yaw), p_label))


def _label_mesh(text: str, rgb) -> pathlib.Path:
    """A quad facing -y of its frame, textured with ``text``: an embedded glTF, cached by text and colour."""
    import base64
    import hashlib
    import io
    import json

    from robot.panda import panda_cache_dir

    key = hashlib.sha1(f"{text}|{tuple(round(float(c), 3) for c in rgb)}".encode()).hexdigest()[:12]
    folder = panda_cache_dir().parent / "labels"
    path = folder / f"label_{key}.gltf"
    if path.is_file():
        return path
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w_px, h_px = 40 * max(3, len(text)), 80
    fig = plt.figure(figsize=(w_px / 100, h_px / 100), dpi=100)
    fig.patch.set_facecolor((1, 1, 1, 0.9))
    fig.text(0.5, 0.5, text, ha="center", va="center", fontsize=36, color=tuple(rgb), weight="bold")
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    plt.close(fig)
    h = 0.04
    w = h * w_px / h_px
    # glTF is y-up; Drake turns it z-up (+x, -z_gltf -> +y), so the quad lies in the glTF x-y plane
    pos = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = pos.tobytes() + uv.tobytes() + idx.tobytes()
    b64 = lambda data: base64.b64encode(data).decode()
    gltf = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0,
                                                "roughnessFactor": 1.0}, "doubleSided": True}],
        "textures": [{"source": 0}], "images": [{"uri": "data:image/png;base64," + b64(png.getvalue())}],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + b64(blob)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 32},
                        {"buffer": 0, "byteOffset": 80, "byteLength": 12}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": pos.min(0).tolist(),
             "max": pos.max(0).tolist()},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}],
    }
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(gltf))
    return path


def draw_path(meshcat, path: str, P, rgb, width: float = 2.0, opacity: float = 1.0) -> None:
    """A polyline through the points ``P`` (N, 3)."""
    P = np.asarray(P, float)
    if len(P) > 1:
        meshcat.SetLine(path, np.ascontiguousarray(P.T), width, _rgba(rgb, opacity))


def draw_points(meshcat, path: str, P, rgb, point_size: float = 0.008) -> None:
    """Points ``P`` (N, 3), each in its own colour ``rgb`` (N, 3) in [0, 1]."""
    from pydrake.perception import BaseField, Fields, PointCloud

    P = np.asarray(P, float)
    cloud = PointCloud(len(P), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = P.T
    cloud.mutable_rgbs()[:] = np.clip(np.round(255 * np.asarray(rgb, float)), 0, 255).astype(np.uint8).T
    meshcat.SetObject(path, cloud, point_size)


def draw_tube(meshcat, path: str, P, radius, rgb, opacity: float = 0.25, sides: int = 12) -> None:
    """A tube along ``P`` (N, 3) whose radius at each point is ``radius`` (N,): e.g. 2 std of a rollout."""
    P = np.asarray(P, float)
    r = np.broadcast_to(np.asarray(radius, float), (len(P),))
    if len(P) < 2:
        return
    tangent = np.gradient(P, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(norm > 1e-12, tangent / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])
    # a normal that turns smoothly along the path (parallel transport of the first one)
    normals = np.empty_like(P)
    seed = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = np.cross(tangent[0], seed)
    for k in range(len(P)):
        n = n - tangent[k] * (n @ tangent[k])
        if np.linalg.norm(n) < 1e-9:
            n = np.cross(tangent[k], seed)
        n = n / np.linalg.norm(n)
        normals[k] = n
    binormals = np.cross(tangent, normals)
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(a)[None, :, None] * normals[:, None] + np.sin(a)[None, :, None] * binormals[:, None]
    V = (P[:, None] + r[:, None, None] * ring).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(P) - 1), np.arange(sides), indexing="ij")
    v00, v01 = i * sides + j, i * sides + (j + 1) % sides
    v10, v11 = v00 + sides, v01 + sides
    F = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    meshcat.SetTriangleMesh(path, np.asfortranarray(V.T), np.asfortranarray(F.T.astype(np.int32)), _rgba(rgb, opacity))


def draw_attractors(meshcat, sequence, path: str = ATTRACTOR_PATH, point_size: float = 0.008, line: bool = True) -> None:
    """Draw the attractor positions as points: green while the gripper is open, red while closed."""
    P = np.asarray(sequence.positions, dtype=float)
    closed = np.asarray(sequence.gripper) < 0.02
    meshcat.Delete(path)
    for name, mask, rgba in (("open", ~closed, _OPEN_RGBA), ("closed", closed, _CLOSED_RGBA)):
        if mask.any():
            draw_points(meshcat, f"{path}/{name}", P[mask], np.tile(rgba[:3], (int(mask.sum()), 1)), point_size)
    if line:
        draw_path(meshcat, f"{path}/path", P, (0.2, 0.2, 0.9), width=1.0, opacity=0.6)


def draw_goal(meshcat, station, path: str = "/goal", radius: float = 0.05) -> None:
    """Draw the goal as a green disc (the goal marker is visual-only, so the collision view lacks it)."""
    from pydrake.geometry import Cylinder, Rgba
    from pydrake.math import RigidTransform

    X_WG = station.X_WGoal()
    meshcat.SetObject(path, Cylinder(radius, 0.002), Rgba(0.1, 0.75, 0.2, 0.8))
    meshcat.SetTransform(path, X_WG @ RigidTransform([0.0, 0.0, 0.001]))


class EpisodeRecording:
    """Record the station's Meshcat visualizer while the block runs; `save` writes a standalone HTML.

    The recording keeps one frame per visualizer publish (``build_station(visual_rate=...)``,
    30 Hz by default); record at that rate, and lower both to keep files small.
    """

    def __init__(self, station, fps: float = 25.0, silent: bool = False):
        if station.visualizer is None or station.meshcat is None:
            raise VisualizationError("the station has no Meshcat visualizer; build it with build_station(..., meshcat=...)")
        if not (np.isfinite(fps) and 1.0 <= fps <= 120.0):
            raise VisualizationError(f"fps must be in [1, 120], got {fps}")
        self.station = station
        self.fps = float(fps)
        # silent: only record, do not also update a live viewer while simulating.
        self.silent = bool(silent)
        self._recording = None

    def __enter__(self):
        meshcat = self.station.meshcat
        # The recording's frame rate; the visualizer adds a frame at each of its publishes.
        self._recording = meshcat.StartRecording(frames_per_second=self.fps, set_visualizations_while_recording=not self.silent)
        return self

    def __exit__(self, *exc):
        self.station.meshcat.StopRecording()
        return False

    def publish(self) -> None:
        """Make the recording the viewer's animation (play it back in the browser)."""
        self.station.meshcat.PublishRecording()

    def save(self, path) -> pathlib.Path:
        """Write the recorded episode as one self-contained HTML file; returns its path."""
        path = pathlib.Path(path)
        self.publish()
        html = self.station.meshcat.StaticHtml()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(html)
        except OSError as e:
            raise VisualizationError(f"could not write the recording to {path}: {e}") from e
        return path
