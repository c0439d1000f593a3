"""xArm Reach: move the end effector over a goal marker on the table (GraphIRL's Reach, spec §6.3).

This module holds the RL env (:class:`ReachEnv`), the scripted expert (:class:`ReachExpert`),
the two demonstrators (``hand``: a human-like hand in a robot-free scene with varied visuals;
``xarm``: the expert on the robot) and the task object (:class:`ReachTask`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.errors import ShapeError
from irlbench.tasks.xarm.camera import Projector, geom_box_corners
from irlbench.tasks.xarm.hand import HandScene
from irlbench.tasks.xarm.kinematics import ArmIK
from irlbench.tasks.xarm.render import ViewRenderer, ViewsEnv
from irlbench.tasks.xarm.scene import (
    CONTROL_DT,
    EE_QUAT,
    GOAL_COLOURS,
    GOAL_SHAPES,
    N_SUBSTEPS,
    TABLE_TOP_Z,
    SceneOptions,
    SceneStyle,
    build_scene_xml,
)
from irlbench.tasks.xarm.task import MujocoTask, empty_frames, record_expert_demo

GYM_ID = "irlbench/XArmReach-v0"
EPISODE_STEPS = 50

# Reference constants (spec §6.1, §6.3).
ACTION_SCALE = 0.05
"""Metres of mocap motion per unit action and step."""
WORKSPACE_LOW = np.array([1.40, 0.15])
WORKSPACE_HIGH = np.array([1.70, 0.45])
START_CENTRE = np.array([1.2561169, 0.3])
START_LOW = np.array([-0.05, -0.10])
START_HIGH = np.array([0.10, 0.10])
MOCAP_Z = 0.62603332 + 0.17
"""Fixed height of the mocap (link7) target; the grasp site is 0.172 below it."""
GOAL_CENTRE = np.array([1.605, 0.3])
GOAL_RANGE = np.array([0.1, 0.2])
SUCCESS_DISTANCE = 0.05
RESET_STEPS = 10

# Demo lengths: GraphIRL's Reach demos last 1.76-9.23 s (mean 4.51 s); we draw durations from a
# Beta on that interval with that mean, at the env's 25 Hz.
DEMO_MIN_S, DEMO_MAX_S = 1.76, 9.23
DEMO_BETA = (1.1, 1.89)
DEMO_MIN_STEPS, DEMO_MAX_STEPS = 45, 230


def goal_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The reference's distance: xy coordinates rounded to 4 decimals, then Euclidean."""
    # Python floats: this runs every step, and scalar numpy calls cost more than the arithmetic.
    ax, ay = np.asarray(a)[:2].tolist()
    bx, by = np.asarray(b)[:2].tolist()
    return math.hypot(round(ax, 4) - round(bx, 4), round(ay, 4) - round(by, 4))


def reach_reward(distance: float, action: np.ndarray) -> float:
    """Env reward ``round(-3 d - 0.5 |a|^2, 4)``."""
    return round(-3.0 * distance - 0.5 * float(action[0] * action[0] + action[1] * action[1]), 4)


