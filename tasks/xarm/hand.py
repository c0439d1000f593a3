"""The human-hand scene: the xArm tabletop without the robot, and a floating mocap hand.

It stands in for GraphIRL's human demonstration videos of Reach: the same table, goal marker
and cameras as the robot scene, with the hand's palm centre as the effector point. The hand is
kinematic (a mocap body, no joints), so posing it is one ``mj_forward``.

For Push and Peg in Box (``task=``) the scene also holds the task's objects as mocap bodies
(the cube; the held peg and the box), posed by the demonstrator's script with :meth:`HandScene.set_body`.
The helpers below the class draw the visual variation of a demo (:func:`draw_style`) and a
human-like pushing motion (:func:`push_path`), shared with the state Pusher's hand demos.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from irlbench.tasks.xarm.camera import EFFECTOR_HALF_SIZE, Projector, geom_box_corners
from irlbench.tasks.xarm.render import ViewRenderer
from irlbench.tasks.xarm.scene import (
    GOAL_COLOURS,
    GOAL_SHAPES,
    GRIPPER_QUAT,
    TABLE_TOP_Z,
    SceneOptions,
    SceneStyle,
    build_scene_xml,
)


class HandScene:
    """One compiled hand scene (its style is fixed at construction: styles change the MJCF)."""

    def __init__(self, style: SceneStyle | None = None, box_view: str = "third_person", task: str = "reach",
                 xml: str | None = None):
        """``task`` picks the scene's objects (see ``SceneOptions.task``); ``xml`` replaces the scene
        (another task family's hand scene, with a mocap ``hand``, site ``palm`` and camera ``box_view``)."""
        self.style = style or SceneStyle()
        self.task = task
        if xml is None:
            xml = build_scene_xml(SceneOptions(agent="hand", style=self.style, task=task))
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self._hand = int(self.model.body("hand").mocapid[0])
        has_goal = task != "peg" and self.model.body("goal").mocapid[0] >= 0
        self._goal = int(self.model.body("goal").mocapid[0]) if has_goal else -1
        self._palm = self.model.site("palm").id
        names = {self.model.body(i).name for i in range(self.model.nbody)}
        self._camera = int(self.model.body("hand_camera").mocapid[0]) if "hand_camera" in names else -1
        self._goal_geom = self.model.geom("goal_marker").id if has_goal else -1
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

    def set_body(self, name: str, pos: np.ndarray, quat: np.ndarray | None = None, forward: bool = False) -> None:
        """Place the mocap body ``name`` (``hand``, ``object``, ``peg``, ``box``, ``goal`` ...).

        ``forward`` updates the poses at once; else call :meth:`forward` after placing everything.
        """
        mid = int(self.model.body(name).mocapid[0])
        self.data.mocap_pos[mid] = pos
        if quat is not None:
            self.data.mocap_quat[mid] = quat
        if name == "hand" and self._camera >= 0:
            self.data.mocap_pos[self._camera] = pos
        if name == "goal":
            self._goal_box = None
        if forward:
            mujoco.mj_forward(self.model, self.data)

    def forward(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)

    def geom_box(self, geoms: str | Sequence[str], min_z: float | None = None) -> np.ndarray:
        """(4,) float32 box of the (union of the) oriented bounding boxes of ``geoms`` in the box view."""
        names = (geoms,) if isinstance(geoms, str) else tuple(geoms)
        corners = np.concatenate([geom_box_corners(self.model, self.data, g, min_z=min_z) for g in names])
        return self.projector.box(corners)

    def effector_box(self, half: float = EFFECTOR_HALF_SIZE) -> np.ndarray:
        """(4,) float32 box of the cube of half-size ``half`` around the palm centre (the effector box)."""
        return self.projector.cube_box(self.data.site_xpos[self._palm], half)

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


# --- demo helpers: visual variation and scripted human motion ------------------------------------

SKIN_TONES = ((0.96, 0.80, 0.69), (0.90, 0.72, 0.60), (0.80, 0.60, 0.46), (0.67, 0.47, 0.34),
              (0.52, 0.36, 0.25), (0.36, 0.24, 0.17))
TABLE_TONES = ((0.55, 0.42, 0.30), (0.70, 0.58, 0.42), (0.40, 0.30, 0.22), (0.75, 0.75, 0.72),
               (0.45, 0.47, 0.50), (0.62, 0.50, 0.36))
"""The palettes Reach's hand demos draw from (the same values as ``irlbench.tasks.xarm.reach``)."""
OBJECT_COLOURS: dict[str, tuple[float, float, float]] = {
    "blue": (0.15, 0.35, 0.85),
    "teal": (0.1, 0.6, 0.6),
    "white": (0.9, 0.9, 0.88),
    "black": (0.12, 0.12, 0.13),
    "pink": (0.95, 0.45, 0.65),
    "lime": (0.6, 0.85, 0.2),
}
"""Colours of pushed objects in hand demos (none is a goal colour)."""


def rounded(x: Any) -> Any:
    """Floats rounded to 4 decimals for JSON meta (scalars and sequences)."""
    if isinstance(x, (tuple, list, np.ndarray)):
        return [round(float(v), 4) for v in x]
    return round(float(x), 4)


def draw_style(rng: np.random.Generator, *, goal: bool = True, object_colour: bool = False,
               **fixed: Any) -> tuple[SceneStyle, dict[str, Any]]:
    """The visual choices of one hand demo and their JSON meta.

    Always drawn: table tone (6, jittered), skin tone (6, jittered), sleeve colour, light strength
    and direction. ``goal``: one of the 18 goal markers (3 shapes x 6 colours). ``object_colour``:
    the pushed object's colour (6). ``fixed`` sets further ``SceneStyle`` fields (e.g. ``peg_shape``).
    """
    def jitter(rgb: Sequence[float], amount: float) -> tuple[float, float, float]:
        return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0.0, 1.0)) for c in rgb)  # type: ignore

    meta: dict[str, Any] = {}
    kw: dict[str, Any] = dict(fixed)
    if goal:
        shape = GOAL_SHAPES[int(rng.integers(len(GOAL_SHAPES)))]
        colour = list(GOAL_COLOURS)[int(rng.integers(len(GOAL_COLOURS)))]
        kw.update(goal_shape=shape, goal_rgb=GOAL_COLOURS[colour])
        meta.update(goal_shape=shape, goal_colour=colour, goal_marker=f"{colour}_{shape}")
    if object_colour:
        name = list(OBJECT_COLOURS)[int(rng.integers(len(OBJECT_COLOURS)))]
        kw["object_rgb"] = jitter(OBJECT_COLOURS[name], 0.03)
        meta["object_colour"] = name
    table = jitter(TABLE_TONES[int(rng.integers(len(TABLE_TONES)))], 0.04)
    skin = jitter(SKIN_TONES[int(rng.integers(len(SKIN_TONES)))], 0.03)
    sleeve = tuple(float(c) for c in rng.uniform(0.05, 0.8, 3))
    light = float(rng.uniform(0.4, 0.8))
    azimuth = rng.uniform(0.0, 2 * np.pi)
    tilt = rng.uniform(0.0, 0.6)
    light_dir = (float(np.sin(tilt) * np.cos(azimuth)), float(np.sin(tilt) * np.sin(azimuth)), -1.0)
    style = SceneStyle(table_rgb=table, light_diffuse=light, light_dir=light_dir, skin_rgb=skin,  # type: ignore[arg-type]
                       sleeve_rgb=sleeve, **kw)  # type: ignore[arg-type]
    meta.update(table_rgb=rounded(table), skin_rgb=rounded(skin), sleeve_rgb=rounded(sleeve),
                light_diffuse=rounded(light), light_dir=rounded(light_dir))
    for key, value in fixed.items():
        meta[key] = rounded(value) if isinstance(value, (tuple, list, float)) else value
    return style, meta


