"""Bad input never crashes: a corpus of malformed inputs through the public API and the ``uamp`` command line.

Every case ends in a typed error (a :class:`uamp_drake.errors.UampError`) whose message names the problem, or in a
documented repair with a warning (docs/INPUTS.md) — never a hang, a NaN in the output or another exception.
Hypothesis draws the numeric cases. The table of input classes and behaviours is docs/INPUTS.md.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from uamp_drake.systems import executor
from uamp_drake.systems.scenario import ScenarioError, load_scenario

from uamp_drake.belief import BeliefError, PoseBelief, validate_pose
from uamp_drake.cli import main
from uamp_drake.errors import SearchTooLargeError, SimulationDiverged, UampError
from uamp_drake.part import MAX_FACES, Part, PartError, load_wrs_parts
from uamp_drake.planner import Action, Planner, PlannerError, PlannerState, default_action_models
from uamp_drake.se3 import xyzrpy_to_matrix

BOX = trimesh.creation.box((0.05, 0.04, 0.03))  # 50 x 40 x 30 mm, metres
BOX_VOLUME = 0.05 * 0.04 * 0.03
HYPOTHESIS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@dataclass(frozen=True)
class Error:
    """The case raises ``kind`` with a message matching ``pattern``."""

    kind: type[Exception]
    pattern: str


@dataclass(frozen=True)
class Repair:
    """The case warns (``pattern``) and returns a result that ``check`` accepts."""

    pattern: str
    check: Callable[[object], bool]


def run_case(make: Callable[[], object], expect: Error | Repair | Callable[[object], bool]):
    """Run one case under its expectation; returns the result (``None`` for an error case)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if isinstance(expect, Error):
            with pytest.raises(expect.kind, match=expect.pattern) as info:
                make()
            assert isinstance(info.value, UampError), f"{type(info.value).__name__} is not a UampError"
            assert "\n" not in str(info.value).strip() or expect.kind is ScenarioError
            return None
        result = make()
    messages = [str(w.message) for w in caught]
    if isinstance(expect, Repair):
        assert any(re.search(expect.pattern, m) for m in messages), messages
        assert expect.check(result), result
    else:
        assert expect(result), result
    return result


def box_like(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)


def same_volume(part: Part) -> bool:
    return bool(np.isclose(part.volume, BOX_VOLUME, rtol=1e-9) and np.all(np.isfinite(part.cog)))


def two_boxes_sharing_an_edge() -> trimesh.Trimesh:
    other = BOX.copy()
    other.apply_translation([0.05, 0.04, 0.0])
    return trimesh.util.concatenate([BOX, other])


def million_faces() -> trimesh.Trimesh:
    rng = np.random.default_rng(0)
    return box_like(rng.uniform(0, 0.05, (300_000, 3)), rng.integers(0, 300_000, (1_000_000, 3)))


