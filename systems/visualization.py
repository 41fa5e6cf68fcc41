"""Meshcat display of the belief estimator's belief beside the simulated part (`BeliefVisualizer`).

The mean is a translucent orange copy of the part with a triad, ``n_ghosts`` particles sampled from the belief are
faint copies; a held belief (frame G) is carried by the gripper's tip frame. `uamp_drake.systems.plan_executor`
adds it to the execution diagram when given a Meshcat. Frames: W world, G gripper tip, O part.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, Mesh, Meshcat, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context, LeafSystem
from uamp_drake.systems.estimator import EstimatorState
from uamp_drake.systems.station import Station

from uamp_drake.belief import PoseBelief

#: The gripper's 180° roll about x_G as a 4x4 matrix (a flipped grasp carries the ghosts rolled).
_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


class BeliefVisualizer(LeafSystem):
    """Draws the estimator's belief in Meshcat: mean (translucent part + triad) and particle ghosts.

    Periodic publish (``period`` s) reading the ``estimate`` input and the gripper body pose (for a held belief);
    ghosts are resampled only when the estimate changes. Poses are recorded when the Meshcat is recording.
    """

    def __init__(self, meshcat: Meshcat, mesh_file: str | Path, station: Station, *, n_ghosts: int = 8,
                 period: float = 1 / 32, prefix: str = "belief", seed: int = 0) -> None:
        super().__init__()
        self.set_name("belief_visualizer")
        self.meshcat, self.prefix, self.n_ghosts, self.seed = meshcat, prefix, int(n_ghosts), seed
        plant = station.plant
        tip = station.tip_frame
        self._gripper_body_index = int(tip.body().index())
        self._X_BG = tip.GetFixedPoseInBodyFrame().GetAsMatrix4()
        self._estimate = self.DeclareAbstractInputPort("estimate", AbstractValue.Make(
            EstimatorState(PoseBelief(np.eye(4), np.eye(6) * 1e-6, "W"), np.eye(4), False)))
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        del plant
        shape = Mesh(str(mesh_file))
        meshcat.SetObject(f"{prefix}/mean/part", shape, Rgba(1.0, 0.55, 0.0, 0.55))
        for axis, rgba, X in (
            ("x", Rgba(1, 0, 0, 1), RigidTransform(_rot(1, np.pi / 2), [0.02, 0, 0])),
            ("y", Rgba(0, 1, 0, 1), RigidTransform(_rot(0, -np.pi / 2), [0, 0.02, 0])),
            ("z", Rgba(0, 0, 1, 1), RigidTransform([0, 0, 0.02])),
        ):
            meshcat.SetObject(f"{prefix}/mean/triad/{axis}", Cylinder(0.0015, 0.04), rgba)
            meshcat.SetTransform(f"{prefix}/mean/triad/{axis}", X)
        for i in range(self.n_ghosts):
            meshcat.SetObject(f"{prefix}/ghosts/{i}/part", shape, Rgba(1.0, 0.55, 0.0, 0.12))
        self._cache: tuple[int, np.ndarray] | None = None  # (id of the estimate, (n_ghosts, 4,4) relative poses)
        self._recording = False
        self.flip = False  # the held part's grasp was executed rolled 180° about x_G (set by the executor)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def _publish(self, context: Context) -> None:
        estimate: EstimatorState = self._estimate.Eval(context)
        if self._cache is None or self._cache[0] != id(estimate):
            rng = np.random.default_rng([self.seed, len(estimate.updates)])
            samples = estimate.belief.sample(self.n_ghosts, rng) if self.n_ghosts else np.zeros((0, 4, 4))
            self._cache = (id(estimate), samples)
            self._estimate_ref = estimate  # keep the object alive so that its id stays unique
        samples = self._cache[1]
        X_frame = np.eye(4)
        if estimate.grasped:
            X_WB = self._body_poses.Eval(context)[self._gripper_body_index].GetAsMatrix4()
            X_frame = X_WB @ self._X_BG @ (_FLIP if self.flip else np.eye(4))
        when = context.get_time() if self._recording else None
        self.meshcat.SetTransform(f"{self.prefix}/mean", RigidTransform(X_frame @ estimate.belief.mean), when)
        for i, X in enumerate(samples):
            self.meshcat.SetTransform(f"{self.prefix}/ghosts/{i}", RigidTransform(X_frame @ X), when)

    def set_recording(self, on: bool) -> None:
        """Pass ``time_in_recording`` to Meshcat (sim time) while the Meshcat records."""
        self._recording = bool(on)


def _rot(axis: int, angle: float) -> RotationMatrix:
    return [RotationMatrix.MakeXRotation, RotationMatrix.MakeYRotation, RotationMatrix.MakeZRotation][axis](angle)
