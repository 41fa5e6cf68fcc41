"""Calibrated pinhole camera for the Look action (ALGORITHMS.md §2.5).

Frames: W world (z up); C camera, OpenCV/Drake convention (+z optical axis forward, +x right, +y down).
Pixels: (u, v) = (column, row); integer coordinates are pixel centres (OpenCV convention), so the
principal point (cx, cy) and the projected points share one coordinate system. No lens distortion.

Extrinsics are either given (``X_WC``) or solved from >= 3 world/image correspondences with
:meth:`PinholeCamera.from_calibration_points`. Three points admit up to four exact (P3P) solutions;
the candidates are disambiguated by a plausibility rule (camera centre above the table plane) or by
closeness to a known initial guess, and an ambiguity is an error, never a silent pick.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import brentq, least_squares
from scipy.spatial.transform import Rotation

from uamp_drake.belief import validate_pose
from uamp_drake.errors import UampError

__all__ = [
    "CalibrationError",
    "PinholeCamera",
    "default_camera",
    "p3p_candidates",
    "reference_camera",
]


class CalibrationError(UampError):
    """The camera extrinsics cannot be determined (uniquely) from the given correspondences."""


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole camera: intrinsics in pixels, image size, and the camera pose X_WC (camera in world).

    Parameters
    ----------
    fx, fy, cx, cy : focal lengths and principal point [px].
    width, height : image size [px].
    X_WC : (4,4) pose of the camera frame C in the world W [m].
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    X_WC: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        X = validate_pose(self.X_WC, "X_WC", error=ValueError).copy()
        X.setflags(write=False)
        object.__setattr__(self, "X_WC", X)

    # ------------------------------------------------------------------ basic properties
    @property
    def K(self) -> np.ndarray:
        """(3,3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def X_CW(self) -> np.ndarray:
        """(4,4) world pose expressed in the camera frame (world -> camera)."""
        R = self.X_WC[:3, :3]
        X = np.eye(4)
        X[:3, :3] = R.T
        X[:3, 3] = -R.T @ self.X_WC[:3, 3]
        return X

    @property
    def center_W(self) -> np.ndarray:
        """(3,) optical centre in the world [m]."""
        return self.X_WC[:3, 3].copy()

    @property
    def optical_axis_W(self) -> np.ndarray:
        """(3,) unit optical axis (+z_C) in the world."""
        return self.X_WC[:3, 2].copy()

    @property
    def full_roi(self) -> tuple[int, int, int, int]:
        """The whole image as an ROI (top, bottom, left, right)."""
        return (0, self.height, 0, self.width)

    def point_in_front(self, distance: float) -> np.ndarray:
        """(3,) world point ``distance`` metres in front of the camera on its optical axis."""
        if not distance > 0:
            raise ValueError(f"distance must be positive (in front of the camera), got {distance}")
        return self.X_WC[:3, 3] + distance * self.X_WC[:3, 2]

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera with an image ``factor`` times the size (e.g. 0.25 for a fast preview).

        Pixel centres are kept consistent: u' + 0.5 = factor (u + 0.5).
        """
        if not factor > 0:
            raise ValueError(f"scale factor must be positive, got {factor}")
        return replace(
            self,
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            width=max(1, int(round(self.width * factor))),
            height=max(1, int(round(self.height * factor))),
        )

    def with_pose(self, X_WC: np.ndarray) -> PinholeCamera:
        """The same intrinsics at another pose."""
        return replace(self, X_WC=np.asarray(X_WC, dtype=float))

    # ------------------------------------------------------------------ projection
    def project(self, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Parameters
        ----------
        p_W : (..., 3) points in the world [m].

        Returns
        -------
        uv : (..., 2) pixel coordinates (column, row) [px]; meaningless where depth <= 0.
        depth : (...,) z in the camera frame [m]; positive in front of the camera.
        """
        p_W = np.asarray(p_W, dtype=float)
        if p_W.shape[-1] != 3:
            raise ValueError(f"points must have a last axis of size 3, got shape {p_W.shape}")
        X_CW = self.X_CW
        p_C = p_W @ X_CW[:3, :3].T + X_CW[:3, 3]
        return self.project_camera_frame(p_C)

    def project_camera_frame(self, p_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project points given in the camera frame; see :meth:`project`."""
        z = p_C[..., 2]
        safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
        u = self.fx * p_C[..., 0] / safe + self.cx
        v = self.fy * p_C[..., 1] / safe + self.cy
        return np.stack([u, v], axis=-1), z

    # ------------------------------------------------------------------ constructors
    @classmethod
    def look_at(
        cls,
        eye_W: Sequence[float],
        target_W: Sequence[float],
        *,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        up_W: Sequence[float] = (0.0, 0.0, 1.0),
    ) -> PinholeCamera:
        """Camera at ``eye_W`` whose optical axis points at ``target_W``; image "up" towards ``up_W``."""
        eye = np.asarray(eye_W, dtype=float)
        z = np.asarray(target_W, dtype=float) - eye
        if np.linalg.norm(z) < 1e-9:
            raise ValueError("look_at: eye and target coincide")
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(up_W, dtype=float))  # right = forward x up (y_C points down)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError("look_at: the up vector is parallel to the optical axis")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        X = np.eye(4)
        X[:3, :3] = np.column_stack([x, y, z])
        X[:3, 3] = eye
        return cls(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height, X_WC=X)

    @classmethod
    def from_calibration_points(
        cls,
        points_W: np.ndarray,
        pixels: np.ndarray,
        intrinsics: Mapping[str, float],
        *,
        initial_guess: np.ndarray | None = None,
        min_center_z: float | None = 0.0,
    ) -> PinholeCamera:
        """Solve the extrinsics from >= 3 world/image correspondences.

        Parameters
        ----------
        points_W : (n,3) calibration points in the world [m], n >= 3, not collinear.
        pixels : (n,2) their image coordinates (column, row) [px].
        intrinsics : mapping with fx, fy, cx, cy, width, height.
        initial_guess : optional (4,4) X_WC; with 3 points the P3P candidate nearest to it is chosen,
            with more points it seeds the least-squares refinement.
        min_center_z : plausibility rule for 3 points: keep only candidates whose optical centre is
            above this world height (a camera in a cell looks at the table from above; the mirror
            solution is typically below the table). ``None`` disables the rule.

        Raises
        ------
        CalibrationError
            If no candidate is plausible, or if several remain and no ``initial_guess`` decides.
        """
        P = np.asarray(points_W, dtype=float)
        uv = np.asarray(pixels, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or uv.shape != (P.shape[0], 2):
            raise ValueError(f"need (n,3) points and (n,2) pixels, got {P.shape} and {uv.shape}")
        if P.shape[0] < 3:
            raise CalibrationError(f"at least 3 correspondences are needed, got {P.shape[0]}")
        if np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0])) < 1e-12:
            raise CalibrationError("the first three calibration points are collinear")
        missing = {"fx", "fy", "cx", "cy", "width", "height"} - set(intrinsics)
        if missing:
            raise ValueError(f"intrinsics lack {sorted(missing)}")
        cam = cls(**{k: intrinsics[k] for k in ("fx", "fy", "cx", "cy", "width", "height")})
        if initial_guess is not None:
            initial_guess = validate_pose(initial_guess, "initial_guess", error=ValueError)

        candidates = p3p_candidates(P[:3], uv[:3], cam.K)
        if not candidates:
            raise CalibrationError("P3P has no real solution for these correspondences")
        if P.shape[0] > 3:
            # Extra points decide among the P3P candidates (or the initial guess seeds the fit).
            seeds = [initial_guess] if initial_guess is not None else candidates
            errs = [cam.with_pose(X)._reprojection_rms(P, uv) for X in seeds]
            X_best = _refine(cam, P, uv, seeds[int(np.argmin(errs))])
            return cam.with_pose(X_best)

        if initial_guess is not None:
            dists = [_pose_distance(X, initial_guess) for X in candidates]
            return cam.with_pose(candidates[int(np.argmin(dists))])
        plausible = [X for X in candidates if min_center_z is None or X[2, 3] > min_center_z]
        if not plausible:
            raise CalibrationError(
                f"none of the {len(candidates)} P3P solutions has its optical centre above "
                f"z = {min_center_z} m; pass initial_guess"
            )
        if len(plausible) > 1:
            centres = ", ".join(np.array2string(X[:3, 3], precision=4) for X in plausible)
            raise CalibrationError(
                f"{len(plausible)} plausible P3P solutions (optical centres {centres}); "
                "3 points cannot decide: pass initial_guess or a 4th point"
            )
        return cam.with_pose(plausible[0])

    def _reprojection_rms(self, P: np.ndarray, uv: np.ndarray) -> float:
        proj, depth = self.project(P)
        if np.any(depth <= 0):
            return np.inf
        return float(np.sqrt(np.mean(np.sum((proj - uv) ** 2, axis=1))))

    def reprojection_error(self, points_W: np.ndarray, pixels: np.ndarray) -> float:
        """RMS reprojection error [px] of world points against their measured pixels."""
        return self._reprojection_rms(np.asarray(points_W, float), np.asarray(pixels, float))


def _pose_distance(A: np.ndarray, B: np.ndarray) -> float:
    """Translation distance [m] plus rotation angle [rad] between two poses (for ranking only)."""
    dR = A[:3, :3].T @ B[:3, :3]
    angle = np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0))
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3]) + angle)


def _refine(cam: PinholeCamera, P: np.ndarray, uv: np.ndarray, X_WC0: np.ndarray) -> np.ndarray:
    """Least-squares reprojection refinement of X_WC (rotation vector + translation of X_CW)."""
    X_CW0 = cam.with_pose(X_WC0).X_CW

    def pose(x: np.ndarray) -> np.ndarray:
        X = np.eye(4)
        X[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
        X[:3, 3] = x[3:]
        return X

    def residual(x: np.ndarray) -> np.ndarray:
        X_CW = pose(x)
        proj, _ = cam.project_camera_frame(P @ X_CW[:3, :3].T + X_CW[:3, 3])
        return (proj - uv).ravel()

    x0 = np.concatenate([Rotation.from_matrix(X_CW0[:3, :3]).as_rotvec(), X_CW0[:3, 3]])
    sol = least_squares(residual, x0, method="lm" if residual(x0).size >= 6 else "trf")
    return np.linalg.inv(pose(sol.x))


def _kabsch(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(4,4) rigid X with B ≈ X·A for corresponding rows of (n,3) arrays A, B."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = cb - R @ ca
    return X


def p3p_candidates(points_W: np.ndarray, pixels: np.ndarray, K: np.ndarray) -> list[np.ndarray]:
    """All exact camera poses X_WC (up to 4) that project three world points onto three pixels.

    Solves the three law-of-cosines equations for the depths along the bearing rays by a
    one-dimensional root search over the first depth (every sign branch, bracketed on a dense
    grid, then Brent), and recovers each pose with a 3-point Kabsch fit.
    """
    P = np.asarray(points_W, dtype=float)[:3]
    uv = np.asarray(pixels, dtype=float)[:3]
    rays = np.linalg.solve(K, np.column_stack([uv, np.ones(3)]).T).T
    f = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    a, b, c = (np.linalg.norm(P[1] - P[2]), np.linalg.norm(P[0] - P[2]), np.linalg.norm(P[0] - P[1]))
    cos_a, cos_b, cos_g = f[1] @ f[2], f[0] @ f[2], f[0] @ f[1]
    s1_max = min(c / np.sqrt(max(1 - cos_g**2, 1e-300)), b / np.sqrt(max(1 - cos_b**2, 1e-300)))

    def depths(s1, e2: int, e3: int):
        s2 = s1 * cos_g + e2 * np.sqrt(np.maximum(c**2 - s1**2 * (1 - cos_g**2), 0.0))
        s3 = s1 * cos_b + e3 * np.sqrt(np.maximum(b**2 - s1**2 * (1 - cos_b**2), 0.0))
        return s2, s3

    def residual(s1, e2: int, e3: int):
        s2, s3 = depths(s1, e2, e3)
        return (s2**2 + s3**2 - 2 * s2 * s3 * cos_a - a**2) / a**2

    grid = np.linspace(1e-9, s1_max, 20001)
    solutions: list[np.ndarray] = []
    for e2 in (1, -1):
        for e3 in (1, -1):
            r = residual(grid, e2, e3)
            for i in np.flatnonzero(np.sign(r[:-1]) * np.sign(r[1:]) <= 0):
                if r[i] == 0.0 and i > 0 and r[i - 1] == 0.0:
                    continue
                s1 = brentq(residual, grid[i], grid[i + 1], args=(e2, e3), xtol=1e-15)
                s2, s3 = depths(s1, e2, e3)
                if min(s1, s2, s3) <= 0:
                    continue
                Q_C = np.array([s1, s2, s3])[:, None] * f
                X_CW = _kabsch(P, Q_C)
                X_WC = np.linalg.inv(X_CW)
                if not any(np.allclose(X_WC, S, atol=1e-7) for S in solutions):
                    solutions.append(X_WC)
    # Keep exact solutions only (Kabsch on a spurious branch would not reproduce the pixels).
    out = []
    for X_WC in solutions:
        X_CW = np.linalg.inv(X_WC)
        q = P @ X_CW[:3, :3].T + X_CW[:3, 3]
        proj = (q @ K.T)[:, :2] / q[:, 2:3]
        if np.all(q[:, 2] > 0) and np.max(np.abs(proj - uv)) < 1e-3:
            out.append(X_WC)
    return out


# ---------------------------------------------------------------------- cameras of the cell
_REFERENCE_CONFIG = {
    "calibration_object_points": [
        [-0.369, -0.16, 0.0289],
        [-0.393, -0.1374, 0.0135],
        [-0.3676, -0.1147, 0.0288],
    ],
    "calibration_image_points": [
        [1096.40710449, 663.35202026],
        [1204.28242493, 740.49017334],
        [1363.73980713, 666.20413208],
    ],
    "camera_fx": 1386.4278564453125,
    "camera_fy": 1386.4278564453125,
    "camera_cx": 980.115173398438,
    "camera_cy": 534.3704833984375,
    "image_width": 1920,
    "image_height": 1080,
}


def _intrinsics(config: Mapping) -> dict[str, float]:
    return {
        "fx": float(config["camera_fx"]),
        "fy": float(config["camera_fy"]),
        "cx": float(config["camera_cx"]),
        "cy": float(config["camera_cy"]),
        "width": int(config["image_width"]),
        "height": int(config["image_height"]),
    }


def reference_camera(config: Mapping | str | Path | None = None) -> PinholeCamera:
    """The authors' calibrated camera from ``estimator_config.yaml`` (or its released numbers).

    Solved from the 3 configured correspondences; the plausible P3P solution (S0 of ALGORITHMS.md
    §2.5, optical centre ≈ (-0.132, -0.183, 0.040) m, looking along ≈ -x_W) is selected by the
    "centre above the table" rule.
    """
    if config is None:
        config = _REFERENCE_CONFIG
    elif isinstance(config, str | Path):
        config = yaml.safe_load(Path(config).read_text())
    return PinholeCamera.from_calibration_points(
        np.asarray(config["calibration_object_points"], float),
        np.asarray(config["calibration_image_points"], float),
        _intrinsics(config),
    )


#: Presentation point of the default camera [m, world]: parts are shown to the camera here.
DEFAULT_LOOK_TARGET_W = np.array([0.30, 0.0, 0.30])


def default_camera() -> PinholeCamera:
    """A fixed camera of our cell: the reference intrinsics (1920x1080, f = 1386 px), mounted at
    (0.30, -0.35, 0.35) m and looking at the presentation point (0.30, 0.00, 0.30) m.

    The presentation point is 30 cm above the table (z = 0), so a part shown to the camera by the
    gripper stays clear of the table, and 35 cm from the lens, where a 10 cm part covers ~400 px.
    """
    i = _intrinsics(_REFERENCE_CONFIG)
    return PinholeCamera.look_at(
        (0.30, -0.35, 0.35),
        DEFAULT_LOOK_TARGET_W,
        fx=i["fx"],
        fy=i["fy"],
        cx=i["cx"],
        cy=i["cy"],
        width=i["width"],
        height=i["height"],
    )
