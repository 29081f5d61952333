"""A small render rig: a plant + scene graph + RgbdSensors built from model directives.

Used by the perception tests and benchmarks/perception.py to render the scene in
a given configuration and to read the plant's ground-truth poses. It simulates
nothing; the robot's station (robot/station.py) renders the same cameras the
same way through `ApplyCameraConfig`.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator  # noqa: F401  (keeps pydrake.systems loaded)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ApplyCameraConfig

from models import PACKAGE_XML

from perception.cameras import CameraView, camera_views
from perception.errors import PerceptionError


class RenderRig:
    """Plant, scene graph and cameras from directives; renders on demand.

    Args:
        directives: a list of ModelDirective (e.g. robot.scenario.configured_directives(...)).
        camera_configs: CameraConfigs of world-fixed cameras.
        panda_q: if given, the Panda (robot.panda.add_panda, base at the world origin) is
            added and posed at these 7 arm joint positions, so its occlusion shows.
        meshcat: optional Meshcat to show the scene in (illustration role).
    """

    def __init__(self, directives, camera_configs, *, panda_q=None, meshcat=None):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        parser = Parser(plant)
        parser.package_map().AddPackageXml(str(PACKAGE_XML))
        d = ModelDirectives()
        d.directives = list(directives)
        ProcessModelDirectives(d, plant, parser)
        self._panda = None
        if panda_q is not None:
            from .panda import add_panda
            self._panda = add_panda(plant, parser, arm_only=True)
        plant.Finalize()
        self.camera_configs = list(camera_configs)
        for config in self.camera_configs:
            ApplyCameraConfig(config=config, builder=builder, plant=plant, scene_graph=scene_graph)
        if meshcat is not None:
            from pydrake.geometry import MeshcatVisualizer
            MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        if panda_q is not None:
            q = np.asarray(panda_q, float)
            if q.shape != (7,):
                raise PerceptionError(f"panda_q has shape {q.shape}; it needs the 7 arm joint positions")
            plant.SetPositions(self.plant_context, self._panda, q)
        self.views: dict[str, CameraView] = camera_views(self.camera_configs)
        self._ports = {}
        for config in self.camera_configs:
            sensor = self.diagram.GetSubsystemByName(f"rgbd_sensor_{config.name}")
            self._ports[config.name] = sensor.color_image_output_port()
        self._sensors = {c.name: self.diagram.GetSubsystemByName(f"rgbd_sensor_{c.name}")
                         for c in self.camera_configs}
        self.last_render_ms: dict[str, float] = {}

    def body_pose(self, body_name: str) -> RigidTransform:
        """Ground truth X_WB of a body (by name, unique in the plant)."""
        body = self.plant.GetBodyByName(body_name)
        return self.plant.EvalBodyPoseInWorld(self.plant_context, body)

    def set_free_body_pose(self, body_name: str, X_WB: RigidTransform) -> None:
        self.plant.SetFreeBodyPose(self.plant_context, self.plant.GetBodyByName(body_name), X_WB)

    def render(self, cameras=None) -> dict[str, np.ndarray]:
        """{camera name: (h, w, 4) uint8 RGBA image} in the current context."""
        images = {}
        for name in cameras or self._ports:
            sensor = self._sensors[name]
            t0 = time.perf_counter()
            image = self._ports[name].Eval(sensor.GetMyContextFromRoot(self.context))
            self.last_render_ms[name] = 1e3 * (time.perf_counter() - t0)
            images[name] = np.array(image.data, copy=True)
        return images

    def publish(self) -> None:
        """Send the current poses to Meshcat (if the rig has one)."""
        self.diagram.ForcedPublish(self.context)
