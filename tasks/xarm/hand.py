"""The human-hand scene: the xArm tabletop without the robot, and a floating mocap hand.

It stands in for GraphIRL's human demonstration videos of Reach: the same table, goal marker
and cameras as the robot scene, with the hand's palm centre as the effector point. The hand is
kinematic (a mocap body, no joints), so posing it is one ``mj_forward``.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from tasks.xarm.camera import Projector, geom_box_corners
from tasks.xarm.render import ViewRenderer
from tasks.xarm.scene import TABLE_TOP_Z, SceneOptions, SceneStyle, build_scene_xml


class HandScene:
    """One compiled hand scene (its style is fixed at construction: styles change the MJCF)."""

    def __init__(self, style: SceneStyle | None = None, box_view: str = "third_person"):
        self.style = style or SceneStyle()
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(SceneOptions(agent="hand", style=self.style)))
        self.data = mujoco.MjData(self.model)
        self._hand = int(self.model.body("hand").mocapid[0])
        self._goal = int(self.model.body("goal").mocapid[0])
        self._palm = self.model.site("palm").id
        self._goal_geom = self.model.geom("goal_marker").id
        mujoco.mj_forward(self.model, self.data)
        self.projector = Projector(self.model, box_view)
        self.projector.update(self.data)  # a world-fixed camera: its pose never changes
        self._renderer: ViewRenderer | None = None
        self._goal_box: np.ndarray | None = None

    def set_pose(self, palm: np.ndarray, goal: np.ndarray | None = None) -> None:
        """Put the palm centre at ``palm`` (3,) and, if given, the goal marker at ``goal`` (3,)."""
        self.data.mocap_pos[self._hand] = palm
        if goal is not None:
            self.data.mocap_pos[self._goal] = goal
            self._goal_box = None
        mujoco.mj_forward(self.model, self.data)

    @property
    def palm(self) -> np.ndarray:
        return self.data.site_xpos[self._palm].copy()

    def boxes(self) -> np.ndarray:
        """(2, 4) float32 boxes of (effector = palm centre cube, goal marker) in the box view."""
        if self._goal_box is None:
            self._goal_box = self.projector.box(
                geom_box_corners(self.model, self.data, self._goal_geom, min_z=TABLE_TOP_Z))
        return np.stack([self.projector.cube_box(self.data.site_xpos[self._palm]), self._goal_box])

    def render_views(self, views: Sequence[str], size: int) -> np.ndarray:
        """(V, size, size, 3) uint8 frames of the current pose."""
        if self._renderer is None:
            self._renderer = ViewRenderer(self.model)
        return self._renderer.render(self.data, views, size)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