def write(path: Path, content: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return path


# --------------------------------------------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------------------------------------------
MESH_CASES = {
    "not watertight (one triangle missing)": (
        lambda: Part.from_mesh(box_like(BOX.vertices, BOX.faces[:-1]), units="m", name="b"),
        Repair(r"not watertight \(1 boundary loops closed\); repaired", same_volume)),
    "not watertight and non-manifold (two boxes on one edge)": (
        lambda: Part.from_mesh(two_boxes_sharing_an_edge(), units="m", name="b"),
        Repair(r"repair failed; using the convex hull's mass properties", lambda p: p.mass_from_hull)),
    "flipped normals": (
        lambda: Part.from_mesh(box_like(BOX.vertices, BOX.faces[:, ::-1]), units="m", name="b"),
        Repair(r"normals point inwards; every triangle flipped", same_volume)),
    "inconsistent winding (one triangle flipped)": (
        lambda: Part.from_mesh(box_like(BOX.vertices, np.vstack([BOX.faces[:1, ::-1], BOX.faces[1:]])),
                               units="m", name="b"),
        Repair(r"inconsistent winding \(\d+ triangles flipped\); repaired", same_volume)),
    "flat (all vertices in a plane)": (
        lambda: Part.from_mesh(box_like([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0.05, 0.05, 0]],
                                        [[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]]), units="m", name="b"),
        Error(PartError, "degenerate geometry, the points span no volume")),
    "duplicated vertices": (
        lambda: Part.from_mesh(box_like(np.vstack([BOX.vertices, BOX.vertices]),
                                        BOX.faces + 8 * (np.arange(12)[:, None] % 2)), units="m", name="b"),
        same_volume),
    "three distinct vertices": (
        lambda: Part.from_mesh(box_like([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0]],
                                        [[0, 1, 2], [0, 2, 3], [1, 2, 3], [0, 1, 3]]), units="m", name="b"),
        Error(PartError, "fewer than 4 distinct vertices")),
    "NaN coordinate": (
        lambda: Part.from_mesh(box_like(np.where(np.arange(24).reshape(8, 3) == 0, np.nan, BOX.vertices),
                                        BOX.faces), units="m", name="b"),
        Error(PartError, "NaN or infinite vertex coordinates")),
    "infinite coordinate": (
        lambda: Part.from_mesh(box_like(np.where(np.arange(24).reshape(8, 3) == 5, np.inf, BOX.vertices),
                                        BOX.faces), units="m", name="b"),
        Error(PartError, "NaN or infinite vertex coordinates")),
    "millimetres given as metres": (
        lambda: Part.from_mesh(box_like(BOX.vertices * 1e3, BOX.faces), units="m", name="b"),
        Error(PartError, r"50 m across with units='m'; is the mesh in millimetres \(units='mm'\)")),
    "metres given as millimetres": (
        lambda: Part.from_mesh(BOX, units="mm", name="b"),
        Error(PartError, r"0.05 mm across with units='mm'; is the mesh in metres \(units='m'\)")),
    "unknown units": (
        lambda: Part.from_mesh(BOX, units="inch", name="b"), Error(PartError, "units must be 'm' or 'mm'")),
    "empty mesh": (lambda: Part.from_mesh(trimesh.Trimesh(), units="m", name="b"), Error(PartError, "empty mesh")),
    "one million triangles": (
        lambda: Part.from_mesh(million_faces(), units="m", name="b"),
        Error(PartError, f"1000000 triangles, more than {MAX_FACES}; simplify it")),
    "finely tessellated sphere (20 480 hull triangles)": (
        lambda: Part.from_mesh(trimesh.creation.icosphere(subdivisions=5, radius=0.03), units="m", name="b"),
        Error(PartError, "convex hull has 20480 triangles, more than 5000")),
    "zero density": (lambda: Part.from_mesh(BOX, units="m", name="b", density=0.0), Error(PartError, "density")),
    "NaN density": (lambda: Part.from_mesh(BOX, units="m", name="b", density=float("nan")),
                    Error(PartError, "density")),
}


@pytest.mark.parametrize("case", list(MESH_CASES))
def test_mesh_input(case):
    make, expect = MESH_CASES[case]
    t0 = time.perf_counter()
    run_case(make, expect)
    assert time.perf_counter() - t0 < 20.0, "a bad mesh must be handled fast"  # generous: 2 shared cores


MESH_FILES = {
    "text in an .stl": ("garbage.stl", "this is not a mesh\n", "contains no triangles; is it a mesh"),
    # trimesh reads junk as ASCII STL when charset_normalizer is installed (an empty mesh), else it raises
    "binary junk in an .stl": ("junk.stl", bytes(range(256)) * 10, "cannot be read as STL|contains no triangles"),
    "empty .ply": ("empty.ply", "", "cannot be read as PLY|contains no triangles"),
    "text in an .obj": ("hello.obj", "hello world\n", "contains no triangles"),
    "not a mesh format": ("notes.txt", "1 2 3\n", r"unsupported format '\.txt'"),
}


@pytest.mark.parametrize("case", list(MESH_FILES))
def test_mesh_file_that_is_not_a_mesh(tmp_path, case):
    name, content, pattern = MESH_FILES[case]
    path = write(tmp_path / name, content)
    run_case(lambda: Part.from_mesh(path, units="mm"), Error(PartError, pattern))


