"""What every MuJoCo task stands on (xArm Reach, Push, Peg in Box; the state Pusher).

Modules: ``env`` (:class:`~irlbench.tasks.mujoco.env.MujocoTaskEnv`, the base env: action checks, the
reset/step skeleton, the unstable-episode ending, the ``info`` contract, the goal marker), ``camera``
(projection to normalised image boxes), ``render`` (offscreen views), ``mjcf`` (number formatting of the scene
builders), ``hand`` (the human-hand demonstrator's scene and look), ``motion`` (its scripted motion),
``recording`` (the robot demonstrator's loop, what every demo shares) and ``task`` (the Task wrapper). The task
families build on it and not on each other: ``irlbench.tasks.xarm`` and ``irlbench.tasks.pusher``.

Importing this package loads nothing heavy; its modules import MuJoCo.
"""

import os
import sys

if sys.platform.startswith("linux"):
    # MuJoCo picks its GL backend once, at import; without one set, offscreen rendering fails on the
    # headless machines we run on. EGL works there with no extra packages. A user's choice wins.
    os.environ.setdefault("MUJOCO_GL", "egl")
