"""The scene's model files load offline and have the geometry the rest of the project relies on."""

import pathlib

import numpy as np
import pytest

import models
from robot import scenario as sc

SCENE = models.MODELS_DIR / "scene"


def _plant_with(directives):
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    sc.add_scene(plant, directives)
    plant.Finalize()
    return plant, plant.CreateDefaultContext(), scene_graph


def test_no_file_fetches_at_run_time():
    # Drake's on-demand model package downloads at run time, which fails offline.
    fetched = "drake" + "_models"
    for f in [*SCENE.iterdir(), *(models.MODELS_DIR / "scenarios").iterdir(), *(models.MODELS_DIR / "tags").iterdir()]:
        if f.suffix in (".sdf", ".yaml", ".xml", ".urdf", ".mtl", ".obj"):
            assert fetched not in f.read_text(), f"{f} references Drake's downloaded model package"


@pytest.mark.parametrize("name", ["floor", "table", "shelf", "milk_carton", "goal_marker"])
def test_each_sdf_parses(name):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.001)
    (instance,) = Parser(plant).AddModels(str(SCENE / f"{name}.sdf"))
    assert plant.GetModelInstanceName(instance) == {"goal_marker": "goal"}.get(name, name)


def test_scene_instances_and_carton_geometry():
    plant, ctx, scene_graph = _plant_with(sc.configured_directives(sc.Scenario(directives=_scene_directives())))
    for name in ("floor", "table", "shelf", "goal", "milk_carton"):
        assert plant.HasModelInstanceNamed(name), name
    carton = plant.GetBodyByName("carton", plant.GetModelInstanceByName("milk_carton"))
    assert 0.5 <= carton.default_mass() <= 1.0
    assert carton.default_mass() == pytest.approx(sc.CARTON_MASS)
    assert carton.is_floating_base_body()
    # Its box collision has the advertised size.
    from pydrake.geometry import Box

    inspector = scene_graph.model_inspector()
    shapes = [inspector.GetShape(g) for g in plant.GetCollisionGeometriesForBody(carton)]
    sizes = [np.array([s.width(), s.depth(), s.height()]) for s in shapes if isinstance(s, Box)]
    assert len(sizes) == 1 and np.allclose(sizes[0], sc.CARTON_SIZE)
    # The goal marker sits on the top board's surface, and both boards are below reach (z < 0.5 m).
    X_WG = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("goal_marker"))
    X_WB = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName("top_board_surface"))
    assert X_WG.translation()[2] == pytest.approx(X_WB.translation()[2])
    assert 0.0 < X_WB.translation()[2] < 0.5
    lower = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName("lower_board_surface"))
    assert lower.translation()[2] < X_WB.translation()[2] - sc.CARTON_SIZE[2]


def _scene_directives():
    from pydrake.multibody.parsing import LoadModelDirectives

    return list(LoadModelDirectives(str(SCENE / "reshelving.dmd.yaml")).directives)


def test_carton_rests_upright_on_the_table():
    """Point contact on the corner spheres holds the carton still: after 1 s it has not moved or tilted."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.multibody.plant import AddMultibodyPlant

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(sc.Scenario().plant_config, builder)
    sc.add_scene(plant, sc.configured_directives(sc.Scenario(directives=_scene_directives())))
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    body = plant.GetBodyByName("carton")
    p0 = plant.EvalBodyPoseInWorld(ctx, body).translation().copy()
    sim.AdvanceTo(1.0)
    X = plant.EvalBodyPoseInWorld(ctx, body)
    assert np.linalg.norm(X.translation() - p0) < 1e-3
    assert X.rotation().matrix()[2, 2] > np.cos(np.radians(0.5))


def test_corrupt_model_file_gives_clear_error(tmp_path):
    bad = tmp_path / "carton.sdf"
    bad.write_text((SCENE / "milk_carton.sdf").read_text()[:400])  # truncated XML
    from pydrake.multibody.parsing import AddModel, ModelDirective

    d = ModelDirective(add_model=AddModel(name="milk_carton", file=f"file://{bad}"))
    from pydrake.multibody.plant import MultibodyPlant

    with pytest.raises(sc.ScenarioError, match="could not be loaded"):
        sc.add_scene(MultibodyPlant(0.001), [d])


def test_missing_directive_file_gives_clear_error():
    from pydrake.multibody.parsing import AddDirectives, ModelDirective

    scen = sc.Scenario(directives=[ModelDirective(add_directives=AddDirectives(file="package://tpgp_models/scene/nope.dmd.yaml"))])
    with pytest.raises(sc.ScenarioError, match="directives could not be loaded"):
        sc.configured_directives(scen)
