"""The base of every MuJoCo task env (xArm Reach, Push, Peg in Box; the state Pusher): one reset/step skeleton.

:class:`MujocoTaskEnv` does what the four envs share, once: the rendering arguments and views, the action checks,
the episode's latched success, the unstable-simulation ending, the ``info`` contract of
:mod:`irlbench.tasks.base`, and (for the tasks with one) the goal marker on the table. A task fills in the hooks
(``_scene_xml``, ``_place``, ``_act``, ``_observe``, ``_reward``, ``_task_info``, ``boxes``); its own docstring
documents the env as gymnasium's do.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from irlbench.tasks.errors import ShapeError
from irlbench.tasks.mujoco.camera import Projector, geom_box_corners
from irlbench.tasks.mujoco.render import ViewRenderer

MAX_QVEL = 1e3
"""A joint speed above this (m/s or rad/s) counts as a blow-up, even where MuJoCo has not flagged one."""

StepResult = tuple[np.ndarray, float, bool, bool, dict[str, Any]]


def unstable_reason(data: mujoco.MjData, time_expected: float, timestep: float) -> str | None:
    """Why the simulation went unstable in the steps that should have reached ``time_expected``, or None.

    When MuJoCo finds NaN, inf or a value above 1e10 in qpos, qvel or qacc it warns
    (mjWARN_BADQPOS/BADQVEL/BADQACC) and resets the state, time included: a clock behind
    ``time_expected`` is that reset (one float comparison, cheaper than reading the warning counters).
    """
    if data.time < time_expected - 0.5 * timestep:
        return ("MuJoCo found NaN, inf or a huge value in the state or accelerations (mjWARN_BADQPOS/"
                "BADQVEL/BADQACC) and reset the simulation")
    # Python floats: this runs every step, and numpy reductions over a dozen speeds cost more than the loop.
    qvel = data.qvel.tolist()
    if not qvel:
        return None
    speed = max(max(qvel), -min(qvel))
    if not math.isfinite(sum(qvel)):  # NaN or inf somewhere (max and min may skip a NaN)
        speed = math.nan
    if not math.isfinite(speed) or speed > MAX_QVEL:
        return f"a joint speed of {speed:.3g} exceeds {MAX_QVEL:g}"
    return None


def finite_vector(value: Sequence[float], n: int, what: str) -> np.ndarray:
    """``value`` as ``n`` finite float64 numbers; ``what`` names it in the error."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):  # not numbers at all: the same message
        v = np.full(n, np.nan)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be {n} finite numbers, got {value!r}")
    return v


def option_vector(options: dict[str, Any], key: str, n: int, default: np.ndarray) -> np.ndarray:
    """The ``reset`` option ``key`` as ``n`` finite numbers, or ``default`` where it is absent or None."""
    value = options.get(key)
    return default if value is None else finite_vector(value, n, key)


def unwrapped_with(env: gym.Env | None, attribute: str) -> Any | None:
    """The unwrapped ``env`` if it has ``attribute`` (an expert reads its target there), else None.

    The scripted experts plan from the observation alone when they get no env (or one without that target).
    """
    inner = getattr(env, "unwrapped", None)
    return inner if hasattr(inner, attribute) else None


