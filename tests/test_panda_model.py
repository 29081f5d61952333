"""The Panda converts from example-robot-data, offline, into a cache, and loads in Drake."""
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

from robot import panda
from robot.panda import (
    ARM_JOINTS,
    FINGER_JOINTS,
    Q_HOME,
    Q_LOWER,
    Q_UPPER,
    TCP_FRAME,
    TORQUE_LIMIT,
    V_LIMIT,
    PandaModelError,
    add_panda,
    panda_urdf_path,
)

_CONVERT = "from robot.panda import panda_urdf_path; print(panda_urdf_path())"


@pytest.fixture(scope="module")
def fresh_cache(tmp_path_factory):
    """A cache converted from scratch by two processes racing for the same folder."""
    root = tmp_path_factory.mktemp("cache")
    env = {**__import__("os").environ, "TPGP_CACHE_DIR": str(root)}
    repo = pathlib.Path(__file__).resolve().parents[1]
    procs = [
        subprocess.Popen([sys.executable, "-c", _CONVERT], cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
    paths = {pathlib.Path(o.strip()) for o, _ in outs}
    assert len(paths) == 1
    mp = pytest.MonkeyPatch()
    mp.setenv("TPGP_CACHE_DIR", str(root))
    panda._verified.clear()
    yield paths.pop()
    mp.undo()
    panda._verified.clear()


def test_conversion_writes_obj_with_normals_and_materials(fresh_cache):
    urdf = fresh_cache
    assert urdf == panda_urdf_path()
    folder = urdf.parents[1]
    leftovers = [p for p in folder.parent.iterdir() if p.name.startswith(".")]
    assert leftovers == [], "the losing worker's temporary folder was not removed"
    text = urdf.read_text()
    assert ".stl" not in text and ".dae" not in text and "package://" not in text
    for kind in ("collision", "visual"):
        objs = sorted((folder / "meshes" / kind).glob("*.obj"))
        assert len(objs) == 10
        for obj in objs:
            body = obj.read_text()
            assert "\nvn " in body and "\nf " in body
    mtl = (folder / "meshes" / "visual" / "link6.mtl").read_text()
    # link6 carries the red and green indicator faces and the blue light ring.
    assert mtl.count("newmtl") >= 4 and "Kd 1.0000 0.0000 0.0000" in mtl


def test_model_loads_with_limits_actuators_and_tcp(fresh_cache):
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(time_step=1e-3)
    instance = add_panda(plant)
    plant.Finalize()
    assert plant.GetModelInstanceName(instance) == "panda"
    assert plant.num_positions() == 9 and plant.num_actuators() == 9
    assert plant.num_constraints() == 0  # no mimic coupler: it would double the SAP step cost
    for i, name in enumerate(ARM_JOINTS):
        j = plant.GetJointByName(name)
        assert j.position_lower_limits()[0] == pytest.approx(Q_LOWER[i])
        assert j.position_upper_limits()[0] == pytest.approx(Q_UPPER[i])
        assert j.velocity_upper_limits()[0] == pytest.approx(V_LIMIT[i])
    actuators = [plant.get_joint_actuator(a) for a in plant.GetJointActuatorIndices(instance)]
    assert [a.joint().name() for a in actuators] == list(ARM_JOINTS) + list(FINGER_JOINTS)
    np.testing.assert_allclose([a.effort_limit() for a in actuators[:7]], TORQUE_LIMIT)
    assert all(a.default_rotor_inertia() > 0 for a in actuators[:7])
    assert np.all((Q_HOME > Q_LOWER) & (Q_HOME < Q_UPPER))
    plant.GetFrameByName(TCP_FRAME, instance)
    # The base is welded: the world sees no floating body.
    assert not plant.GetBodyByName("panda_link0").is_floating_base_body()


def test_arm_only_variant_has_seven_joints(fresh_cache):
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(time_step=0.0)
    add_panda(plant, arm_only=True)
    plant.Finalize()
    assert plant.num_positions() == 7 and plant.num_actuators() == 7


def test_finger_actuators_close_the_fingers_and_self_collisions_are_filtered(fresh_cache):
    from pydrake.all import AddMultibodyPlantSceneGraph, DiagramBuilder, Simulator

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    instance = add_panda(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    plant.SetPositions(pc, instance, np.r_[Q_HOME, 0.035, 0.005])
    plant.get_actuation_input_port(instance).FixValue(pc, np.r_[np.zeros(7), -10.0, -10.0])
    Simulator(diagram, context).AdvanceTo(0.3)
    q = plant.GetPositions(pc, instance)
    assert q[7] < 0.002 and q[8] < 0.002  # both fingers closed, touching each other's pads
    assert plant.get_contact_results_output_port().Eval(pc).num_point_pair_contacts() == 0


def _copy_cache(src_folder, dst_root):
    dst = dst_root / src_folder.name
    shutil.copytree(src_folder, dst)
    return dst


def test_corrupt_cached_mesh_raises_typed_error(fresh_cache, tmp_path, monkeypatch):
    folder = _copy_cache(fresh_cache.parents[1], tmp_path)
    monkeypatch.setenv("TPGP_CACHE_DIR", str(tmp_path))
    panda._verified.clear()
    obj = folder / "meshes" / "collision" / "link3.obj"
    obj.write_text(obj.read_text()[:1000])
    with pytest.raises(PandaModelError, match="link3.obj is corrupt.*rebuild=True"):
        panda_urdf_path()
    panda._verified.clear()


def test_missing_cached_urdf_raises_typed_error(fresh_cache, tmp_path, monkeypatch):
    folder = _copy_cache(fresh_cache.parents[1], tmp_path)
    monkeypatch.setenv("TPGP_CACHE_DIR", str(tmp_path))
    panda._verified.clear()
    (folder / "urdf" / "panda.urdf").unlink()
    with pytest.raises(PandaModelError, match="panda.urdf is missing"):
        panda_urdf_path()
    panda._verified.clear()


def test_broken_source_package_raises_typed_error_and_leaves_no_cache(tmp_path, monkeypatch):
    src = tmp_path / "panda_description"
    shutil.copytree(panda.example_robot_data_dir() / "urdf", src / "urdf")
    (src / "meshes" / "collision").mkdir(parents=True)  # the STL files are gone
    monkeypatch.setenv("TPGP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(panda, "example_robot_data_dir", lambda: src)
    panda._verified.clear()
    with pytest.raises(PandaModelError, match="no .stl meshes.*reinstall example-robot-data"):
        panda_urdf_path()
    assert list((tmp_path / "cache").iterdir()) == []