class ReachEnv(ViewsEnv):
    """xArm7 Reach: bring the gripper's tool-centre point within 5 cm (xy) of a goal on the table.

    ## Description

    A re-implementation of GraphIRL's xArm Reach (spec §6.1-§6.3). An xArm7 stands beside a table
    (top at z = 0.58); its end effector (``link7``) is welded to a mocap body that the action
    moves in the horizontal plane, with the gripper pointing straight down at a fixed height. A
    red cylinder (radius 0.0475) on the table marks the goal. The arm has no actuators: its
    joints follow the weld (gravity-compensated, with the published joint damping and armature).

    Deviations from the reference: the arm and gripper are simple geoms (capsules, cylinders,
    boxes) built from the published kinematics, not meshes; the arm is mounted on a pedestal at
    ``scene.ROBOT_MOUNT`` (the reference's mount is not documented) and is placed at each reset by
    inverse kinematics before the reference's 10 settling steps; contacts are disabled (Reach
    needs none); joint friction loss is left out; the egocentric camera is rendered directly at
    the requested size, not rendered at 640 px, cropped to its bottom-right 448 px, top-masked
    and resized as in the reference; the workspace limits are tested on the mocap target rather
    than the gripper position.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the xy motion of the end-effector target, times 0.05 m per step.

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | x motion of the mocap target | -1 | 1 | 0.05 m |
    | 1 | y motion of the mocap target | -1 | 1 | 0.05 m |

    Out-of-range actions are clipped to [-1, 1]; a NaN or infinite action raises ``ValueError``,
    and an action of the wrong shape raises ``irlbench.tasks.errors.ShapeError``. Before scaling, an axis's
    motion is zeroed if it would move the target further out of the workspace x in [1.40, 1.70],
    y in [0.15, 0.45] (a target already outside may move back in; the start x of about 1.21-1.36
    is below the x range, so at first only +x motion acts). The height is fixed (z = 0.79603332)
    and so is the gripper orientation (quaternion [0, 1, 0, 0]); the gripper stays open.

    ## Observation Space

    ``Box(-inf, inf, (8,), float32)``:

    | Num | Observation | Min | Max | Name (in XML) | Unit |
    |-----|-------------|-----|-----|---------------|------|
    | 0 | x of the tool-centre point | -Inf | Inf | grasp (site) | position (m) |
    | 1 | y of the tool-centre point | -Inf | Inf | grasp (site) | position (m) |
    | 2 | x velocity of the tool-centre point times dt (0.04 s) | -Inf | Inf | grasp (site) | position (m) |
    | 3 | y velocity of the tool-centre point times dt (0.04 s) | -Inf | Inf | grasp (site) | position (m) |
    | 4 | x of the goal | -Inf | Inf | goal (site) | position (m) |
    | 5 | y of the goal | -Inf | Inf | goal (site) | position (m) |
    | 6 | xy distance tool-centre point to goal (4-decimal rounded coordinates) | -Inf | Inf | - | m |
    | 7 | left gripper driver joint angle | -Inf | Inf | left_driver_joint | angle (rad) |

    ## Rewards

    ``reward = round(-3 * d - 0.5 * |a|^2, 4)``, with ``d`` the distance of observation 6 after the
    step and ``a`` the (clipped) action before the workspace limits and scaling. It is also in
    ``info["env_reward"]``; learned-reward wrappers replace the return value and keep this.

    ## Success and Score

    ``info["success"]`` (and ``info["is_success"]``) is ``d < 0.05``, latched: once true it stays
    true until the next reset. ``info["score"]`` is 1.0 or 0.0 as ``success``.

    Every ``info`` (of ``reset`` too) also carries ``env_reward`` (0.0 at reset), ``distance`` (d),
    ``boxes``: (2, 4) float32 normalised ``(x1, y1, x2, y2)`` boxes (x = column, y = row from the
    top) in the ``third_person`` image of the objects ``("effector", "goal")``: the effector box
    is the projection of an axis-aligned cube of half-size 0.025 m around the tool-centre point,
    the goal box that of the goal marker's bounding box; and, only when the env was made with
    ``frame_views``, ``frames``: (V, image_size, image_size, 3) uint8 renders of those views after
    the step.

    ## Starting State

    The mocap target starts at (1.2561169 + U(-0.05, 0.10), 0.3 + U(-0.10, 0.10), 0.79603332) and
    the arm is solved onto it and settled for 10 simulation steps; the goal is at
    (1.605 + U(-0.1, 0.1), 0.3 + U(-0.2, 0.2), 0.58). ``reset(options={"start_xy": ..,
    "goal_xy": ..})`` places either explicitly.

    ## Episode End

    ### Termination
    Never (success does not end the episode, as in the reference).

    ### Truncation
    After 50 steps (the ``TimeLimit`` of ``ReachTask.make_env`` and of the gymnasium id
    ``irlbench/XArmReach-v0``).

    ## Arguments

    | Parameter | Type | Default | Description |
    |-----------|------|---------|-------------|
    | ``render_mode`` | str or None | None | ``"rgb_array"``: ``render()`` returns the third-person view |
    | ``frame_views`` | tuple of str | ``()`` | views put into ``info["frames"]`` every step |
    | ``image_size`` | int | 84 | side of rendered frames (and of ``render()``) |

    Each step runs 20 MuJoCo steps of 0.002 s (0.04 s, 25 Hz).

    ## Version History

    * v0: first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / CONTROL_DT))}
    views: tuple[str, ...] = ("third_person", "first_person")
    objects: tuple[str, ...] = ("effector", "goal")

    def __init__(self, render_mode: str | None = None, frame_views: Sequence[str] = (), image_size: int = 84):
        self._init_views(render_mode, frame_views, image_size)
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(SceneOptions(agent="xarm")))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._mocap = int(m.body("ee_mocap").mocapid[0])
        self._goal = int(m.body("goal").mocapid[0])
        self._grasp = m.site("grasp").id
        self._goal_geom = m.geom("goal_marker").id
        self._finger_qadr = int(m.jnt_qposadr[m.joint("left_driver_joint").id])
        self._ik = ArmIK(m)
        self._views = ViewRenderer(m)
        mujoco.mj_forward(m, self.data)
        self._projector = Projector(m, "third_person")
        self._projector.update(self.data)  # a world-fixed camera

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(8,), dtype=np.float32)

        self._vel = np.zeros(6)
        self._obs = np.zeros(8, dtype=np.float32)
        self._goal_box = np.zeros(4, dtype=np.float32)
        self._boxes = np.zeros((2, 4), dtype=np.float32)
        self._distance = 0.0
        self._success = False

    # --- gymnasium API ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        start = START_CENTRE + rng.uniform(START_LOW, START_HIGH)
        goal = GOAL_CENTRE + rng.uniform(-GOAL_RANGE, GOAL_RANGE)
        if options.get("start_xy") is not None:
            start = self._xy(options["start_xy"], "start_xy")
        if options.get("goal_xy") is not None:
            goal = self._xy(options["goal_xy"], "goal_xy")

        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        target = np.array([start[0], start[1], MOCAP_Z])
        self._ik.solve(d, target)
        d.mocap_pos[self._mocap] = target
        d.mocap_quat[self._mocap] = EE_QUAT
        d.mocap_pos[self._goal] = (goal[0], goal[1], TABLE_TOP_Z)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, RESET_STEPS)
        self._goal_box = self._projector.box(geom_box_corners(m, d, self._goal_geom, min_z=TABLE_TOP_Z))
        self._success = False
        obs = self._observe()
        self._success = self._distance < SUCCESS_DISTANCE
        return obs, self._info(0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._check_action(action)
        d = self.data
        target = d.mocap_pos[self._mocap]
        xy = target[:2]
        # Workspace limits (reference): zero an axis that would move the target further out.
        blocked = ((xy < WORKSPACE_LOW) & (a < 0.0)) | ((xy > WORKSPACE_HIGH) & (a > 0.0))
        target[:2] = xy + np.where(blocked, 0.0, a) * ACTION_SCALE
        mujoco.mj_step(self.model, d, N_SUBSTEPS)
        obs = self._observe()
        if self._distance < SUCCESS_DISTANCE:
            self._success = True
        reward = reach_reward(self._distance, a)
        return obs, reward, False, False, self._info(reward)

    # --- task helpers ----------------------------------------------------------------------------

    def boxes(self) -> np.ndarray:
        """(2, 4) float32 boxes of ("effector", "goal") in the third-person image (normalised)."""
        boxes = self._boxes
        boxes[0] = self._projector.cube_box(self.data.site_xpos[self._grasp])
        boxes[1] = self._goal_box
        return boxes.copy()

    def set_goal(self, xy: Sequence[float]) -> None:
        """Move the goal marker to ``xy`` (the next step's distance and boxes use it)."""
        xy = self._xy(xy, "goal xy")
        self.data.mocap_pos[self._goal] = (xy[0], xy[1], TABLE_TOP_Z)
        mujoco.mj_kinematics(self.model, self.data)
        self._goal_box = self._projector.box(
            geom_box_corners(self.model, self.data, self._goal_geom, min_z=TABLE_TOP_Z))

    @property
    def effector_pos(self) -> np.ndarray:
        """World position (3,) of the tool-centre point (site ``grasp``)."""
        return self.data.site_xpos[self._grasp].copy()

    @property
    def mocap_pos(self) -> np.ndarray:
        """World position (3,) of the mocap target of link7."""
        return self.data.mocap_pos[self._mocap].copy()

    @property
    def goal_pos(self) -> np.ndarray:
        return self.data.mocap_pos[self._goal].copy()

    # --- internals -------------------------------------------------------------------------------

    @staticmethod
    def _xy(value: Sequence[float], what: str) -> np.ndarray:
        xy = np.asarray(value, dtype=np.float64)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ValueError(f"{what} must be two finite numbers (x, y), got {value!r}")
        return xy

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ShapeError(f"XArmReach action must have shape (2,) (dx, dy), got shape {a.shape}")
        if not (math.isfinite(a[0]) and math.isfinite(a[1])):
            raise ValueError(f"XArmReach action contains NaN or inf: {a.tolist()}; actions must be finite")
        return np.minimum(np.maximum(a, -1.0), 1.0)

    def _observe(self) -> np.ndarray:
        d = self.data
        grasp = d.site_xpos[self._grasp]
        goal = d.mocap_pos[self._goal]
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._grasp, self._vel, 0)
        self._distance = goal_distance(grasp[:2], goal[:2])
        obs = self._obs
        obs[0:2] = grasp[:2]
        obs[2:4] = self._vel[3:5] * CONTROL_DT
        obs[4:6] = goal[:2]
        obs[6] = self._distance
        obs[7] = d.qpos[self._finger_qadr]
        return obs.copy()

    def _info(self, reward: float) -> dict[str, Any]:
        info = {
            "success": self._success,
            "is_success": self._success,
            "score": 1.0 if self._success else 0.0,
            "env_reward": reward,
            "distance": self._distance,
            "boxes": self.boxes(),
        }
        if self.frame_views:
            info["frames"] = self._views.render(self.data, self.frame_views, self.image_size)
        return info