def test_mesh_path_that_is_a_folder_or_missing(tmp_path):
    run_case(lambda: Part.from_mesh(tmp_path, units="mm"), Error(PartError, "is not a file"))
    run_case(lambda: Part.from_mesh(tmp_path / "nope.stl", units="mm"), Error(PartError, "does not exist"))


@HYPOTHESIS
@given(vertices=arrays(np.float64, st.tuples(st.integers(4, 12), st.just(3)),
                       elements=st.one_of(st.floats(-0.1, 0.1), st.sampled_from([np.nan, np.inf, 1e3, 0.0]))),
       seed=st.integers(0, 2**32 - 1))
def test_random_meshes_give_a_part_or_a_part_error(vertices, seed):
    faces = np.random.default_rng(seed).integers(0, len(vertices), (2 * len(vertices), 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            part = Part.from_mesh(box_like(vertices, faces), units="m", name="fuzz")
        except PartError as err:
            assert str(err)
            return
    assert part.volume > 0 and part.mass > 0
    assert np.all(np.isfinite(part.cog)) and np.all(np.isfinite(part.inertia))
    assert np.all(part.cog >= part.bounds[0] - 1e-9) and np.all(part.cog <= part.bounds[1] + 1e-9)


# --------------------------------------------------------------------------------------------------------------
# metadata YAML (WRS object_metadata, parts_list.yaml)
# --------------------------------------------------------------------------------------------------------------
def grasp_yaml(pose) -> str:
    return yaml.safe_dump({"grasp_points": [{"grasp_name": "grasp_1", "pose_xyzrpy": pose}]})


METADATA_CASES = {
    "not YAML": ("{[: :", Error(PartError, "is not valid YAML")),
    "a list at the top level": ("- 1\n- 2\n", Error(PartError, "expected a mapping at the top level")),
    "grasp_points is a mapping": ("grasp_points: {grasp_1: [0, 0, 0, 0, 0, 0]}\n",
                                  Error(PartError, "expected a list of poses, got dict")),
    "grasp without a pose": ("grasp_points:\n  - grasp_name: g\n", Error(PartError, "needs 'grasp_name' and")),
    "pose with 5 numbers": (grasp_yaml([0, 0, 0, 0, 0]), Error(PartError, "must be a list of 6 entries")),
    "pose with 7 numbers": (grasp_yaml([0] * 7), Error(PartError, "must be a list of 6 entries")),
    "pose as a string": (grasp_yaml("0 0 0 0 0 0"), Error(PartError, "must be a list of 6 entries")),
    "pose with a word": (grasp_yaml([0, 0, 0, "abc", 0, 0]), Error(PartError, "unsupported pose expression")),
    "pose with code": (grasp_yaml([0, 0, 0, "__import__('os').getcwd()", 0, 0]),
                       Error(PartError, "unsupported pose expression")),
    "pose dividing by zero": (grasp_yaml([0, 0, 0, "1/0", 0, 0]), Error(PartError, "division by zero")),
    "pose with infinity": ("grasp_points:\n  - {grasp_name: g, pose_xyzrpy: [0, 0, 0, 1e400, 0, 0]}\n",
                           Error(PartError, "is not finite")),
    "pose with a boolean": (grasp_yaml([0, 0, 0, True, 0, 0]), Error(PartError, "is a boolean")),
    "pose with a nested list": (grasp_yaml([0, 0, 0, [1], 0, 0]), Error(PartError, "has type list")),
    "duplicate grasp names": (yaml.safe_dump({"grasp_points": [{"grasp_name": "g", "pose_xyzrpy": [0] * 6}] * 2}),
                              Error(PartError, "duplicate name 'g'")),
    "invalid UTF-8": (b"grasp_points: \xff\xfe\n", Error(PartError, "cannot read")),
    "expression poses": (grasp_yaml([0.01, 0, 0, "pi/2", "-pi / 4", "2*pi/3"]),
                         lambda part: np.allclose(part.grasps["grasp_1"], xyzrpy_to_matrix(
                             np.array([0.01, 0, 0, np.pi / 2, -np.pi / 4, 2 * np.pi / 3])))),
}


@pytest.mark.parametrize("case", list(METADATA_CASES))
def test_metadata_yaml(tmp_path, case):
    content, expect = METADATA_CASES[case]
    mesh = tmp_path / "idler_pin.stl"
    box_like(BOX.vertices * 1e3, BOX.faces).export(mesh)
    meta = write(tmp_path / "idler_pin.yaml", content)
    run_case(lambda: Part.from_wrs_metadata(mesh, meta), expect)


def test_metadata_of_an_unknown_part_needs_its_symmetry(tmp_path):
    mesh = tmp_path / "widget.stl"
    box_like(BOX.vertices * 1e3, BOX.faces).export(mesh)
    meta = write(tmp_path / "widget.yaml", grasp_yaml([0] * 6))
    run_case(lambda: Part.from_wrs_metadata(mesh, meta), Error(PartError, "pass symmetric_x explicitly"))


PARTS_LISTS = {
    "not a mapping": ("just a string\n", "expected a mapping with a 'parts_list' list"),
    "not YAML": ("parts_list: [\n", "is not valid YAML"),
    "parts_list is a number": ("parts_list: 3\n", "expected a mapping with a 'parts_list' list"),
    "entry without cad": ("parts_list:\n  - {name: idler_pin}\n", r"does not list \['idler_pin'\]"),
    "part not listed": ("parts_list:\n  - {name: shaft, cad: s.stl}\n", r"does not list \['idler_pin'\]"),
}


@pytest.mark.parametrize("case", list(PARTS_LISTS))
def test_parts_list_yaml(tmp_path, case):
    content, pattern = PARTS_LISTS[case]
    write(tmp_path / "parts_list.yaml", content)
    run_case(lambda: load_wrs_parts(tmp_path, ("idler_pin",)), Error(PartError, pattern))


def test_cad_folder_without_parts_list(tmp_path):
    run_case(lambda: load_wrs_parts(tmp_path, ("idler_pin",)), Error(PartError, "has no parts_list.yaml"))


@HYPOTHESIS
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                          st.text(max_size=12), st.booleans(), st.none()), max_size=8))
def test_random_pose_entries_give_a_rigid_pose_or_a_part_error(values):
    from uamp_drake.part import parse_pose_xyzrpy

    try:
        X = parse_pose_xyzrpy(values)
    except PartError as err:
        assert str(err)
        return
    assert np.all(np.isfinite(X))
    validate_pose(X)  # a rigid transform


