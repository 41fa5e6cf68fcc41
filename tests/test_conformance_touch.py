"""Replay of the reference touch vector touch_input_gearmotor_1.txt (ALGORITHMS.md §8.4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uamp_drake import se3
from uamp_drake.actions.touch import touch_update
from uamp_drake.belief import LikelihoodSumZeroError, PoseBelief, SingleParticleError
from uamp_drake.part import Part
from uamp_drake.scene_query import Environment

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VECTORS = SHARED / "reference_vectors"


@pytest.mark.skipif(not (VECTORS / "touch_input_gearmotor_1.txt").exists(), reason="no shared vectors")
@pytest.mark.parametrize("seed", [0, 1])
def test_touch_sequence_converges_to_answer(seed):
    part = Part.from_mesh(VECTORS / "CAD" / "gearmotor.stl", units="mm", name="gearmotor")
    lines = (VECTORS / "touch_input_gearmotor_1.txt").read_text().split("\n")
    answer = np.array(lines[0].split(), dtype=float)
    rows = np.array([r.split() for r in lines[1:] if r.strip()], dtype=float)
    assert rows.shape == (10, 8)
    belief = PoseBelief(np.eye(4), np.diag([0.001] * 3 + [0.0087] * 3), "G")
    rng = np.random.default_rng(seed)
    env = Environment.reference()
    for row in rows:
        X_WG = se3.make_pose(Rotation.from_quat(row[4:8]).as_matrix(), row[1:4])  # quaternion x,y,z,w
        try:
            # Reference semantics: only the touched body is checked (its box touches have the part inside
            # the ground box); 4 convex slabs, because the hull alone overlaps the box by 0.15 mm at the
            # true pose of row 3 where the real mesh is 0.1 mm away.
            belief = touch_update(part, belief, X_WG, environment=env,
                                  observation=("ground", "box")[int(row[0])], n_particles=1000, rng=rng,
                                  n_slabs=4, reject_other_penetration=False).belief
        except (LikelihoodSumZeroError, SingleParticleError):
            pass  # the reference test allows these two messages and keeps the belief
    np.testing.assert_array_less(np.abs(belief.mean[:3, 3] - answer[:3]), 0.002)
