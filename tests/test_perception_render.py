"""Perception on Drake-rendered images of the re-shelving scene, against the plant's ground truth."""

import base64
import re

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives

from perception import tags
from perception.cameras import camera_config, default_camera_configs, look_at
from perception.detect import RENDER_PIXEL_OFFSET
from perception.errors import TagNotFoundError
from perception.frames import estimate_frames
from robot.render import RenderRig
from robot.scenario import configured_directives, load_scenario, sample_configuration

BODY = {"carton": "carton", "goal": "goal_marker"}


def directives_yaml(text):
    return list(yaml_load_typed(schema=ModelDirectives, data=text).directives)


def box_sdf(tmp_path, name, size, rgba="1 1 1 1"):
    path = tmp_path / f"{name}.sdf"
    path.write_text(f"""<?xml version="1.0"?><sdf version="1.7"><model name="{name}"><link name="{name}">
<visual name="v"><geometry><box><size>{size}</size></box></geometry>
<material><diffuse>{rgba}</diffuse></material></visual></link></model></sdf>""")
    return path


@pytest.fixture(scope="module")
def scene():
    """One sampled configuration of the real scene, the Panda at home, all default cameras."""
    scenario = load_scenario()
    config = sample_configuration(11, scenario)
    rig = RenderRig(configured_directives(scenario, config), default_camera_configs(), panda_q=scenario.q0)
    return rig, rig.render()


def test_render_engine_half_pixel_offset(tmp_path):
    # A white box edge placed at u = 20 + frac (CameraInfo coordinates): pixel 20 is lit iff
    # the renderer samples it left of the edge. RenderEngineVtk samples pixel i at i + 0.5.
    path = box_sdf(tmp_path, "wall", "0.01 1 1")
    config = camera_config("c", look_at((0, 0, 0), (1, 0, 0)), width=64, height=48, fov_y_deg=40)
    lit = {}
    for frac in (0.4, 0.6):
        from perception.cameras import camera_view
        K = camera_view(config).K
        z = 2.0 - 0.005
        y_left = -(20 + frac - K[0, 2]) * z / K[0, 0]        # camera x = -world y
        rig = RenderRig(directives_yaml(f"""directives:
- add_model: {{name: wall, file: "file://{path}"}}
- add_weld: {{parent: world, child: wall::wall, X_PC: {{translation: [2.0, {y_left - 0.5}, 0.0]}}}}
"""), [config])
        row = rig.render()["c"][24, :, 0].astype(int)
        lit[frac] = row[20] == row[30]
    # lit at 20.4 and not at 20.6: the renderer's pixel 20 samples x = 20.5 = 20 - RENDER_PIXEL_OFFSET
    assert lit == {0.4: True, 0.6: False}
    assert RENDER_PIXEL_OFFSET == -0.5


def test_tag_models_weld_onto_the_scene_with_negligible_mass():
    from pydrake.multibody.parsing import Parser, ProcessModelDirectives
    from pydrake.multibody.plant import MultibodyPlant
    from models import PACKAGE_XML
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    d = ModelDirectives()
    d.directives = configured_directives(load_scenario(), sample_configuration(0))
    ProcessModelDirectives(d, plant, parser)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    for model, parent in (("carton_tags", "carton"), ("goal_tags", "goal_marker")):
        body = plant.GetBodyByName(model)
        X = plant.CalcRelativeTransform(ctx, plant.GetBodyByName(parent).body_frame(), body.body_frame())
        assert np.allclose(X.GetAsMatrix4(), np.eye(4))
        assert body.default_mass() <= 1e-6


def test_frames_match_ground_truth(scene):
    rig, images = scene
    frames, detections = estimate_frames(images, rig.views)
    for name, frame in zip(("carton", "goal"), frames):
        X = rig.body_pose(BODY[name])
        assert np.linalg.norm(frame.origin - X.translation()) < 2e-3, name
        R_err = frame.rotation.T @ X.rotation().matrix()
        assert np.degrees(np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1))) < 0.5, name
    seen = {(d.camera, d.tag_id) for d in detections}
    assert any(c != "camera_shelf" and i in (0, 1, 2, 3) for c, i in seen), "no side tag on the carton seen"
    # each tag's own pose, against the plant's pose of the body it is welded to
    by_id = tags.check_layout(tags.TAG_LAYOUT)
    for d in detections:
        spec = by_id[d.tag_id]
        X_WT = rig.body_pose(BODY[spec.object_name]) @ spec.X_OT
        assert np.linalg.norm(d.X_WT.translation() - X_WT.translation()) < 0.02, (d.camera, d.tag_id)
        angle = X_WT.rotation().InvertAndCompose(d.X_WT.rotation()).ToAngleAxis().angle()
        assert np.degrees(angle) < 5.0, (d.camera, d.tag_id)
        assert d.reprojection_px < 1.0


