"""Inverse kinematics for the xArm7 model: place link7 at a pose before the mocap weld takes over.

The reference resets the arm by moving the mocap and running 10 simulation steps from a settled
pose. Our arm starts from its home joint angles, which are ~25 cm from the sampled start, so a
few damped-least-squares iterations put link7 at the mocap pose first; the 10 steps then only
settle the weld. Deterministic: a fixed seed pose and a fixed number of iterations.
"""

from __future__ import annotations

import mujoco
import numpy as np

from irlbench.tasks.xarm.scene import ARM_JOINTS, EE_QUAT, HOME_QPOS


class ArmIK:
    """Damped least squares on the 7 arm joints for link7's position and orientation."""

    def __init__(self, model: mujoco.MjModel, body: str = "link7"):
        self.model = model
        self.body_id = model.body(body).id
        self.qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM_JOINTS])
        self.dadr = np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM_JOINTS])
        self.lo = np.array([model.jnt_range[model.joint(j).id][0] if model.jnt_limited[model.joint(j).id]
                            else -np.inf for j in ARM_JOINTS])
        self.hi = np.array([model.jnt_range[model.joint(j).id][1] if model.jnt_limited[model.joint(j).id]
                            else np.inf for j in ARM_JOINTS])
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._err = np.zeros(6)
        self._dq = np.zeros(3)

    def solve(self, data: mujoco.MjData, pos: np.ndarray, quat: np.ndarray | None = None,
              *, seed: np.ndarray | None = None, iters: int = 60, damping: float = 1e-3,
              tol: float = 1e-6) -> float:
        """Set ``data.qpos`` (arm joints) so link7 is at ``pos``/``quat``; returns the final position error (m).

        ``quat`` defaults to the task's gripper-down orientation, ``seed`` to the home pose.
        """
        m = self.model
        data.qpos[self.qadr] = HOME_QPOS if seed is None else seed
        target_quat = np.asarray(EE_QUAT if quat is None else quat, dtype=float)
        err = self._err
        for _ in range(iters):
            mujoco.mj_kinematics(m, data)
            mujoco.mj_comPos(m, data)
            err[:3] = pos - data.xpos[self.body_id]
            mujoco.mju_subQuat(self._dq, target_quat, data.xquat[self.body_id])
            err[3:] = data.xmat[self.body_id].reshape(3, 3) @ self._dq  # local -> world angular error
            if err @ err < tol * tol:
                break
            mujoco.mj_jacBody(m, data, self._jacp, self._jacr, self.body_id)
            J = np.vstack([self._jacp[:, self.dadr], self._jacr[:, self.dadr]])
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
            q = data.qpos[self.qadr] + dq
            data.qpos[self.qadr] = np.clip(q, self.lo, self.hi)
        mujoco.mj_kinematics(m, data)
        return float(np.linalg.norm(pos - data.xpos[self.body_id]))