class MujocoTaskEnv(gym.Env, ABC):
    """A MuJoCo task env: the shared skeleton of ``reset`` and ``step`` around the task's hooks.

    ``reset`` seeds, calls :meth:`_place` (the episode's start state, settled), reads the goal marker's box,
    :meth:`_observe` and returns ``info``. ``step`` checks the action (shape, finite, clipped to [-1, 1]), runs
    :meth:`_act` (move the targets, run the substeps), ends the episode if the simulation went unstable (truncated,
    with the last finite observation; stepping again before ``reset`` is an error), else observes, latches success
    (``distance < success_distance``) and returns :meth:`_reward` and ``info``.

    Subclasses set the class attributes below, extend ``__init__`` (``super().__init__`` first: it builds the
    model from :meth:`_scene_xml`) and implement the hooks; :meth:`_observe` sets ``self._distance``, the measure
    success and ``info["distance"]`` use.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}
    env_name: ClassVar[str]
    """Names the env in error messages (``XArmReach``)."""
    views: ClassVar[tuple[str, ...]]
    """Camera names; ``boxes`` are in the first one's image."""
    objects: ClassVar[tuple[str, ...]]
    """The object order of ``boxes``."""
    action_dim: ClassVar[int]
    obs_dim: ClassVar[int]
    n_substeps: ClassVar[int]
    """MuJoCo steps per env step."""
    success_distance: ClassVar[float]
    """Success (latched over the episode) is ``distance < success_distance``."""
    goal_marker_z: ClassVar[float | None] = None
    """The table-top height the goal marker (mocap body ``goal``, geom ``goal_marker``) stands at; None: no marker."""

    def __init__(self, render_mode: str | None = None, frame_views: Sequence[str] = (), image_size: int = 84):
        # The rendering arguments are checked before anything is built.
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}; supported: rgb_array or None")
        self.frame_views = self._check_views(frame_views)
        if int(image_size) < 1:
            raise ValueError(f"image_size must be a positive integer, got {image_size!r}")
        self.render_mode = render_mode
        self.image_size = int(image_size)

        self.model = mujoco.MjModel.from_xml_string(self._scene_xml())
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._timestep = float(m.opt.timestep)
        self.control_dt = self._timestep * self.n_substeps
        self._views = ViewRenderer(m)
        mujoco.mj_forward(m, self.data)
        self._projector = Projector(m, self.views[0])
        self._projector.update(self.data)  # a world-fixed camera
        if self.goal_marker_z is not None:
            self._goal = int(m.body("goal").mocapid[0])
            self._goal_geom = m.geom("goal_marker").id
        self._goal_box = np.zeros(4, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_dim,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.obs_dim,), dtype=np.float32)
        self._obs = np.zeros(self.obs_dim, dtype=np.float32)
        self._distance = 0.0
        self._success = False
        self._ended = False
        self._end_reason = ""
        self._last_info: dict[str, Any] = {}

    # --- gymnasium API ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._ended = False
        self._place(self.np_random, options or {})
        if self.goal_marker_z is not None:
            self._goal_box = self._marker_box()
        obs = self._observe()
        self._success = self._distance < self.success_distance
        return obs, self._info(0.0)

    def step(self, action: np.ndarray) -> StepResult:
        a = self._check_action(action)
        time_expected = self.data.time + self.n_substeps * self._timestep
        self._act(a)
        reason = unstable_reason(self.data, time_expected, self._timestep)
        if reason is not None:
            return self._end_unstable(reason, self._reward(a))
        obs = self._observe()
        if self._distance < self.success_distance:
            self._success = True
        reward = self._reward(a)
        return obs, reward, False, False, self._info(reward)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.render_views(self.views[:1], self.image_size)[0]

    def close(self) -> None:
        self._views.close()

    # --- task helpers ----------------------------------------------------------------------------

    def render_views(self, views: Sequence[str], size: int) -> np.ndarray:
        """(V, size, size, 3) uint8 renders of the current state, rows top-down."""
        return self._views.render(self.data, self._check_views(views), int(size))

    @property
    def goal_pos(self) -> np.ndarray:
        """World position (3,) of the goal."""
        return self.data.mocap_pos[self._goal].copy()

    def set_goal(self, xy: Sequence[float]) -> None:
        """Move the goal marker to ``xy`` (the next step's distance and boxes use it)."""
        if self.goal_marker_z is None:
            raise TypeError(f"{self.env_name} has no goal marker to move: its goal is part of the scene (set by reset)")
        goal = finite_vector(xy, 2, "goal xy")
        self.data.mocap_pos[self._goal] = (goal[0], goal[1], self.goal_marker_z)
        mujoco.mj_kinematics(self.model, self.data)
        self._goal_box = self._marker_box()

    # --- hooks -----------------------------------------------------------------------------------

    @abstractmethod
    def _scene_xml(self) -> str:
        """The MJCF of the env's scene."""

    @abstractmethod
    def _place(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Put the episode's start state (drawn from ``rng``, or as ``options`` say) in the simulation and settle it."""

    @abstractmethod
    def _act(self, action: np.ndarray) -> None:
        """Apply the checked, clipped ``action`` (float64) to the targets and run the step's ``n_substeps``."""

    @abstractmethod
    def _observe(self) -> np.ndarray:
        """The observation of the current state (a fresh array); sets ``self._distance`` and the task's measures."""

    @abstractmethod
    def _reward(self, action: np.ndarray) -> float:
        """The env reward of the step that applied ``action``, from the measures :meth:`_observe` left."""

    @abstractmethod
    def _task_info(self) -> dict[str, Any]:
        """The task's own ``info`` keys (beside the contract's), from the measures :meth:`_observe` left."""

    @abstractmethod
    def boxes(self) -> np.ndarray:
        """(len(objects), 4) float32 normalised boxes of the objects in the first view's image."""

    # --- internals -------------------------------------------------------------------------------

    def _check_views(self, views: Sequence[str]) -> tuple[str, ...]:
        views = tuple(views)
        for v in views:
            if v not in self.views:
                raise ValueError(f"unknown camera view {v!r}; known: {', '.join(self.views)}")
        return views

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        """The action as float64, clipped to [-1, 1]; NaN/inf and wrong shapes are errors, as is a step after a
        blow-up."""
        if self._ended:
            raise RuntimeError(f"{self.env_name} episode ended because the simulation went unstable "
                               f"({self._end_reason}); call reset() before stepping again")
        a = np.asarray(action, dtype=np.float64)
        n = self.action_dim
        if a.shape != (n,):
            axes = ", ".join(("dx", "dy", "dz")[:n])
            raise ShapeError(f"{self.env_name} action must have shape ({n},) ({axes}), got shape {a.shape}")
        # Python floats: this runs every step, and numpy calls on 2- or 3-vectors cost more than the arithmetic.
        values = a.tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"{self.env_name} action contains NaN or inf: {values}; actions must be finite")
        return np.array([min(max(v, -1.0), 1.0) for v in values])

    def _marker_box(self) -> np.ndarray:
        """(4,) float32 box of the goal marker (its part above the table top)."""
        return self._projector.box(geom_box_corners(self.model, self.data, self._goal_geom, min_z=self.goal_marker_z))

    def _info(self, reward: float) -> dict[str, Any]:
        """The contract's ``info`` (see :mod:`irlbench.tasks.base`) with the task's keys; kept for an unstable step."""
        success = self._success
        info = {
            "success": success,
            "is_success": success,
            "score": 1.0 if success else 0.0,
            "env_reward": reward,
            "distance": self._distance,
            **self._task_info(),
            "unstable": False,
            "boxes": self.boxes(),
        }
        if self.frame_views:
            info["frames"] = self._views.render(self.data, self.frame_views, self.image_size)
        self._last_info = info
        return info

    def _end_unstable(self, reason: str, reward: float) -> StepResult:
        """End the episode (truncated) with the last finite observation and ``info`` flagging why."""
        self._ended, self._end_reason = True, reason
        info = dict(self._last_info)
        info.update(env_reward=reward, unstable=True, unstable_reason=reason)
        return self._obs.copy(), reward, False, True, info
