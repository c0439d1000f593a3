"""xArm tabletop tasks (GraphIRL's Reach; Push and Peg in Box can reuse the scene).

Modules: ``scene`` (the MJCF builder), ``kinematics`` (IK for resets), ``camera`` (projection
to normalised image boxes), ``render`` (offscreen views), ``hand`` (the robot-free human-hand
scene) and ``reach`` (env, expert, demonstrators, task). Importing this package loads nothing
heavy; ``tasks.xarm.reach`` imports MuJoCo.
"""

import os
import sys

if sys.platform.startswith("linux"):
    # MuJoCo picks its GL backend once, at import; without one set, offscreen rendering fails on the
    # headless machines we run on. EGL works there with no extra packages. A user's choice wins.
    os.environ.setdefault("MUJOCO_GL", "egl")