def make_reach_env(**kwargs: Any) -> gym.Env:
    """A :class:`ReachEnv` in its 50-step ``TimeLimit`` (what ``ReachTask.make_env`` returns)."""
    return TimeLimit(ReachEnv(**kwargs), max_episode_steps=EPISODE_STEPS)


# --- scripted expert ---------------------------------------------------------------------------


class ReachExpert:
    """Drives the tool-centre point straight at the goal (a proportional controller on xy).

    ``speed`` caps the largest action component (1 = full speed, 5 cm per step); ``ramp`` steps
    ease the speed in from the episode start.
    """

    def __init__(self, speed: float = 1.0, gain: float = 1.0, ramp: int = 0):
        if not 0.0 < speed <= 1.0:
            raise ValueError(f"expert speed must be in (0, 1], got {speed}")
        self.speed = float(speed)
        self.gain = float(gain)
        self.ramp = int(ramp)
        self._t = 0

    def reset(self, env: gym.Env | None = None) -> None:
        self._t = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        a = self.gain * (obs[4:6] - obs[0:2]) / ACTION_SCALE
        cap = self.speed * (min(1.0, (self._t + 1) / self.ramp) if self.ramp > 0 else 1.0)
        peak = float(np.max(np.abs(a)))
        if peak > cap:
            a *= cap / peak  # keep the direction straight
        self._t += 1
        return a.astype(np.float32)


