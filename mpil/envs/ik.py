"""Inverse kinematics of the Panda tool frames with mink (environments.md Sec. 5).

One `DiffIK` serves three uses: the start configuration of an episode (`solve`, iterated to convergence),
the scripted teleop operator and task-space trajectory execution (`step`, one differential-IK QP per control
step that turns a commanded tool pose into a joint target and joint velocity). It works on a kinematic copy
of the arm (7 joints, no objects, no fingers), so objects and fingers never enter the QP.
"""

from __future__ import annotations

import mink
import numpy as np

from mpil.envs.scene import ARM_JOINTS, Tool, compile_xml, panda_xml

# Franka joint velocity limits (rad/s), environments.md Sec. 1.4
QDOT_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
# posture the reference IK pulls towards in its null space (environments.md Sec. 1.5)
NEUTRAL_Q = np.array([0.0, 0.1745, 0.0, -0.8727, 0.0, 1.2217, 0.7854])


class DiffIK:
    """mink differential IK: a FrameTask on `frame` (a site), a PostureTask, configuration and velocity limits.

    Args:
        tool: which Panda tool ("rod" or "gripper"); `frame` must be a site of that model.
        frame: the controlled site, e.g. "rod_tip" or "tcp".
        posture: joint posture (rad) the null space is pulled to, default `NEUTRAL_Q`.
        posture_cost: weight of the posture task relative to the frame task (position cost 1 per m,
            orientation cost `orientation_cost` per rad). Small, because the 7-DoF arm has a 1-D null space
            under a full pose task, and a posture weight of 1e-2 (mink's examples) biases the frame by ~1 mm.
        velocity_scale: fraction of the Franka joint velocity limits `QDOT_MAX` allowed in `step`.
    The QP is solved with daqp. `q` is the IK's own joint state (rad), which `step` integrates.
    """

    def __init__(self, tool: Tool, frame: str, *, posture: np.ndarray | None = None, posture_cost: float = 1e-4,
                 orientation_cost: float = 1.0, velocity_scale: float = 1.0) -> None:
        # Franka's limits, which the reference IK clips to (the simulated arm has the reference's wider ranges)
        self.model = compile_xml(panda_xml(tool, fingers=False, actuated=False, name=f"panda_{tool}_ik",
                                           joint_limits="franka"))
        if self.model.site(frame).id < 0:  # pragma: no cover - model.site raises KeyError first
            raise ValueError(f"frame {frame!r} is not a site of the {tool} Panda")
        if not 0.0 < velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
        self.frame = frame
        self.configuration = mink.Configuration(self.model)
        self.frame_task = mink.FrameTask(frame, "site", position_cost=1.0, orientation_cost=orientation_cost,
                                         lm_damping=1e-2)
        self.posture_task = mink.PostureTask(self.model, cost=posture_cost)
        self.posture = NEUTRAL_Q.copy() if posture is None else np.asarray(posture, dtype=float)
        self.posture_task.set_target(self.posture)
        self.limits = [mink.ConfigurationLimit(self.model),
                       mink.VelocityLimit(self.model, dict(zip(ARM_JOINTS, velocity_scale * QDOT_MAX)))]

    @property
    def q(self) -> np.ndarray:
        """The IK's current joint positions (7,), rad."""
        return self.configuration.q.copy()

    def reset(self, q: np.ndarray) -> None:
        """Set the IK state to joint positions q (7,) rad."""
        self.configuration.update(np.asarray(q, dtype=float))

    def frame_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and quaternion (4,) (w, x, y, z) of the frame at the IK state."""
        pose = self.configuration.get_transform_frame_to_world(self.frame, "site")
        return pose.translation().copy(), pose.rotation().wxyz.copy()

    def _target(self, pos: np.ndarray, quat: np.ndarray) -> None:
        self.frame_task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(np.asarray(quat, float)),
                                                                          np.asarray(pos, float)))

    def step(self, pos: np.ndarray, quat: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One QP towards the target pose: returns the new joint target q (7,) rad and velocity (7,) rad/s.

        The joint velocity respects the limits over `dt` (s), so a far target is approached over several steps.
        """
        self._target(pos, quat)
        v = mink.solve_ik(self.configuration, [self.frame_task, self.posture_task], dt, "daqp", damping=1e-3,
                          limits=self.limits)
        self.configuration.integrate_inplace(v, dt)
        return self.q, v

    def solve(self, pos: np.ndarray, quat: np.ndarray, q0: np.ndarray, *, iterations: int = 50,
              tol: float = 1e-5) -> np.ndarray:
        """Joint positions (7,) rad placing the frame at pose (pos m, quat wxyz), from q0; iterated to `tol`.

        Raises RuntimeError when the error is still above 1e-3 (m, rad) after `iterations` steps.
        """
        self.reset(q0)
        self._target(pos, quat)
        for _ in range(iterations):
            # dt 0.2 s under the velocity limits: steps of at most ~0.4 rad per joint, converging in ~5 steps
            v = mink.solve_ik(self.configuration, [self.frame_task, self.posture_task], 0.2, "daqp",
                              damping=1e-3, limits=self.limits)
            self.configuration.integrate_inplace(v, 0.2)
            if np.linalg.norm(self.frame_task.compute_error(self.configuration)) < tol:
                break
        err = np.linalg.norm(self.frame_task.compute_error(self.configuration))
        if err > 1e-3:
            raise RuntimeError(f"IK did not reach the pose {np.round(pos, 3)} (error {err:.2e})")
        return self.q
