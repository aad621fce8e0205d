"""The Drake-ready Panda URDF: cached OBJ collision meshes that are the FCL world's hulls,
parsed by pydrake with the same link poses as Pinocchio and the same self-collision pairs."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import trimesh
from numpy.testing import assert_allclose

from models.franka.drake_urdf import drake_ready_urdf
from models.franka.meshes import load_convex_mesh
from models.franka.robot import find_panda_files, load_panda

POSE_TOL = 1e-12  # m: the same kinematic tree evaluated by two libraries


@pytest.fixture(scope="module")
def drake_urdf(tmp_path_factory):
    return drake_ready_urdf(tmp_path_factory.mktemp("cache"))


def test_cache_layout_and_reuse(drake_urdf):
    assert drake_urdf.is_file() and drake_urdf.name == "panda.urdf"
    root = drake_urdf.parent.parent
    objs = sorted((root / "meshes" / "collision").glob("*.obj"))
    assert len(objs) == 9  # link0..7 and the hand; the fingers' collision shapes are boxes
    assert len(list((root / "meshes" / "visual").glob("*.dae"))) == 10
    mtime = drake_urdf.stat().st_mtime_ns
    again = drake_ready_urdf(root.parent.parent)
    assert again == drake_urdf and again.stat().st_mtime_ns == mtime  # not rebuilt
    text = drake_urdf.read_text()
    assert ".stl" not in text and "declare_convex" in text and "transmission" in text


def test_obj_meshes_are_the_fcl_hulls(drake_urdf):
    files = find_panda_files()
    root = drake_urdf.parent.parent
    for stl in sorted(files.collision_mesh_dir.glob("*.stl")):
        if stl.stem == "finger":  # not used by the URDF's collision elements
            continue
        V, _ = load_convex_mesh(stl)
        obj = trimesh.load(
            root / "meshes" / "collision" / (stl.stem + ".obj"), force="mesh", process=False
        )
        a = np.unique(np.round(V, 9), axis=0)
        b = np.unique(np.round(np.asarray(obj.vertices), 9), axis=0)
        assert_allclose(a, b, atol=1e-9)


@pytest.mark.drake
def test_drake_parses_it_with_pinocchio_link_poses(drake_urdf, rng):
    import pinocchio as pin
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(drake_urdf))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(context)

    model, collision, _ = load_panda()
    data = model.createData()
    assert plant.num_positions() == model.nq
    starts = [
        plant.GetJointByName(model.names[j]).position_start() for j in range(1, model.njoints)
    ]
    efforts = sorted(
        plant.get_joint_actuator(i).effort_limit() for i in plant.GetJointActuatorIndices()
    )
    assert_allclose(efforts, sorted(model.effortLimit))
    links = [f"panda_link{i}" for i in range(8)] + [
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
        "panda_hand_tcp",
    ]
    for q in rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(20, model.nq)):
        qd = np.zeros(plant.num_positions())
        qd[starts] = q
        plant.SetPositions(pctx, qd)
        pin.framesForwardKinematics(model, data, q)
        for name in links:
            X_d = plant.GetFrameByName(name).CalcPoseInWorld(pctx).GetAsMatrix4()
            assert_allclose(X_d, data.oMf[model.getFrameId(name)].homogeneous, atol=POSE_TOL)

    # collision geometry: 17 shapes and the same 44 self-collision pairs as the FCL world
    inspector = scene_graph.model_inspector()

    def link(gid):
        return plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).name()

    proximity = [
        g for g in inspector.GetAllGeometryIds() if inspector.GetProximityProperties(g) is not None
    ]
    assert len(proximity) == len(collision.geometryObjects)
    drake_pairs = Counter(
        tuple(sorted((link(a), link(b)))) for a, b in inspector.GetCollisionCandidates()
    )
    pin_pairs = Counter(
        tuple(
            sorted(
                (
                    model.frames[collision.geometryObjects[p.first].parentFrame].name,
                    model.frames[collision.geometryObjects[p.second].parentFrame].name,
                )
            )
        )
        for p in collision.collisionPairs
    )
    assert drake_pairs == pin_pairs
