"""xArm tabletop tasks: GraphIRL's Reach, Push and Peg in Box, on the shared MuJoCo base (``irlbench.tasks.mujoco``).

Modules: ``scene`` (the MJCF builder, robot and hand scenes of each task's objects), ``kinematics`` (IK for
resets), ``arm`` (the reference's arm setup, the mocap-driven arm env :class:`~irlbench.tasks.xarm.arm.XArmEnv`
and the robot demonstrator the contact tasks share), and one module per task, each with its observation layout,
env, expert, demonstrators and task object: ``reach``, ``push``, ``peg_in_box``. The task modules import the
shared modules, never each other. Importing this package loads nothing heavy; the task modules import MuJoCo.
"""

import irlbench.tasks.mujoco  # noqa: F401 - sets MuJoCo's GL backend before a task module imports mujoco