# --------------------------------------------------------------------------------------------------------------
# beliefs and poses
# --------------------------------------------------------------------------------------------------------------
def cov_with(**changes) -> np.ndarray:
    cov = np.diag([1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4])
    for key, value in changes.items():
        i, j = int(key[1]), int(key[2])
        cov[i, j] = value
    return cov


BELIEF_CASES = {
    "not positive semi-definite": (lambda: PoseBelief(np.eye(4), cov_with(c00=-1e-6)),
                                   Error(BeliefError, "not positive semi-definite")),
    "NaN covariance": (lambda: PoseBelief(np.eye(4), cov_with(c11=np.nan)), Error(BeliefError, "NaN or infinite")),
    "infinite covariance": (lambda: PoseBelief(np.eye(4), cov_with(c11=np.inf)),
                            Error(BeliefError, "NaN or infinite")),
    "asymmetric covariance": (lambda: PoseBelief(np.eye(4), cov_with(c01=1e-7)), Error(BeliefError, "not symmetric")),
    "huge covariance": (lambda: PoseBelief(np.eye(4), np.eye(6) * 1e300), Error(BeliefError, "above 1e\\+06")),
    "covariance in mm² (σ 3 mm as 9)": (lambda: PoseBelief(np.eye(4), np.eye(6) * 9.0e6),
                                         Error(BeliefError, "give variances in m² and rad²")),
    "covariance of the wrong shape": (lambda: PoseBelief(np.eye(4), np.eye(3)), Error(BeliefError, "must be 6x6")),
    "NaN mean": (lambda: PoseBelief(np.full((4, 4), np.nan), cov_with()), Error(BeliefError, "NaN or infinite")),
    "mean not orthonormal": (lambda: PoseBelief(np.diag([2.0, 1.0, 1.0, 1.0]), cov_with()),
                             Error(BeliefError, "not orthonormal")),
    "mean a reflection": (lambda: PoseBelief(np.diag([-1.0, 1.0, 1.0, 1.0]), cov_with()),
                          Error(BeliefError, "not orthonormal")),
    "mean with a bad last row": (lambda: PoseBelief(np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), cov_with()),
                                 Error(BeliefError, "last row")),
    "mean of the wrong shape": (lambda: PoseBelief(np.eye(3), cov_with()), Error(BeliefError, "4x4")),
    "singular covariance": (lambda: PoseBelief(np.eye(4), np.zeros((6, 6))), lambda b: b.score("full") == 0.0),
}


