"""The MuJoCo state Pusher of RLV (Schmeckpeper et al. 2020) as XIRL and GraphIRL use it (spec §7, appendix G).

Its own sub-package because it is its own scene (an end effector over a small table pushing a puck, in RLV's
coordinates), not the xArm tabletop; like the xArm tasks it stands on ``irlbench.tasks.mujoco`` (base env,
cameras, views, the demonstrator's hand and its pushing motion, the task wrapper and the robot demo's recording
loop). Modules: ``state_pusher`` (scene, observation layout, env, expert, demonstrators, task). Importing this
package loads nothing heavy.
"""

import irlbench.tasks.mujoco  # noqa: F401 - sets MuJoCo's GL backend before state_pusher imports mujoco
