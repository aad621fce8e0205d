"""The FCL collision world: distances against closed forms and trimesh, known contacts,
self-collision, the carried cube, the bounds the path check relies on, bad input, and FCL
failures reported with the pair they happened on."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from numpy.testing import assert_allclose
from scipy.spatial import ConvexHull

from models.franka.fk import JointChain
from models.franka.ik import solve_ik
from models.franka.meshes import NotConvexError, load_convex_mesh
from models.franka.path_check import FCLError
from models.franka.robot import READY_Q, full_configuration
from models.franka.world import FrankaWorld, WorldConfig, obstacle_geometry
from negfb_control.scene import Obstacle

DIST_TOL = 1e-6  # m: GJK/EPA on convex shapes against closed forms (we see ~1e-9 near contact)
DIST_RTOL = 2e-5  # libccd's GJK on a sphere (curved support) stops at ~1e-5 relative far away
SELF_COLLIDING_Q = np.array(
    [0.0, -0.785, 1.954, -3.028, 0.0, 1.571, 0.785]
)  # hand folded into link1


def _sphere(name, center, r):
    return Obstacle("sphere", np.asarray(center, dtype=float), radius=r, name=name)


def _box(name, center, size):
    return Obstacle(
        "box", np.asarray(center, dtype=float), size=np.asarray(size, dtype=float), name=name
    )


def test_collision_meshes_are_convex(panda):
    _, collision, _ = panda
    for g in collision.geometryObjects:
        if g.meshPath.endswith(".stl"):
            V, F = load_convex_mesh(g.meshPath, g.meshScale)
            assert trimesh.Trimesh(V, F).is_convex


def test_non_convex_mesh_is_rejected(tmp_path):
    a = trimesh.creation.box((1, 1, 1))
    b = trimesh.creation.box((1, 1, 1))
    b.apply_translation((0.9, 0.9, 0))
    path = tmp_path / "l.stl"
    trimesh.util.concatenate([a, b]).export(path)
    with pytest.raises(NotConvexError):
        load_convex_mesh(path)


def test_fcl_distances_against_closed_forms_and_trimesh(panda, rng):
    """Sphere obstacles: finger boxes against the closed-form box distance, meshes against
    the distance to the same hull computed by brute force over scipy's Qhull facets (an
    independent implementation)."""
    model, collision, _ = panda
    chain = JointChain(model)
    for _trial in range(5):
        q = full_configuration(model, READY_Q + rng.normal(0, 0.2, 7))
        X_J = chain.joint_poses(q[None])[0]
        centre = X_J[7, :3, 3] + rng.normal(0, 0.15, 3)
        r = 0.02
        world = FrankaWorld([_sphere("s", centre, r)], WorldConfig(self_collision=False), panda)
        check = world.check_configuration(q)
        for body in world.robot_bodies:
            X = X_J[body.joint] @ body.X_JB
            c_local = np.linalg.solve(X, np.r_[centre, 1.0])[:3]
            if body.geom_name.startswith(("panda_leftfinger", "panda_rightfinger")):
                half = np.abs(body.vertices).max(axis=0)
                qd = np.abs(c_local) - half
                expected = np.linalg.norm(np.maximum(qd, 0)) + min(qd.max(), 0) - r
            else:
                expected = _convex_distance(body.vertices, c_local) - r
            d, _ = world._exact(X_J, ("o", world.robot_bodies.index(body), 0))
            assert_allclose(d, expected, rtol=DIST_RTOL, atol=DIST_TOL)
        assert check.min_distance == pytest.approx(
            min(world._exact(X_J, ("o", i, 0))[0] for i in range(len(world.robot_bodies)))
        )


def _point_triangle_distance(p, a, b, c):
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    if all(np.dot(np.cross(v1 - v0, q - v0), n) >= 0 for v0, v1 in ((a, b), (b, c), (c, a))):
        return float(np.linalg.norm(p - q))
    best = np.inf
    for v0, v1 in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - v0, v1 - v0) / np.dot(v1 - v0, v1 - v0), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (v0 + t * (v1 - v0)))))
    return best


def _convex_distance(V, c):
    """Signed distance from point ``c`` to the convex hull of ``V``: Qhull's half-spaces
    inside, the nearest of the hull's triangles outside (brute force)."""
    hull = ConvexHull(V)
    plane = hull.equations[:, :3] @ c + hull.equations[:, 3]
    if plane.max() <= 0:
        return float(plane.max())
    return min(_point_triangle_distance(c, *V[f]) for f in hull.simplices)