@pytest.mark.parametrize("case", list(BELIEF_CASES))
def test_belief_input(case):
    run_case(*BELIEF_CASES[case])


@HYPOTHESIS
@given(arrays(np.float64, (6, 6), elements=st.floats(-1.0, 1.0)), st.floats(-14, 8))
def test_random_covariances_give_a_finite_belief_or_a_belief_error(A, log_scale):
    for cov in (A * 10.0**log_scale, A @ A.T * 10.0**log_scale):
        try:
            belief = PoseBelief(np.eye(4), cov)
        except BeliefError as err:
            assert str(err)
            continue
        samples = belief.sample(8, np.random.default_rng(0))
        assert np.all(np.isfinite(samples)) and np.isfinite(belief.score("full"))


POSE_CASES = {
    "action pose scaled": (lambda: Action("place", np.diag([1.0, 1.0, 1.001, 1.0])),
                           Error(PlannerError, "place action X_WG rotation is not orthonormal")),
    "action pose a reflection": (lambda: Action("grasp", np.diag([1.0, -1.0, 1.0, 1.0])),
                                 Error(PlannerError, "not orthonormal")),
    "action pose NaN": (lambda: Action("push", np.full((4, 4), np.nan)), Error(PlannerError, "NaN")),
    "action of an unknown kind": (lambda: Action("throw", np.eye(4)), Error(PlannerError, "unknown action kind")),
    "gripper pose of a state sheared": (
        lambda: PlannerState(PoseBelief(np.eye(4), cov_with(), "W"), np.array(
            [[1, 0.1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float), False),
        Error(PlannerError, "PlannerState X_WG rotation is not orthonormal")),
    "grasp pose of a part sheared": (
        lambda: Part.from_mesh(BOX, units="m", name="b", grasps={"g": np.array(
            [[1, 0.1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)}),
        Error(PartError, "grasp 'g' rotation is not orthonormal")),
}


@pytest.mark.parametrize("case", list(POSE_CASES))
def test_pose_input(case):
    run_case(*POSE_CASES[case])


@HYPOTHESIS
@given(arrays(np.float64, (4, 4), elements=st.floats(-2.0, 2.0)), st.floats(0.0, 1e-3))
def test_random_poses_are_rigid_or_refused(M, noise):
    from uamp_drake import se3

    near = se3.exp(M[0, :].tolist() + M[1, :2].tolist())  # a rigid pose, then perturbed by up to 1e-3
    for X in (M, near + noise * M):
        try:
            Y = validate_pose(X)
        except BeliefError:
            continue
        R = Y[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0


# --------------------------------------------------------------------------------------------------------------
# scenarios
# --------------------------------------------------------------------------------------------------------------
SCENARIO_CASES = {
    "unknown key": ("time_stepp: 0.002", "fields \\['time_stepp'\\] were unknown"),
    "unknown part key": ("part: {name: shaft, colour: red}", "fields \\['colour'\\] were unknown"),
    "negative time step": ("time_step: -0.001", "time_step must be > 0"),
    "zero time step": ("time_step: 0", "time_step must be > 0"),
    "NaN time step": ("time_step: .nan", "time_step must be a finite number"),
    "time step a word": ("time_step: fast", "could not convert string to float"),
    "infinite gain": ("finger_kp: .inf", "finger_kp must be a finite number"),
    "NaN in a pose": ("table_xyzrpy: [.nan, 0, 0, 0, 0, 0]", "table_xyzrpy\\[0\\] must be a finite number"),
    "pose with 5 numbers": ("part: {name: shaft, xyzrpy: [0, 0, 0, 0, 0]}", "part.xyzrpy needs 6 numbers"),
    "negative gains": ("arm_kp: [-1, 1, 1, 1, 1, 1]", "PD gains must be non-negative"),
    "part as a string": ("part: shaft", "'part' must be a mapping"),
    "part with a name and a mesh": ("part: {name: shaft, mesh_file: s.stl}", "exactly one of 'name' and 'mesh_file'"),
    "part in inches": ("part: {mesh_file: s.stl, units: inch}", "part.units must be 'm' or 'mm'"),
    "a list": ("- 1\n- 2", "must be a mapping"),
    "not YAML": ("{[: :", "not valid YAML"),
}


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_scenario_input(case):
    text, pattern = SCENARIO_CASES[case]
    run_case(lambda: load_scenario(text), Error(ScenarioError, pattern))


@HYPOTHESIS
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_random_time_steps_are_positive_or_refused(dt):
    try:
        scenario = load_scenario(f"time_step: {dt!r}".replace("nan", ".nan").replace("inf", ".inf"))
    except ScenarioError:
        assert not (np.isfinite(dt) and dt > 0)
        return
    assert np.isfinite(scenario.time_step) and scenario.time_step > 0 and scenario.time_step == dt


# --------------------------------------------------------------------------------------------------------------
# run-time guards: the planner's search size, a diverging simulation
# --------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plate_planner():
    from uamp_drake.parts import get_part

    part = get_part("panel_bearing")
    planner = Planner(part, default_action_models(part, kinds=("place", "grasp", "push")), seed=0)
    X_WG = np.eye(4)
    X_WG[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # pointing down
    X_WG[2, 3] = 0.2
    belief = PoseBelief(np.linalg.inv(part.grasps["default_grasp"]), np.diag([1e-6] * 3 + [1e-4] * 3), "G")
    return planner, PlannerState(belief, X_WG, True)


def test_the_estimate_bounds_the_real_search_and_the_guard_refuses_deep_ones(plate_planner):
    planner, root = plate_planner
    estimate = planner.estimate_evaluations(root, 2, "extrinsic", end_held=True)
    planner.best_per_depth(root, 2, "extrinsic")
    assert 0 < planner.stats.evaluations <= estimate
    t0 = time.perf_counter()
    with pytest.raises(SearchTooLargeError, match=r"a search of 9 actions could take up to .* above the limit of "
                                                  r"1,000,000; lower the depth, or raise the limit with "
                                                  r"--max-evaluations N"):
        planner.best_per_depth(root, 9, "extrinsic")
    with pytest.raises(SearchTooLargeError, match="above the limit of 10;"):
        planner.best_plan(root, 2, action_set="extrinsic", max_evaluations=10)
    assert time.perf_counter() - t0 < 5.0  # refused before any evaluation
    assert planner.best_plan(root, 9, action_set="extrinsic", max_evaluations=None, threshold=np.inf).steps == ()


@pytest.mark.parametrize(("state", "p_WO", "pattern"), [
    (np.array([0.0, np.nan]), np.zeros(3), "NaN or infinite"),
    (np.array([np.inf]), None, "NaN or infinite"),
    (np.zeros(3), np.array([0.45, 0.0, -0.6]), r"the part left the workspace \(origin at \[0.45, 0.0, -0.6\] m"),
    (np.zeros(3), np.array([3.0, 0.0, 0.1]), "left the workspace"),
])
def test_a_diverged_simulation_is_named(state, p_WO, pattern):
    assert re.search(pattern, executor.divergence(state, p_WO))


def test_a_sane_simulation_state_is_not_diverged():
    assert executor.divergence(np.zeros(20), np.array([0.45, 0.0, 0.012])) == ""
    assert executor.divergence(np.zeros(20), None) == ""


def test_check_divergence_stops_the_trial():
    class Fake:  # the parts of an ExecutionDiagram that check_divergence reads
        class station:  # noqa: N801 - mimics the attribute
            part_body = object()

            class plant:  # noqa: N801
                @staticmethod
                def GetPositionsAndVelocities(context):  # noqa: N802 - Drake's name
                    return np.array([0.0, np.nan])

        plant_context = None

        class context:  # noqa: N801
            @staticmethod
            def get_time() -> float:
                return 1.25

        @staticmethod
        def X_WO() -> np.ndarray:
            return np.eye(4)

    with pytest.raises(SimulationDiverged, match=r"push action at t = 1.25 s: the simulated state became NaN"):
        executor.check_divergence(Fake, "push")


# --------------------------------------------------------------------------------------------------------------
# the command line: one line `uamp: error: …`, exit status 2, no traceback
# --------------------------------------------------------------------------------------------------------------
def cad_folder(root: Path, *, parts_list: str | None = None, meta: str | None = None,
               mesh: str | bytes | None = None, mesh_scale: float = 1e3) -> Path:
    """A WRS-style folder listing the 13 Table I parts, each a 50 x 40 x 30 mm box with a grasp_1."""
    from uamp_drake.part import WRS_PART_NAMES

    listing = {"parts_list": [{"name": n, "cad": f"{n}.stl"} for n in WRS_PART_NAMES]}
    write(root / "parts_list.yaml", yaml.safe_dump(listing) if parts_list is None else parts_list)
    grasps = {"grasp_points": [{"grasp_name": g, "pose_xyzrpy": [0, 0, 0.01, 0, "pi/2", 0]}
                               for g in ("grasp_1", "default_grasp")]}
    for n in WRS_PART_NAMES:
        write(root / "object_metadata" / f"{n}.yaml", yaml.safe_dump(grasps) if meta is None else meta)
        if mesh is None:
            (root / "meshes").mkdir(exist_ok=True)
            box_like(BOX.vertices * mesh_scale, BOX.faces).export(root / "meshes" / f"{n}.stl")
        else:
            write(root / "meshes" / f"{n}.stl", mesh)
    return root


CLI_CASES = {
    "unknown part": (["plan", "--part", "nosuch"], "unknown part 'nosuch'; valid names: base, "),
    "unknown command": (["nonsense"], "argument COMMAND: invalid choice: 'nonsense'"),
    "depth 9": (["plan", "--depth", "9"], "a search of 9 actions .* --max-evaluations N"),
    "depth 3 over a small limit": (["plan", "--max-evaluations", "100"], "above the limit of 100;"),
    "negative depth": (["plan", "--depth", "-1"], "argument --depth: must be >= 0, got -1"),
    "depth not a number": (["plan", "--depth", "three"], "argument --depth: expected an integer, got 'three'"),
    "negative seed": (["plan", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    "no processes": (["plan", "--processes", "0"], "argument --processes: must be >= 1"),
    "zero max evaluations": (["plan", "--max-evaluations", "0"], "argument --max-evaluations: must be >= 1"),
    "missing cad folder": (["plan", "--cad", "/no/such/folder"], "argument --cad: /no/such/folder is not a folder"),
    "demo negative trials": (["demo", "--trials", "-1"], "argument --trials: must be >= 0"),
    "demo NaN threshold": (["demo", "--threshold", "nan"], "argument --threshold: must be a finite number"),
    "demo zero threshold": (["demo", "--threshold", "0"], "argument --threshold: must be > 0"),
    "demo unknown part": (["demo", "--part", "nosuch"], "unknown part 'nosuch'"),
    "demo unknown end": (["demo", "--end", "sideways", "--trials", "0"], "end must be one of \\('released', 'held'\\)"),
    "table1 no seeds": (["table1", "--seeds", "0"], "argument --seeds: must be >= 1"),
    "table1 unknown part": (["table1", "--parts", "shaft", "nosuch"], "unknown part\\(s\\) nosuch in --parts"),
    "simulate plan unknown part": (["simulate", "plan", "--part", "nosuch"], "unknown part 'nosuch'"),
    "simulate plan NaN target": (["simulate", "plan", "--place-at", "nan", "0", "0"],
                                 "argument --place-at: must be a finite number"),
    "pick-place no trials": (["simulate", "pick-place", "--trials", "0"], "argument --trials: must be >= 1"),
    "bearing-plate negative time step": (["simulate", "bearing-plate", "--time-step", "-1"],
                                         "argument --time-step: must be > 0"),
    "bench unknown part": (["bench", "actions", "--parts", "nosuch"], "unknown part\\(s\\) nosuch"),
    "bench zero batch": (["bench", "belief", "--batch", "0"], "argument --batch: must be >= 1"),
    "bench negative friction": (["bench", "physics", "--mu", "-1"], "argument --mu: must be >= 0"),
}


def assert_one_error_line(capsys, rc: int, pattern: str) -> None:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, err
    assert "Traceback" not in err, err
    assert lines and re.match(r"uamp: error: ", lines[-1]) and re.search(pattern, lines[-1]), err


@pytest.mark.parametrize("case", list(CLI_CASES))
def test_cli_user_error(capsys, case):
    argv, pattern = CLI_CASES[case]
    assert_one_error_line(capsys, main(argv), pattern)


CAD_CASES = {
    "parts_list.yaml not a mapping": (dict(parts_list="just a string\n"), ["parts"],
                                      "parts_list.yaml: expected a mapping with a 'parts_list' list"),
    "parts_list.yaml not YAML": (dict(parts_list="parts_list: [\n"), ["parts"], "is not valid YAML"),
    "part missing from parts_list": (dict(parts_list="parts_list:\n  - {name: shaft, cad: shaft.stl}\n"),
                                     ["plan", "--part", "idler_pin"], r"does not list \['idler_pin'\]"),
    "metadata not YAML": (dict(meta="{[: :"), ["plan", "--part", "idler_pin"], "idler_pin.yaml is not valid YAML"),
    "metadata pose with 5 numbers": (dict(meta=grasp_yaml([0, 0, 0, 0, 0])), ["plan", "--part", "idler_pin"],
                                     "must be a list of 6 entries"),
    "metadata without the start grasp": (dict(meta="grasp_points: []\n"), ["plan", "--part", "idler_pin"],
                                         "has no grasp 'grasp_1' to start from"),
    "mesh not a mesh": (dict(mesh=bytes(range(256)) * 4), ["parts"], "cannot be read as STL|contains no triangles"),
    "mesh in metres in a millimetre folder": (dict(mesh_scale=1.0), ["plan", "--part", "idler_pin"],
                                              "mm across with units='mm'; is the mesh in metres"),
}


@pytest.mark.parametrize("case", list(CAD_CASES))
def test_cli_cad_folder_error(tmp_path, capsys, case):
    options, argv, pattern = CAD_CASES[case]
    folder = cad_folder(tmp_path / "cad", **options)
    assert_one_error_line(capsys, main([*argv, "--cad", str(folder)]), pattern)


def test_cli_missing_mesh_file(tmp_path, capsys):
    folder = cad_folder(tmp_path / "cad")
    (folder / "meshes" / "idler_pin.stl").unlink()
    assert_one_error_line(capsys, main(["plan", "--part", "idler_pin", "--cad", str(folder)]),
                          "idler_pin.stl does not exist")


def test_debug_shows_the_traceback_of_a_user_error():
    with pytest.raises(PartError, match="unknown part 'nosuch'"):
        main(["plan", "--part", "nosuch", "--debug"])


def test_an_internal_error_keeps_its_traceback(monkeypatch):
    from uamp_drake.commands import plan

    def broken(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(plan, "run", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["plan"])


def test_the_installed_command_prints_exactly_one_line():
    done = subprocess.run([sys.executable, "-m", "uamp_drake.cli", "plan", "--part", "nosuch"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("uamp: error: unknown part 'nosuch'")


def _diverging_trial(task) -> None:
    raise SimulationDiverged("push action at t = 2.00 s: the part left the workspace")


def test_a_campaign_reports_a_diverged_trial_as_its_failure():
    from uamp_drake.experiments import _trials

    results, _ = _trials.run_trials(_diverging_trial, [(0, None), (1, None)], workers=1, progress=False)
    assert [r.ok for r in results] == [False, False]
    assert _trials.failure_records(results)[1]["reason"].startswith(
        "SimulationDiverged: push action at t = 2.00 s: the part left the workspace")
