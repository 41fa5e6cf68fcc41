"""Touch particle filter: likelihood, refit, starvation, numpy vs Drake, planner candidates."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from uamp_drake import se3
from uamp_drake.actions.touch import touch_candidates, touch_likelihood, touch_update
from uamp_drake.belief import LikelihoodSumZeroError, PoseBelief, SingleParticleError
from uamp_drake.part import Part
from uamp_drake.scene_query import Environment


@pytest.fixture(scope="module")
def part() -> Part:
    return Part.from_mesh(trimesh.creation.box((0.06, 0.04, 0.02)), units="m", name="box")


TOP_DOWN = se3.make_pose(se3.rot_y(np.pi / 2), [0.0, 0.0, 0.05])  # x_G points down


def _belief(std_t=0.003, std_r=0.03) -> PoseBelief:
    return PoseBelief.from_std(np.eye(4), std_t, std_r, "G")


def test_likelihood_rules():
    d = np.array([[0.001, 0.5], [-0.001, 0.5], [0.003, 0.5], [0.0, -0.01]])
    np.testing.assert_array_equal(touch_likelihood(d, 0), [1, 0, 0, 0])
    np.testing.assert_array_equal(touch_likelihood(d, 0, reject_other_penetration=False), [1, 0, 0, 1])
    smooth = touch_likelihood(d, 0, likelihood="smooth")
    assert smooth[0] == pytest.approx(np.exp(-0.125)) and smooth[1] == 0 and 0 < smooth[2] < smooth[0]
    with pytest.raises(ValueError, match="likelihood"):
        touch_likelihood(d, 0, likelihood="gauss")


@pytest.mark.parametrize("backend", ["drake", "numpy"])
def test_touch_pulls_the_belief_onto_the_contact(part, backend):
    # true part 4 mm lower in G than believed; the gripper stops where the true part touches z=0
    truth = se3.make_pose(translation=[0.004, 0.0, 0.0])  # +x_G is down
    X_WG = TOP_DOWN.copy()
    X_WG[2, 3] = 0.03 + 0.004 - 0.0001  # believed bottom 3 cm below G, 0.1 mm clearance at the truth
    res = touch_update(part, _belief(), X_WG, environment=Environment.table(), observation="ground",
                       n_particles=400, rng=np.random.default_rng(0), backend=backend)
    assert res.valid and res.belief.frame == "G"
    err_before = abs(_belief().error_twist(truth)[0])
    err_after = abs(res.belief.error_twist(truth)[0])
    # accepted particles float 0..2 mm above the table: the posterior is within the 2 mm window
    assert err_after < 0.002 and err_after < 0.5 * err_before
    assert res.belief.cov[0, 0] < 0.3 * _belief().cov[0, 0]


def test_drake_and_numpy_backends_agree(part):
    kw = dict(environment=Environment.table(), n_particles=200, backend="drake")
    X_WG = TOP_DOWN.copy()
    X_WG[2, 3] = 0.03
    a = touch_update(part, _belief(), X_WG, rng=np.random.default_rng(5), **kw)
    b = touch_update(part, _belief(), X_WG, rng=np.random.default_rng(5), **{**kw, "backend": "numpy"})
    np.testing.assert_allclose(a.belief.mean, b.belief.mean, atol=1e-9)
    np.testing.assert_allclose(a.belief.cov, b.belief.cov, atol=1e-12)


def test_starvation_is_typed_and_retry_helps(part):
    X_WG = TOP_DOWN.copy()
    X_WG[2, 3] = 0.03
    tight = _belief(0.02, 0.2)
    rng = np.random.default_rng(2)
    with pytest.raises((LikelihoodSumZeroError, SingleParticleError)):
        for _ in range(20):  # 10 particles against a 2 mm window of a 2 cm belief starve quickly
            touch_update(part, tight, X_WG, environment=Environment.table(), n_particles=3, rng=rng)
    res = touch_update(part, tight, X_WG, environment=Environment.table(), n_particles=3,
                       rng=np.random.default_rng(2), max_particles=3 * 2**10)
    assert res.belief is not None and res.n_particles > 3
    far = TOP_DOWN.copy()
    far[2, 3] = 1.0  # 1 m above the table: nothing can touch
    with pytest.raises(LikelihoodSumZeroError, match="sum of likelihoods is 0"):
        touch_update(part, _belief(), far, environment=Environment.table(), observation="ground",
                     n_particles=50, rng=rng, max_particles=200)


def test_input_checks(part):
    env = Environment.table()
    with pytest.raises(ValueError, match="frame 'G'"):
        touch_update(part, PoseBelief(np.eye(4), np.eye(6) * 1e-6, "W"), TOP_DOWN, environment=env,
                     rng=np.random.default_rng())
    with pytest.raises(KeyError, match="not in the environment"):
        touch_update(part, _belief(), TOP_DOWN, environment=env, observation="box",
                     rng=np.random.default_rng())


def test_candidates_put_a_lowest_vertex_on_the_support(part):
    b = PoseBelief(se3.xyzrpy_to_matrix(np.array([0.0, 0, 0, 0.2, 0.1, 0.3])), np.diag([1e-5] * 3 + [1e-3] * 3),
                   "G")
    cands = touch_candidates(part, b, TOP_DOWN, support_z=0.02, n_max=5, rng=np.random.default_rng(0))
    assert len(cands) == 5
    for X in cands:
        X_WO = X @ b.mean
        z = (part.hull_vertices @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2]
        assert z.min() == pytest.approx(0.02, abs=1e-12)
        assert np.sort(z)[1] > 0.02 + 1e-4  # a single lowest vertex (a corner of the box)
        assert se3.is_rotation(X[:3, :3])
    all_c = touch_candidates(part, b, TOP_DOWN, n_max=100, rng=np.random.default_rng(0))
    assert len(all_c) == len(part.hull_vertices) == 8


def test_planner_touch_reduces_uncertainty(part):
    b = PoseBelief(np.eye(4), np.diag([1e-5] * 3 + [1e-3] * 3), "G")
    rng = np.random.default_rng(1)
    cands = touch_candidates(part, b, TOP_DOWN, support_z=0.0, rng=rng)
    env = Environment.table(0.0)  # the contact surface is where the candidate puts the vertex
    ratios = []
    for X in cands:
        # the expected observation: the mean particle touches (d = 0) and is accepted
        assert touch_likelihood(np.array([[0.0]]), 0)[0] == 1.0
        res = touch_update(part, b, X, environment=env, n_particles=200, rng=rng)
        ratios.append(res.belief.score() / b.score())
    assert np.median(ratios) < 0.9 and min(ratios) < 0.8