def demo_steps(rng: np.random.Generator, min_s: float, mean_s: float, max_s: float, dt: float) -> int:
    """A demo length in observations: seconds from a Beta on [min_s, max_s] with mean ``mean_s``, at ``1/dt`` Hz.

    Beta(1.1, b) with b set by the mean: a long right tail, as human demo lengths have.
    """
    m = (mean_s - min_s) / (max_s - min_s)
    seconds = min_s + (max_s - min_s) * rng.beta(1.1, 1.1 * (1 - m) / m)
    return int(np.clip(round(seconds / dt), round(min_s / dt), round(max_s / dt)))


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 0 -> 1 over ``tau`` in [0, 1] (zero speed and acceleration at both ends)."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A point drawn uniformly from a disc of ``radius`` around the origin."""
    r = radius * math.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2 * np.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def yaw_quat(yaw: float) -> np.ndarray:
    """The hand mocap quaternion for a palm-down hand turned by ``yaw`` (rad) about the world z axis.

    ``yaw = 0`` is the scenes' default (fingers along +x); the hand frame is the gripper frame, so
    the turn is applied on the world side: q_z(yaw) * GRIPPER_QUAT.
    """
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, np.asarray(GRIPPER_QUAT, dtype=float))
    return out


def z_quat(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a turn by ``yaw`` about the world z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _wobble(rng: np.random.Generator, s: np.ndarray, amount: float) -> np.ndarray:
    """(len(s), 3) smooth hand tremor that vanishes at both ends of a segment."""
    out = np.zeros((len(s), 3))
    envelope = np.sin(np.pi * s)[:, None]
    for _ in range(2):
        freq = rng.uniform(0.5, 2.0)
        phase = rng.uniform(0.0, 2 * np.pi, 3)
        out += envelope * rng.uniform(0.0, amount, 3) * np.sin(2 * np.pi * freq * s[:, None] + phase)
    return out


def _segment(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, n: int, lift: float = 0.0,
             bow: float = 0.0, wobble: float = 0.003) -> np.ndarray:
    """(n, 3) points from ``a`` (excluded) to ``b`` (included): min-jerk, time-warped, with a lift and a bow."""
    if n <= 0:
        return np.zeros((0, 3))
    tau = np.linspace(0.0, 1.0, n + 1)[1:] ** rng.uniform(0.8, 1.25)
    s = min_jerk(tau)
    pts = a[None, :] + s[:, None] * (b - a)[None, :]
    d = (b - a)[:2]
    normal = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
    pts[:, :2] += (bow * np.sin(np.pi * s))[:, None] * normal[None, :]
    pts[:, 2] += lift * np.sin(np.pi * s)
    return pts + _wobble(rng, s, wobble)


HAND_EDGES: dict[str, tuple[float, float]] = {"tips": (0.0, 0.115), "pinky": (-math.pi / 2, 0.045),
                                              "index": (math.pi / 2, 0.075)}
"""Edges a hand pushes with: (direction in the hand's frame, reach from the palm centre in m).

Fingertips (+x), little-finger edge (-y) and index-finger side with the thumb (+y); see ``hand_body_xml``.
"""


def push_edge(direction: float) -> tuple[str, float, float]:
    """The hand edge and yaw for a push in world direction ``direction`` (rad): (edge, yaw, reach).

    The forearm comes from the robot's side (-x), so the yaw is kept near 0: the edge with the
    smallest turn wins, fingertips only for pushes nearly straight ahead (they cost 0.6 rad more).
    """
    best = None
    for edge, (angle, reach) in HAND_EDGES.items():
        yaw = math.remainder(direction - angle, 2 * math.pi)
        cost = abs(yaw) + (0.6 if edge == "tips" else 0.0)
        if best is None or cost < best[0]:
            best = (cost, edge, yaw, reach)
    assert best is not None
    return best[1], best[2], best[3]


def push_path(rng: np.random.Generator, start: np.ndarray, obj_xy: np.ndarray, goal_xy: np.ndarray, steps: int,
              *, object_half: float, palm_z: float, clear_z: float, settle: float) -> dict[str, Any]:
    """A scripted human push: the hand reaches behind the object, pushes it to near the goal, withdraws.

    The palm (the effector point) approaches over the object to a point behind it on the line to
    the goal, turned so that a hand edge (:func:`push_edge`) faces the push direction; it then
    pushes the object in one straight min-jerk stroke to within ``settle`` of the goal (the object
    keeps its offset from the palm and turns a little, as a pushed box does), holds, and withdraws.
    ``clear_z`` is the height the palm passes over the object at; ``steps`` the observations.

    Returns ``palm`` (T, 3), ``hand_yaw`` (T,), ``obj_xy`` (T, 2), ``obj_yaw`` (T,) and ``edge``.
    """
    delay = int(rng.integers(0, 5))
    hold = int(rng.integers(3, 7))
    retreat = int(rng.integers(3, 7))
    travel = max(steps - 1 - delay - hold - retreat, 10)
    u = goal_xy - obj_xy
    u = u / max(float(np.linalg.norm(u)), 1e-9)
    edge, yaw_push, reach = push_edge(math.atan2(u[1], u[0]))
    standoff = reach + object_half
    end_obj = goal_xy + disc(rng, settle)
    end_obj = obj_xy + u * max(float((end_obj - obj_xy) @ u), 0.0)  # along the push line
    contact = np.array([*(obj_xy - u * standoff), palm_z])
    finish = np.array([*(end_obj - u * standoff), palm_z])
    pre = contact + np.array([*(-u * rng.uniform(0.02, 0.05)), 0.0])
    d_approach = float(np.linalg.norm(pre - start)) + 0.05
    d_push = float(np.linalg.norm(finish - contact)) + 0.03
    n_pre = int(rng.integers(2, 4))
    n_approach = max(int(round((travel - n_pre) * d_approach / (d_approach + 1.6 * d_push))), 4)
    n_push = max(travel - n_approach - n_pre, 4)
    lift = max(clear_z - 0.5 * (start[2] + pre[2]), 0.0) + rng.uniform(0.0, 0.03)
    approach = _segment(rng, start, pre, n_approach, lift=lift, bow=rng.uniform(-0.05, 0.05))
    press = _segment(rng, pre, contact, n_pre, wobble=0.0)
    stroke = _segment(rng, contact, finish, n_push, wobble=0.0)
    stroke[:, :2] += _wobble(rng, np.linspace(0, 1, n_push), 0.002)[:, :2] * 0.5
    back = finish + np.array([*(-u * rng.uniform(0.04, 0.08)), rng.uniform(0.03, 0.07)])
    leave = _segment(rng, finish, back, retreat, wobble=0.0)
    palm = np.concatenate([np.repeat(start[None], delay + 1, axis=0), approach, press, stroke,
                           np.repeat(finish[None], hold, axis=0), leave])
    T = len(palm)
    yaw0 = rng.uniform(-0.4, 0.4)
    k0, k1 = delay + 1, delay + 1 + n_approach
    hand_yaw = np.full(T, yaw_push)
    hand_yaw[:k0] = yaw0
    hand_yaw[k0:k1] = yaw0 + (yaw_push - yaw0) * min_jerk(np.linspace(0, 1, n_approach + 1)[1:])
    p0 = k1 + n_pre
    obj = np.repeat(obj_xy[None], T, axis=0)
    obj[p0:p0 + n_push] = stroke[:, :2] + u * standoff
    obj[p0 + n_push:] = obj[p0 + n_push - 1]
    drift = rng.uniform(-0.25, 0.25)
    obj_yaw = np.zeros(T)
    obj_yaw[p0:p0 + n_push] = drift * min_jerk(np.linspace(0, 1, n_push + 1)[1:])
    obj_yaw[p0 + n_push:] = drift
    return {"palm": palm, "hand_yaw": hand_yaw, "obj_xy": obj, "obj_yaw": obj_yaw, "edge": edge}
