"""Meshcat for the station: live on localhost, or recorded into one standalone HTML file.

    meshcat = start_meshcat()                       # binds localhost only, prints nothing
    station = build_station(scenario, config, meshcat=meshcat)
    draw_attractors(meshcat, plan.sequence)         # the attractor points, coloured by gripper
    with EpisodeRecording(station, fps=25) as rec:  # records every published frame
        execute(station, plan.sequence)
    rec.save("episode.html")                        # Meshcat's StaticHtml, no server needed

The station draws collision geometry by default (``visual_role="proximity"``):
the Panda's collision hulls are a few hundred kB, its visual meshes ~30 MB,
and a standalone HTML embeds every mesh it shows.
"""

from __future__ import annotations

import pathlib

import numpy as np

__all__ = ["VisualizationError", "start_meshcat", "draw_attractors", "draw_goal", "EpisodeRecording"]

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


def draw_attractors(meshcat, sequence, path: str = ATTRACTOR_PATH, point_size: float = 0.008, line: bool = True) -> None:
    """Draw the attractor positions as points: green while the gripper is open, red while closed."""
    from pydrake.geometry import Rgba
    from pydrake.perception import BaseField, Fields, PointCloud

    P = np.asarray(sequence.positions, dtype=float)
    closed = np.asarray(sequence.gripper) < 0.02
    meshcat.Delete(path)
    for name, mask, rgba in (("open", ~closed, _OPEN_RGBA), ("closed", closed, _CLOSED_RGBA)):
        if not mask.any():
            continue
        cloud = PointCloud(int(mask.sum()), Fields(BaseField.kXYZs))
        cloud.mutable_xyzs()[:] = P[mask].T
        meshcat.SetObject(f"{path}/{name}", cloud, point_size, Rgba(*rgba))
    if line and len(P) > 1:
        meshcat.SetLine(f"{path}/path", P.T, 1.0, Rgba(0.2, 0.2, 0.9, 0.6))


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
