"""SceneQuery (Drake signed distances) against the numpy fast path; gripper collision check."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.part import Part
from uamp_drake.scene_query import (
    Environment,
    EnvironmentBox,
    SceneQuery,
    box_vertex_signed_distance,
    gripper_pad_boxes,
    slab_pieces,
)


@pytest.fixture(scope="module")
def box_part() -> Part:
    return Part.from_mesh(trimesh.creation.box((0.06, 0.04, 0.02)), units="m", name="box")


@pytest.fixture(scope="module")
def scene(box_part):
    env = Environment((
        EnvironmentBox.axis_aligned("ground", (2, 2, 2), (0, 0, -1.0)),
        EnvironmentBox.axis_aligned("obstacle", (0.1, 0.1, 0.1), (0.3, 0.0, 0.05)),
    ))
    return SceneQuery(box_part, env, pad_boxes=gripper_pad_boxes(0.04))


def test_box_signed_distance_exact():
    b = EnvironmentBox.axis_aligned("b", (2, 2, 2), (0, 0, -1))
    assert b.top_z == pytest.approx(0.0)
    np.testing.assert_allclose(b.signed_distance(np.array([[0, 0, 0.3], [0, 0, -0.2], [1.3, 0, 0.4]])),
                               [0.3, -0.2, 0.5])


def test_box_signed_distance_of_a_posed_box_and_bad_points():
    X_WB = se3.make_pose(se3.rot_z(0.5) @ se3.rot_x(0.3), [0.1, -0.2, 0.3])
    b = EnvironmentBox("b", (0.2, 0.4, 0.6), X_WB)
    rng = np.random.default_rng(3)
    p_W = rng.normal(size=(7, 5, 3)) * 0.4
    q = np.abs((p_W - X_WB[:3, 3]) @ X_WB[:3, :3]) - b.size / 2  # box-frame excess over the half sizes
    expected = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
    np.testing.assert_allclose(b.signed_distance(p_W), expected, atol=1e-15)
    assert np.any(expected < 0) and np.any(expected > 0)
    # the posed-vertex minimum is the same formula over transformed vertices
    X_WO = se3.exp(rng.normal(size=(4, 6)) * 0.3)
    v_O = rng.normal(size=(6, 3)) * 0.1
    p = np.einsum("nij,kj->nki", X_WO[:, :3, :3], v_O) + X_WO[:, None, :3, 3]
    np.testing.assert_allclose(box_vertex_signed_distance(v_O, X_WO, b), b.signed_distance(p).min(axis=1),
                               atol=1e-15)
    with pytest.raises(ValueError, match="points must have shape"):
        b.signed_distance(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="vertices_O must have shape"):
        box_vertex_signed_distance(np.zeros((0, 3)), X_WO, b)


def test_drake_matches_numpy_near_the_table(box_part, scene):
    rng = np.random.default_rng(0)
    X = se3.exp(rng.normal(size=(60, 6)) * [0.05, 0.05, 0, 0.5, 0.5, 0.5])
    lowest = np.einsum("nij,kj->nki", X[:, :3, :3], box_part.hull_vertices)[..., 2].min(axis=1)
    X[:, 2, 3] += -lowest + rng.uniform(-0.003, 0.01, len(X))
    d = scene.signed_distances(X, "ground")
    d_np = box_vertex_signed_distance(box_part.hull_vertices, X, scene.environment.box("ground"))
    np.testing.assert_allclose(d, d_np, atol=1e-6)
    assert np.any(d < 0) and np.any(d > 0)
    assert scene.signed_distances(X).shape == (60, 2)


def test_numpy_is_an_upper_bound_for_edge_contacts(box_part, scene):
    # a part tilted over the obstacle's top edge: numpy >= Drake
    rng = np.random.default_rng(1)
    X = se3.exp(rng.normal(size=(40, 6)) * [0.02, 0.02, 0.02, 1, 1, 1])
    X[:, :3, 3] += [0.25, 0.0, 0.11]
    d = scene.signed_distances(X, "obstacle")
    d_np = box_vertex_signed_distance(box_part.hull_vertices, X, scene.environment.box("obstacle"))
    assert np.all(d_np[d > 0] >= d[d > 0] - 1e-6)


def test_gripper_collides(box_part, scene):
    X_WO = se3.make_pose(translation=[0.0, 0.0, 0.01])  # resting on the table
    top_down = se3.make_pose(se3.rot_y(np.pi / 2), [0.0, 0.0, 0.02])  # x_G down, tip 1 cm above part top
    assert not scene.gripper_collides(top_down, X_WO)
    low = top_down.copy()
    low[2, 3] = -0.005  # pad tips 5 mm into the table
    assert scene.gripper_collides(low)
    closing_on_part = se3.make_pose(se3.rot_y(np.pi / 2) @ se3.rot_x(np.pi / 2), [0.0, 0.0, 0.015])
    # closing axis along x_W: 4 cm opening < 6 cm part length, pads cut into the part
    assert scene.gripper_collides(closing_on_part, X_WO)
    assert not scene.gripper_collides(closing_on_part)  # without the part it is free


def test_slab_pieces_follow_a_concavity():
    # L-shape: the hull fills the notch, slabs along x do not
    a = trimesh.creation.box((0.04, 0.02, 0.01))
    b = trimesh.creation.box((0.01, 0.02, 0.04))
    b.apply_translation((0.015, 0, 0.025))
    L = trimesh.boolean.union([a, b], engine="manifold")
    part = Part.from_mesh(L, units="m", name="L")
    env = Environment((EnvironmentBox.axis_aligned("peg", (0.004, 0.004, 0.004), (-0.01, 0, 0.012)),))
    hull = SceneQuery(part, env).signed_distances(np.eye(4), "peg")[0]
    slabs = SceneQuery(part, env, convex_pieces=slab_pieces(part.vertices, part.faces, 4, axis=0))
    assert hull < 0 < slabs.signed_distances(np.eye(4), "peg")[0]


def test_invalid_inputs(box_part):
    with pytest.raises(ValueError, match="unique"):
        Environment((EnvironmentBox("a", (1, 1, 1)), EnvironmentBox("a", (1, 1, 1))))
    with pytest.raises(ValueError, match="positive"):
        EnvironmentBox("a", (1, 0, 1))
    sq = SceneQuery(box_part, Environment.table())
    with pytest.raises(KeyError, match="no environment body"):
        sq.signed_distances(np.eye(4), "nope")
    with pytest.raises(ValueError, match="pad_boxes"):
        sq.gripper_collides(np.eye(4))
