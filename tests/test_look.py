"""Look: compiled rasteriser vs Drake VTK, pixel rule, fused IoU, IoU filter on synthetic scenes, candidates, photo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uamp_drake import se3
from uamp_drake.actions import look as look_module
from uamp_drake.actions.look import (
    DrakeSilhouetteRenderer,
    Silhouette,
    auto_roi,
    iou,
    look_candidates,
    look_update,
    render_silhouettes,
    silhouette_from_image,
)
from uamp_drake.belief import BeliefError, PoseBelief
from uamp_drake.camera import PinholeCamera, default_camera, reference_camera
from uamp_drake.part import Part

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CAD = SHARED / "reference_vectors" / "CAD" / "gearmotor.stl"
pytestmark = pytest.mark.skipif(not CAD.exists(), reason="shared reference CAD not available")


@pytest.fixture(scope="module")
def part() -> Part:
    return Part.from_mesh(CAD, units="mm", name="gearmotor")


@pytest.fixture(scope="module")
def cam():
    return default_camera().scaled(0.5)


def _presenting(part, cam) -> np.ndarray:
    return se3.make_pose(se3.rot_z(0.3), cam.point_in_front(0.35) - se3.rot_z(0.3) @ part.cog)


def test_silhouette_matches_drake_vtk(part, cam):
    rng = np.random.default_rng(0)
    X_WG = _presenting(part, cam)
    X_WO = se3.exp(rng.normal(size=(4, 6)) * [0.01, 0.01, 0.01, 0.5, 0.5, 0.5]) @ X_WG
    roi = auto_roi(part, X_WG, cam, margin=1.0)
    ours = render_silhouettes(part, X_WO, cam, roi)
    drake = DrakeSilhouetteRenderer(part, cam).render(X_WO, roi)
    assert ours.sum() > 5000
    scores = np.array([iou(ours[i : i + 1], drake[i])[0] for i in range(len(X_WO))])
    assert np.all(scores > 0.99), scores


class _Triangles:
    """A bare mesh: ``vertices`` (V,3) [m] and ``faces`` (F,3)."""

    def __init__(self, vertices, faces) -> None:
        self.vertices = np.asarray(vertices, dtype=float)
        self.faces = np.asarray(faces)


def _unit_camera(width: int = 8, height: int = 8) -> PinholeCamera:
    return PinholeCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=width, height=height)  # z = 1: (u, v) = (x, y)


def test_pixel_centre_rule_edges_included_and_roi_crop():
    # right triangle (0,0), (0,4), (4,0) in pixels, wound to face the camera: centres (c, r) with c + r <= 4
    tri = _Triangles([[0, 0, 1], [0, 4, 1], [4, 0, 1], [0, 0, 2]], [[0, 1, 2]])
    cam = _unit_camera()
    r, c = np.mgrid[0:8, 0:8]
    expected = (r + c) <= 4
    full = render_silhouettes(tri, np.eye(4), cam)
    assert full.shape == (1, 8, 8) and full.sum() == 15
    np.testing.assert_array_equal(full[0], expected)
    np.testing.assert_array_equal(render_silhouettes(tri, np.eye(4), cam, (1, 8, 2, 7))[0], expected[1:8, 2:7])
    back = _Triangles(tri.vertices, [[0, 2, 1]])  # same triangle turned away from the camera
    assert not render_silhouettes(back, np.eye(4), cam).any()
    shifted = se3.make_pose(translation=[-0.5, -0.5, 0.0])  # every centre strictly inside or outside now
    np.testing.assert_array_equal(render_silhouettes(tri, shifted, cam)[0], (r + c) <= 3)
    nan_pose = np.eye(4)
    nan_pose[0, 3] = np.nan
    assert not render_silhouettes(tri, nan_pose, cam).any()


def test_bad_meshes_are_rejected():
    cam = _unit_camera()
    with pytest.raises(ValueError, match="index outside"):
        render_silhouettes(_Triangles(np.eye(3) + [0, 0, 1], [[0, 1, 3]]), np.eye(4), cam)
    with pytest.raises(ValueError, match=r"\(F,3\)"):
        render_silhouettes(_Triangles(np.eye(3) + [0, 0, 1], [[0, 1]]), np.eye(4), cam)
    with pytest.raises(ValueError, match=r"\(V,3\)"):
        render_silhouettes(_Triangles(np.eye(3)[:, :2], [[0, 1, 2]]), np.eye(4), cam)


def test_fused_iou_equals_iou_of_rendered_masks(part, cam):
    """look_update's weights (counted without masks) are iou(render_silhouettes(...)) exactly, also for
    silhouettes cut by the ROI and for an empty observation."""
    rng = np.random.default_rng(5)
    X_WG = _presenting(part, cam)
    prior = PoseBelief.from_std(np.eye(4), 0.01, 0.3, "G")
    roi = auto_roi(part, X_WG, cam, margin=0.0)
    cut = (roi[0] + (roi[1] - roi[0]) // 3, roi[1], roi[2], roi[3] - (roi[3] - roi[2]) // 4)
    X_WO = X_WG @ prior.sample(12, rng)
    p_C, uv = look_module._pixels(part, X_WO, cam)
    faces = look_module._mesh_faces(part)
    for r in (roi, cut):
        masks = render_silhouettes(part, X_WO, cam, r)
        crop = render_silhouettes(part, X_WO, cam)[:, r[0] : r[1], r[2] : r[3]]
        np.testing.assert_array_equal(masks, crop)
        for observed in (masks[0], np.zeros_like(masks[0])):
            obs = Silhouette(observed, r)
            fused = look_module._silhouette_iou(p_C, uv, faces, obs)
            np.testing.assert_array_equal(fused, iou(masks, observed))
        assert 0.0 < iou(masks, masks[0]).min() < 1.0


def test_silhouette_from_image_channels_and_roi():
    img = np.full((20, 30, 3), 255, np.uint8)
    img[5:10, 10:20] = (0, 0, 200)  # BGR red: grey 0.299*200 = 60 -> dark
    s = silhouette_from_image(img, (0, 20, 5, 25))
    assert s.mask.shape == (20, 20) and s.mask.sum() == 50
    as_rgb = silhouette_from_image(img, channel_order="rgb")  # read as RGB: blue 200 -> grey 23 -> dark
    assert as_rgb.mask.sum() == 50
    img[5:10, 10:20] = (200, 0, 0)  # BGR blue: grey 23
    img[0, 0] = (100, 100, 100)
    assert silhouette_from_image(img).mask.sum() == 51  # threshold 100 is inclusive
    with pytest.raises(ValueError, match="outside"):
        silhouette_from_image(img, (0, 30, 0, 30))
    with pytest.raises(ValueError, match="does not match"):
        Silhouette(np.zeros((3, 3), bool), (0, 4, 0, 3))


@pytest.mark.parametrize("offset", [(0.004, 0, 0, 0, 0, 0), (0, 0, -0.003, 0, 0, 0.05)])
def test_synthetic_look_moves_mean_to_truth_and_shrinks_covariance(part, cam, offset):
    X_WG = _presenting(part, cam)
    prior = PoseBelief.from_std(np.eye(4), 0.004, 0.05, "G")
    truth_GO = se3.exp(np.array(offset))
    roi = auto_roi(part, X_WG, cam)
    obs = Silhouette(render_silhouettes(part, X_WG @ truth_GO, cam, roi)[0], roi)
    # a silhouette observes the image-plane translation (x_C, y_C), not the depth
    plane_G = X_WG[:3, :3].T @ cam.X_WC[:3, :2]

    def plane_error(belief):
        return np.linalg.norm(belief.error_twist(truth_GO)[:3] @ plane_G)

    res = look_update(part, prior, X_WG, camera=cam, observation=obs, n_particles=300,
                      rng=np.random.default_rng(1), sharpness=8.0)
    assert plane_error(res.belief) < 0.7 * plane_error(prior)
    assert res.belief.score() < 0.9 * prior.score()  # roll about the motor axis stays unobservable
    # reference weights (raw IoU) move the same way, more gently
    soft = look_update(part, prior, X_WG, camera=cam, observation=obs, n_particles=300,
                       rng=np.random.default_rng(1))
    assert soft.belief.score() < prior.score()
    assert plane_error(soft.belief) < plane_error(prior)


def test_planning_look_candidates_in_front_and_reduce(part, cam):
    prior = PoseBelief(np.eye(4), np.diag([1e-5] * 3 + [1e-3] * 3), "G")
    X_WG = se3.make_pose(se3.rot_y(np.pi / 2), [0.3, 0.0, 0.1])
    cands = look_candidates(part, prior, X_WG, camera=cam)
    assert len(cands) == 4
    for X in cands:
        c_W = (X @ prior.mean)[:3, :3] @ part.cog + (X @ prior.mean)[:3, 3]
        np.testing.assert_allclose(c_W, cam.point_in_front(0.35), atol=1e-12)
        _, depth = cam.project(part.vertices @ (X @ prior.mean)[:3, :3].T + (X @ prior.mean)[:3, 3])
        assert depth.min() > 0.25
    scores = [look_update(part, prior, X, camera=cam, n_particles=100, rng=np.random.default_rng(k),
                          sharpness=4.0).belief.score() for k, X in enumerate(cands)]
    assert max(scores) < prior.score()


def test_behind_camera_is_an_error(part, cam):
    prior = PoseBelief(np.eye(4), np.diag([1e-6] * 3 + [1e-4] * 3), "G")
    behind = se3.make_pose(translation=cam.center_W - 0.1 * cam.optical_axis_W - part.cog)
    with pytest.raises(ValueError, match="not in front"):
        look_update(part, prior, behind, camera=cam, rng=np.random.default_rng())
    obs = Silhouette(np.ones((10, 10), bool), (0, 10, 0, 10))
    with pytest.raises(BeliefError, match="sum of likelihoods"):  # every particle is behind: weight 0
        look_update(part, prior, behind, camera=cam, observation=obs, rng=np.random.default_rng())


IMAGES = SHARED / "reference_vectors" / "look_action_images"


@pytest.mark.skipif(not IMAGES.exists(), reason="reference photos not available")
def test_real_photo_smoke():
    """What this shows: the config calibration fits the photo (its calibration pixels sit on the dark
    calibration pins) and the reference ROI yields one dark gripper+gearmotor blob. The gripper-pose CSV
    is missing, so no posterior can be checked on the photos."""
    import matplotlib.image

    img = matplotlib.image.imread(next(iter(sorted(IMAGES.glob("*.jpg")))))
    assert img.shape == (1080, 1920, 3)
    cam = reference_camera()
    assert (cam.width, cam.height) == (1920, 1080)
    obs = silhouette_from_image(img, (50, 660, 1000, 1500), channel_order="rgb")
    assert 0.1 < obs.mask.mean() < 0.6
    full = silhouette_from_image(img, channel_order="rgb").mask
    pins = np.array([[-0.369, -0.16, 0.0289], [-0.393, -0.1374, 0.0135], [-0.3676, -0.1147, 0.0288]])
    uv, depth = cam.project(pins)
    assert np.all(depth > 0)
    for u, v in np.round(uv).astype(int):  # the dark pin bodies start just below their tips
        assert full[v : v + 20, u - 3 : u + 4].any()
        assert not full[v - 20 : v - 5, u - 3 : u + 4].any()  # bright background above the tips