# --- demonstrators -----------------------------------------------------------------------------


def _demo_steps(rng: np.random.Generator) -> int:
    """Number of observations of a demo: a duration from the paper's range, at 25 Hz."""
    seconds = DEMO_MIN_S + (DEMO_MAX_S - DEMO_MIN_S) * rng.beta(*DEMO_BETA)
    return int(np.clip(round(seconds / CONTROL_DT), DEMO_MIN_STEPS, DEMO_MAX_STEPS))


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


_SKIN_TONES = ((0.96, 0.80, 0.69), (0.90, 0.72, 0.60), (0.80, 0.60, 0.46), (0.67, 0.47, 0.34),
               (0.52, 0.36, 0.25), (0.36, 0.24, 0.17))
_TABLE_TONES = ((0.55, 0.42, 0.30), (0.70, 0.58, 0.42), (0.40, 0.30, 0.22), (0.75, 0.75, 0.72),
                (0.45, 0.47, 0.50), (0.62, 0.50, 0.36))


def _hand_style(rng: np.random.Generator) -> tuple[SceneStyle, dict[str, Any]]:
    """Visual choices of one hand demo: one of 18 goal markers, table, light, skin, sleeve."""
    shape = GOAL_SHAPES[int(rng.integers(len(GOAL_SHAPES)))]
    colour = list(GOAL_COLOURS)[int(rng.integers(len(GOAL_COLOURS)))]

    def jitter(rgb: Sequence[float], amount: float) -> tuple[float, float, float]:
        return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0.0, 1.0)) for c in rgb)  # type: ignore

    table = jitter(_TABLE_TONES[int(rng.integers(len(_TABLE_TONES)))], 0.04)
    skin = jitter(_SKIN_TONES[int(rng.integers(len(_SKIN_TONES)))], 0.03)
    sleeve = tuple(float(c) for c in rng.uniform(0.05, 0.8, 3))
    light = float(rng.uniform(0.4, 0.8))
    azimuth = rng.uniform(0.0, 2 * np.pi)
    tilt = rng.uniform(0.0, 0.6)
    light_dir = (float(np.sin(tilt) * np.cos(azimuth)), float(np.sin(tilt) * np.sin(azimuth)), -1.0)
    style = SceneStyle(goal_shape=shape, goal_rgb=GOAL_COLOURS[colour], table_rgb=table, light_diffuse=light,
                       light_dir=light_dir, skin_rgb=skin, sleeve_rgb=sleeve)  # type: ignore[arg-type]
    meta = {"goal_shape": shape, "goal_colour": colour, "goal_marker": f"{colour}_{shape}",
            "table_rgb": _r(table), "skin_rgb": _r(skin), "sleeve_rgb": _r(sleeve), "light_diffuse": _r(light),
            "light_dir": _r(light_dir)}
    return style, meta