def test_sphere_bounds_are_lower_bounds(franka_world, rng):
    """Where the broad phase's bound is positive it is below the exact distance (where it is
    not, the checker always asks FCL)."""
    w = franka_world
    Q = rng.uniform(w.model.lowerPositionLimit, w.model.upperPositionLimit, (30, 9))
    X = w.chain.joint_poses(Q)
    lb_obs, lb_self = w._lower_bounds(X)
    for c in range(len(Q)):
        for p in range(lb_obs.shape[1]):
            d, _ = w._exact(X[c], ("o", int(w._obs_a[p]), int(w._obs_o[p])))
            lb = lb_obs[c, p] - w._obs_shift[p]
            assert lb <= 0 or lb <= d + 1e-9
        for p in range(0, lb_self.shape[1], 3):
            d, _ = w._exact(X[c], ("s", int(w._self_a[p]), int(w._self_b[p])))
            assert lb_self[c, p] <= 0 or lb_self[c, p] <= d + 1e-9


def test_ready_is_free_and_a_posture_pushed_into_the_box_collides(franka_world, scene_task):
    scene, task = scene_task
    w = franka_world
    ready = w.check_configuration(READY_Q)
    assert not ready.in_collision and ready.min_distance > 0.05
    box = next(o for o in scene.obstacles if o.name == "box")
    ik = solve_ik(w.model, box.center + [0, 0, 0.05], task.R_WT, finger_opening=task.finger_opening)
    assert ik.success
    pushed = w.check_configuration(ik.q)
    assert pushed.in_collision
    assert any(other == "box" for _, other, _ in pushed.contacts)
    assert pushed.min_distance < 0


def test_cube_rests_on_the_table_but_cannot_go_into_it(franka_world, scene_task):
    _, task = scene_task
    w = franka_world
    at_pick = solve_ik(w.model, task.pick, task.R_WT, finger_opening=task.finger_opening)
    check = w.check_configuration(at_pick.q)
    assert not check.in_collision
    assert check.distances[("cube", "table")] == pytest.approx(0.0, abs=1e-4)
    into = solve_ik(
        w.model, task.pick - [0, 0, 0.01], task.R_WT, finger_opening=task.finger_opening
    )
    check = w.check_configuration(into.q)
    assert ("cube", "table") in {(a, b) for a, b, _ in check.contacts}


def test_self_collision(panda):
    world = FrankaWorld([], WorldConfig(), panda)
    check = world.check_configuration(SELF_COLLIDING_Q)
    assert check.in_collision and ("panda_link1", "panda_hand") in {
        (a, b) for a, b, _ in check.contacts
    }
    assert not world.check_configuration(READY_Q).in_collision
    path = np.linspace(READY_Q, SELF_COLLIDING_Q, 5)
    res = world.check_path(path)
    assert res.status == "self_collision" and res.first_contact.kind == "self"
    off = FrankaWorld([], WorldConfig(self_collision=False), panda)
    assert off.check_path(path).success


