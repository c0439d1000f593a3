"""The MuJoCo state Pusher of RLV (Schmeckpeper et al. 2020) as XIRL and GraphIRL use it (spec §7, appendix G).

Its own sub-package because it is its own scene (an end effector over a small table pushing a
puck, in RLV's coordinates), not the xArm tabletop; it borrows the xArm package's generic pieces
(camera projection, offscreen views, the demonstrator's hand and its pushing motion, the task
wrapper and the robot demo's recording loop). Modules:
``state_pusher`` (scene, env, expert, demonstrators, task). Importing this package loads nothing
heavy.
"""

import os
import sys

if sys.platform.startswith("linux"):
    # As irlbench.tasks.xarm: MuJoCo picks its GL backend at import; EGL works headless with no extra packages.
    os.environ.setdefault("MUJOCO_GL", "egl")