def _r(x: Any) -> Any:
    """Round floats for JSON meta."""
    if isinstance(x, (tuple, list, np.ndarray)):
        return [round(float(v), 4) for v in x]
    return round(float(x), 4)


def hand_path(rng: np.random.Generator, start: np.ndarray, goal_xy: np.ndarray, steps: int) -> np.ndarray:
    """(steps, 3) palm-centre positions from ``start`` to over the goal: a human-like reach.

    A short still phase, then a minimum-jerk progress (time-warped so the speed peak comes
    early or late) along the straight line with a sideways bow and a lift, a little smooth wobble
    that vanishes at both ends, and a short hold over the goal.
    """
    delay = int(rng.integers(0, 5))
    hold = int(rng.integers(4, 9))
    travel = steps - delay - hold
    end = np.array([*(goal_xy + _disc(rng, 0.012)), rng.uniform(0.63, 0.66)])
    tau = np.linspace(0.0, 1.0, travel) ** rng.uniform(0.8, 1.25)
    s = _min_jerk(tau)
    line = start[None, :] + s[:, None] * (end - start)[None, :]
    direction = (end - start)[:2]
    normal = np.array([-direction[1], direction[0]]) / max(np.linalg.norm(direction), 1e-9)
    bow = rng.uniform(-0.06, 0.06) * np.sin(np.pi * s)
    lift = rng.uniform(0.0, 0.04) * np.sin(np.pi * s)
    line[:, :2] += bow[:, None] * normal[None, :]
    line[:, 2] += lift
    envelope = np.sin(np.pi * s)[:, None]
    for _ in range(2):  # wobble: two slow sinusoids per axis, a few millimetres
        freq = rng.uniform(0.5, 2.0)
        phase = rng.uniform(0.0, 2 * np.pi, 3)
        line += envelope * rng.uniform(0.0, 0.004, 3) * np.sin(2 * np.pi * freq * s[:, None] + phase)
    return np.concatenate([np.repeat(line[:1], delay, axis=0), line, np.repeat(line[-1:], hold, axis=0)])


def _disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    r = radius * math.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2 * np.pi)
    return np.array([r * math.cos(a), r * math.sin(a)])