def test_displacement_bound_holds(franka_world, rng):
    """No vertex of any body (nor of the cube) moves farther than the bound along a segment."""
    w = franka_world
    lo, hi = w.model.lowerPositionLimit, w.model.upperPositionLimit
    for _ in range(20):
        qa = rng.uniform(lo, hi)
        qb = np.clip(qa + rng.normal(0, 0.3, 9), lo, hi)
        bound = w.displacement_bound(qa, qb)
        U = np.linspace(0, 1, 41)
        X = w.chain.joint_poses(qa + U[:, None] * (qb - qa))
        for bi, body in enumerate(w.bodies):
            Vh = np.c_[body.vertices, np.ones(len(body.vertices))]
            P = np.einsum("nij,vj->nvi", X[:, body.joint] @ body.X_JB, Vh)[..., :3]
            moved = np.linalg.norm(P - P[0], axis=2).max()
            assert moved <= bound[bi] + 1e-12


def test_unknown_obstacle_shape_is_a_clear_error(panda):
    cone = Obstacle("cone", np.zeros(3), radius=0.1, name="c")
    with pytest.raises(ValueError, match="unknown shape 'cone'"):
        obstacle_geometry(cone)
    with pytest.raises(ValueError, match="unknown shape"):
        FrankaWorld([cone], robot=panda)
    with pytest.raises(ValueError, match="3-D"):
        obstacle_geometry(Obstacle("sphere", np.zeros(2), radius=0.1, name="disk"))


def test_world_config_validated():
    with pytest.raises(ValueError):
        WorldConfig(max_displacement=0)
    with pytest.raises(ValueError):
        WorldConfig(resolution=1.0)


def test_cylinder_and_sphere_obstacles(panda):
    X_T = JointChain(panda[0]).frame_poses(full_configuration(panda[0], READY_Q)[None], ["tool"])[
        0, 0
    ]
    p = X_T[:3, 3]
    cyl = Obstacle("cylinder", p + [0, 0, -0.1], radius=0.05, height=0.3, name="post")
    sph = _sphere("ball", p + [0.3, 0, 0], 0.05)
    w = FrankaWorld([cyl, sph], WorldConfig(self_collision=False), panda)
    check = w.check_configuration(READY_Q)
    assert ("panda_leftfinger", "post") in {(a, b) for a, b, _ in check.contacts}
    assert check.distances[("panda_hand", "ball")] > 0


def test_broad_phase_sdf_matches_the_scene_closed_forms(rng):
    from models.franka.world import _sdf

    P = rng.uniform(-0.5, 0.5, (500, 3))
    for o in (
        _sphere("s", [0.1, 0, 0], 0.2),
        _box("b", [0, 0.1, 0], [0.2, 0.3, 0.1]),
        Obstacle("cylinder", np.array([0.0, 0.0, 0.1]), radius=0.15, height=0.2, name="c"),
    ):
        assert_allclose(_sdf(o, P), o.distance(P), atol=1e-12)


def _raise_like_a_cpp_exception(*args):
    raise RuntimeError("simulated failure inside FCL")  # what python-fcl raises for one


def test_an_fcl_failure_names_the_pair(franka_world, monkeypatch):
    """FCL raising, or giving a distance that is not finite, is an FCLError naming the pair."""
    import fcl

    monkeypatch.setattr(fcl, "distance", _raise_like_a_cpp_exception)
    with pytest.raises(
        FCLError, match=r"FCL failed on panda_link\d and \w+: RuntimeError: simulated failure"
    ):
        franka_world.check_configuration(READY_Q)
    monkeypatch.setattr(fcl, "distance", lambda *args: float("nan"))
    with pytest.raises(FCLError, match=r"FCL gave a distance of nan between panda_link\d and \w+"):
        franka_world.check_configuration(READY_Q)


def test_an_fcl_failure_while_building_names_the_geometry(panda, monkeypatch):
    import fcl

    monkeypatch.setattr(fcl, "Sphere", _raise_like_a_cpp_exception)
    with pytest.raises(
        FCLError, match="FCL failed to make the sphere 'ball': RuntimeError: simulated failure"
    ):
        FrankaWorld([_sphere("ball", [0.5, 0.0, 0.3], 0.05)], robot=panda)