def test_panda_at_home_leaves_both_objects_in_view(scene):
    rig, images = scene
    _, detections = estimate_frames(images, rig.views)
    cameras_per_object = {o: {d.camera for d in detections if by_object(d.tag_id) == o} for o in ("carton", "goal")}
    assert cameras_per_object["carton"] >= {"camera_front", "camera_side"}
    assert cameras_per_object["goal"] >= {"camera_shelf", "camera_shelf_back"}


def by_object(tag_id):
    return tags.check_layout(tags.TAG_LAYOUT)[tag_id].object_name


def test_occluded_goal_tag_raises_tag_not_found(tmp_path):
    scenario = load_scenario()
    lid = box_sdf(tmp_path, "lid", "0.25 0.25 0.01", "0.3 0.3 0.3 1")
    extra = directives_yaml(f"""directives:
- add_model: {{name: lid, file: "file://{lid}"}}
- add_weld: {{parent: goal::goal_marker, child: lid::lid, X_PC: {{translation: [0, 0, 0.12]}}}}
""")
    rig = RenderRig(configured_directives(scenario, sample_configuration(11, scenario), extra=extra),
                    default_camera_configs())
    images = rig.render()
    (carton,), _ = estimate_frames(images, rig.views, objects=("carton",))    # the carton is still seen
    with pytest.raises(TagNotFoundError) as info:
        estimate_frames(images, rig.views)
    assert info.value.object_name == "goal"
    assert info.value.tag_ids == tuple(s.tag_id for s in tags.GOAL_TAGS)
    assert set(info.value.cameras) == {c.name for c in default_camera_configs()}


def test_meshcat_receives_the_textured_decals():
    from pydrake.geometry import Meshcat, MeshcatParams
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    scenario = load_scenario()
    rig = RenderRig(configured_directives(scenario, sample_configuration(0, scenario)), [], meshcat=meshcat)
    rig.publish()
    html = meshcat.StaticHtml()
    blobs = re.findall(r"base64,([A-Za-z0-9+/=]+)", html)
    raw = b"".join(base64.b64decode(b + "=" * (-len(b) % 4)) for b in blobs)
    for spec in tags.TAG_LAYOUT:
        assert f"tag36h11_{spec.tag_id:05d}.png".encode() in raw, spec.tag_id
    assert b"map_Kd" in raw


def test_task_frames_match_the_scenarios_ground_truth_frames(scene):
    from perception.frames import estimate_task_frames
    from robot.scenario import task_frames
    rig, images = scene
    estimated, _ = estimate_task_frames(images, rig.views)
    truth = task_frames(rig.plant, rig.plant_context)
    assert len(estimated) == len(truth) == 3
    for e, t in zip(estimated, truth):
        assert np.linalg.norm(e.origin - t.origin) < 2e-3
        assert np.abs(e.rotation - t.rotation).max() < 5e-3


def test_station_cameras_give_the_stations_task_frames():
    """The robot's station renders perception's cameras; frames match its ground truth."""
    from perception.cameras import camera_views, capture_images
    from perception.frames import estimate_task_frames
    from robot.station import build_station
    scenario = load_scenario()
    configs = default_camera_configs()
    station = build_station(scenario, sample_configuration(4, scenario), camera_configs=configs)
    estimated, _ = estimate_task_frames(capture_images(station), camera_views(configs))
    for e, t in zip(estimated, station.task_frames()):
        assert np.linalg.norm(e.origin - t.origin) < 2e-3
        assert np.abs(e.rotation - t.rotation).max() < 5e-3


def test_decals_lie_outside_every_visual_of_their_body():
    """No decal is buried in (or z-fights with) the carton's or the goal marker's own visuals."""
    from pydrake.geometry import Box, Cylinder, Role
    from pydrake.multibody.parsing import Parser, ProcessModelDirectives
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    from models import PACKAGE_XML
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(PACKAGE_XML))
    d = ModelDirectives()
    d.directives = configured_directives(load_scenario())
    ProcessModelDirectives(d, plant, parser)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for spec in tags.TAG_LAYOUT:
        body = plant.GetBodyByName(BODY[spec.object_name])
        normal = spec.X_OT.rotation().matrix()[:, 2]
        reach = 0.0          # how far the body's visuals reach along the decal's normal
        for g in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()), Role.kIllustration):
            shape, X_BG = inspector.GetShape(g), inspector.GetPoseInFrame(g)
            if isinstance(shape, Box):
                half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            elif isinstance(shape, Cylinder):
                half = np.array([shape.radius(), shape.radius(), shape.length() / 2])
            else:
                continue
            n_G = X_BG.rotation().matrix().T @ normal
            reach = max(reach, float(normal @ X_BG.translation() + np.abs(n_G) @ half))
        assert normal @ spec.X_OT.translation() >= reach + 0.5e-3, spec.tag_id
        if spec.object_name == "carton":
            from robot.scenario import CARTON_SIZE
            assert tuple(tags.CARTON_SIZE) == tuple(CARTON_SIZE)
