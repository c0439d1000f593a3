"""xArm tabletop tasks: GraphIRL's Reach, Push and Peg in Box.

Modules: ``scene`` (the MJCF builder, one per task's objects), ``kinematics`` (IK for resets),
``camera`` (projection to normalised image boxes), ``render`` (offscreen views, and the envs'
shared camera side :class:`~irlbench.tasks.xarm.render.ViewsEnv`), ``hand`` (the robot-free human-hand
scene and the demonstrators' scripted motion), ``task`` (the Task wrapper and the robot
demonstrators' recording loop every MuJoCo task shares), ``reach``, ``push`` (also the contact
tasks' shared :class:`~irlbench.tasks.xarm.push.ArmTaskEnv`) and ``peg_in_box`` (env, expert,
demonstrators, task each). Importing this package loads nothing heavy; the task modules import MuJoCo.
"""

import os
import sys

if sys.platform.startswith("linux"):
    # MuJoCo picks its GL backend once, at import; without one set, offscreen rendering fails on the
    # headless machines we run on. EGL works there with no extra packages. A user's choice wins.
    os.environ.setdefault("MUJOCO_GL", "egl")
