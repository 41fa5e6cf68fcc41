"""Conformance of the linearised Grasp with the reference's grasp test vectors (ALGORITHMS.md §4.5, §8.3).

The vectors predate the reference's final gripper convention: they match the model with the closing axis along
gripper **x** and no mesh cut, which ``grasp_update(..., legacy_x_closing=True)`` provides. They run with the
reference's absolute tolerances and the full mesh in reference vertex order (tie-breaks). Cones case 3 expects a
different stable configuration than the authors' own code finds (17/18 in the spec) and is ``xfail``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_conformance_place import VECTORS, assert_close, reference_geometry

from uamp_drake.actions._geometry import Tolerances, matrix_rpy, rpy_matrix
from uamp_drake.actions.grasp import grasp_update
from uamp_drake.belief import PoseBelief

KNOWN_BAD = {("cones", 3): "expected stable configuration differs from the reference code's (ALGORITHMS.md §8.3)"}
MESHES = ("cones", "gearmotor", "shaft")


def _cases_of(path):
    lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    pos, cases = 1, []
    for _ in range(int(lines[0].split()[0])):
        stream: list[float] = []
        while len(stream) < 49:
            stream.extend(float(x) for x in lines[pos].split())
            pos += 1
        gripper, mean = np.array(stream[:6]), np.array(stream[6:12])
        cov, flag = np.array(stream[12:48]).reshape(6, 6), int(stream[48])
        if flag == 0:
            cases.append((gripper, mean, cov, lines[pos], None, None))
            pos += 1
        else:
            out: list[float] = []
            while len(out) < 42:
                out.extend(float(x) for x in lines[pos].split())
                pos += 1
            cases.append((gripper, mean, cov, None, np.array(out[:6]), np.array(out[6:]).reshape(6, 6)))
    return cases


def _params():
    if not VECTORS.is_dir():
        return [pytest.param(None, None, marks=pytest.mark.skip(reason="../shared is absent"))]
    out = []
    for mesh in MESHES:
        for k in range(len(_cases_of(VECTORS / f"grasp_test_{mesh}_Lie_1.txt"))):
            bad = KNOWN_BAD.get((mesh, k + 1))
            marks = [pytest.mark.xfail(reason=bad, strict=True)] if bad else []
            out.append(pytest.param(mesh, k, marks=marks, id=f"{mesh}-{k + 1}"))
    return out


_GEOMETRY: dict = {}


@pytest.mark.parametrize(("mesh", "k"), _params())
def test_grasp_vector_legacy(mesh: str, k: int) -> None:
    gripper, mean, cov, message, mean_out, cov_out = _cases_of(VECTORS / f"grasp_test_{mesh}_Lie_1.txt")[k]
    if mesh not in _GEOMETRY:
        _GEOMETRY[mesh] = reference_geometry(f"{mesh}.stl")
    belief = PoseBelief(rpy_matrix(mean), cov, "G")
    result = grasp_update(
        _GEOMETRY[mesh], belief, rpy_matrix(gripper), mode="linear", tolerances=Tolerances.reference(),
        legacy_x_closing=True,
    )
    if message is not None:
        assert result.belief is None and result.reasons == (message,)
        return
    assert result.belief is not None, result.reasons
    assert_close(matrix_rpy(result.belief.mean), mean_out)
    assert_close(result.belief.cov, cov_out)