def record_hand_demo(seed: int, views: tuple[str, ...] = (), image_size: int = 84,
                     spec: str = "xarm/reach:xarm:standard") -> Trajectory:
    """One human-hand demonstration of Reach (robot-free scene, visuals drawn from ``seed``)."""
    rng = np.random.default_rng(seed)
    style, meta = _hand_style(rng)
    steps = _demo_steps(rng)
    start = np.array([*(START_CENTRE + rng.uniform(START_LOW, START_HIGH)), rng.uniform(0.66, 0.72)])
    goal_xy = GOAL_CENTRE + rng.uniform(-GOAL_RANGE, GOAL_RANGE)
    path = hand_path(rng, start, goal_xy, steps)
    goal = np.array([goal_xy[0], goal_xy[1], TABLE_TOP_Z])

    scene = HandScene(style)
    try:
        boxes = np.empty((steps, 2, 4), dtype=np.float32)
        frames = (np.empty((steps, len(views), image_size, image_size, 3), dtype=np.uint8) if views
                  else empty_frames(steps, image_size))
        for t in range(steps):
            scene.set_pose(path[t], goal if t == 0 else None)
            boxes[t] = scene.boxes()
            if views:
                frames[t] = scene.render_views(views, image_size)
    finally:
        scene.close()

    xy = path[:, :2]
    dist = np.array([goal_distance(p, goal_xy) for p in xy])
    success = np.maximum.accumulate(dist < SUCCESS_DISTANCE)
    motion = np.diff(xy, axis=0)
    states = np.zeros((steps, 8), dtype=np.float32)
    states[:, 0:2] = xy
    states[1:, 2:4] = motion  # velocity x dt, as the robot's state
    states[:, 4:6] = goal_xy
    states[:, 6] = dist
    actions = np.clip(motion / ACTION_SCALE, -1.0, 1.0).astype(np.float32)
    rewards = np.array([reach_reward(dist[t + 1], actions[t].astype(np.float64)) for t in range(steps - 1)],
                       dtype=np.float32)
    meta.update({"duration_s": round(steps * CONTROL_DT, 4), "fps": round(1 / CONTROL_DT), "goal_xy": _r(goal_xy),
                 "start_xyz": _r(start), "scene": "hand"})
    return Trajectory(frames=frames, boxes=boxes, states=states, actions=actions, env_rewards=rewards,
                      scores=success.astype(np.float32), success=bool(success[-1]), spec=spec,
                      demonstrator="hand", seed=int(seed), meta=meta)


def record_xarm_demo(env: ReachEnv, seed: int, views: tuple[str, ...] = (), image_size: int = 84,
                     spec: str = "xarm/reach:xarm:standard") -> Trajectory:
    """One robot demonstration: the expert at a per-episode speed, ending a few steps after it is over the goal.

    ``env`` is an unwrapped :class:`ReachEnv` (demos may outlast the RL TimeLimit); it renders
    ``views`` itself, so it may be made with any ``frame_views``.
    """
    rng = np.random.default_rng([seed, 1])  # a stream apart from the env's own seed
    steps_target = _demo_steps(rng)
    hold = int(rng.integers(2, 6))
    obs, info = env.reset(seed=int(seed))
    # A constant-speed approach that takes about the drawn number of steps (4 ramp steps cost ~2).
    travel = max(steps_target - hold - 3, 10)
    speed = float(np.clip(np.max(np.abs(obs[4:6] - obs[0:2])) / (ACTION_SCALE * travel), 0.02, 1.0))
    expert = ReachExpert(speed=speed, ramp=4)
    expert.reset(env)
    traj = record_expert_demo(env, expert, obs, info, views, image_size, spec=spec, demonstrator="xarm", seed=seed,
                              hold=hold, max_steps=DEMO_MAX_STEPS, min_steps=DEMO_MIN_STEPS, done=_over_the_goal)
    T = len(traj)
    traj.meta = {"speed": round(speed, 4), "duration_s": round(T * CONTROL_DT, 4), "fps": round(1 / CONTROL_DT),
                 "goal_xy": _r(traj.states[-1, 4:6]), "scene": "xarm", "goal_marker": "red_cylinder"}
    return traj


def _over_the_goal(prev_obs: np.ndarray | None, obs: np.ndarray, info: dict[str, Any]) -> bool:
    """The robot demo's end test: success, and close or no longer getting closer (a goal just outside the workspace)."""
    if prev_obs is None:
        return False
    d = float(obs[6])
    return info["success"] and (d < 0.01 or float(prev_obs[6]) - d < 5e-4)


# --- task ----------------------------------------------------------------------------------------


class ReachTask(MujocoTask):
    """xArm Reach (GraphIRL): RL on the xArm; demos from a human hand or the robot expert."""

    name = "xarm/reach"
    embodiments = ("xarm",)
    variants = ("standard",)
    demonstrators = ("hand", "xarm")
    views = ("third_person", "first_person")
    objects = ("effector", "goal")
    full_demo_count = 256
    episode_steps = EPISODE_STEPS
    gym_name = GYM_ID
    env_class = ReachEnv
    expert_class = ReachExpert
    record_hand = staticmethod(record_hand_demo)
    record_robot = staticmethod(record_xarm_demo)
