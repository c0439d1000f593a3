"""What the MuJoCo tasks share as tasks: the Task wrapper and the robot demonstrator's recording loop.

xArm Reach, Push and Peg in Box and the state Pusher are each an env, a scripted expert and two
demonstrators: ``hand`` (a scripted human-like hand in a robot-free scene) and a robot (``xarm`` or
``effector``: the expert, at a pace drawn per episode, on the env). :class:`MujocoTask` wires them
into the :class:`~irlbench.tasks.base.Task` contract; the robot demonstrators record with
:func:`record_expert_demo`. What is task-specific (env, expert, the demonstrators' motions, paces,
lengths and meta) stays in the task modules.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit
from irlbench.tasks.base import Policy, Task, TaskSpec
from irlbench.tasks.demos import Trajectory


def empty_frames(steps: int, size: int) -> np.ndarray:
    """The frames of a demo recorded without views: (steps, 0, size, size, 3) uint8."""
    return np.zeros((steps, 0, size, size, 3), dtype=np.uint8)


def succeeded(prev_obs: np.ndarray | None, obs: np.ndarray, info: dict[str, Any]) -> bool:
    """:func:`record_expert_demo`'s default end test: the env's (latched) success, at reset too."""
    return info["success"]


def record_expert_demo(
    env: gym.Env,
    expert: Policy,
    obs: np.ndarray,
    info: dict[str, Any],
    views: tuple[str, ...],
    image_size: int,
    *,
    spec: str,
    demonstrator: str,
    seed: int,
    hold: int,
    max_steps: int,
    min_steps: int = 10,
    done: Callable[..., bool] = succeeded,
) -> Trajectory:
    """One robot demonstration: ``expert`` on ``env`` from the state ``env.reset`` returned (``obs``, ``info``).

    ``env`` is unwrapped (demos may outlast the RL TimeLimit) and renders ``views`` itself; the
    caller has reset it and the expert. The expert's actions, clipped to [-1, 1], are stepped and
    kept. The demo ends ``hold`` steps after ``done(prev_obs, obs, info)`` first holds (``prev_obs``
    is None at the reset), once it has at least ``min_steps`` observations; or at ``max_steps``
    observations; or before a step that ``info["unstable"]`` flags (that step is not kept). The
    trajectory's ``meta`` is empty: the caller sets it (it may use ``len(traj)`` and ``traj.states[-1]``).
    """

    def frame() -> np.ndarray:
        return env.render_views(views, image_size) if views else np.zeros((0, image_size, image_size, 3), np.uint8)

    states, boxes, frames, actions, rewards = [obs], [info["boxes"]], [frame()], [], []
    scores = [float(info["score"])]
    done_at = 0 if done(None, obs, info) else None
    while len(states) < max_steps:
        a = np.clip(expert.act(obs), -1.0, 1.0)
        prev_obs = obs
        obs, reward, _, _, info = env.step(a)
        if info.get("unstable", False):
            break
        states.append(obs)
        boxes.append(info["boxes"])
        frames.append(frame())
        actions.append(a)
        rewards.append(reward)
        scores.append(float(info["score"]))
        if done_at is None and done(prev_obs, obs, info):
            done_at = len(states)
        if done_at is not None and len(states) >= max(done_at + hold, min_steps):
            break
    T = len(states)
    return Trajectory(
        frames=np.stack(frames) if views else empty_frames(T, image_size),
        boxes=np.stack(boxes).astype(np.float32),
        states=np.stack(states).astype(np.float32),
        actions=np.stack(actions).astype(np.float32),
        env_rewards=np.asarray(rewards, dtype=np.float32),
        scores=np.asarray(scores, dtype=np.float32),
        success=bool(scores[-1] > 0),
        spec=spec,
        demonstrator=demonstrator,
        seed=int(seed),
    )


class MujocoTask(Task):
    """A MuJoCo task: its env in a TimeLimit, its scripted expert, a ``hand`` and a robot demonstrator.

    Subclasses set the :class:`~irlbench.tasks.base.Task` attributes (``demonstrators`` is ``("hand", <robot>)``)
    and the five below. The robot's demos all run on one unwrapped ``env_class()`` per task object.
    """

    gym_name: ClassVar[str]
    """The gymnasium id (``irlbench/...``) of the env."""
    env_class: ClassVar[type[gym.Env]]
    """The env; ``make_env`` puts it in an ``episode_steps`` TimeLimit."""
    expert_class: ClassVar[Callable[[], Policy]]
    """The scripted expert, at its default settings."""
    record_hand: ClassVar[Callable[..., Trajectory]]
    """``record_hand(seed, views, image_size, spec=...)``: one ``hand`` demo (a staticmethod)."""
    record_robot: ClassVar[Callable[..., Trajectory]]
    """``record_robot(env, seed, views, image_size, spec=...)``: one robot demo on ``env`` (a staticmethod)."""

    def __init__(self) -> None:
        self._demo_env: gym.Env | None = None

    def gym_id(self, spec: TaskSpec | str) -> str:
        self.resolve(spec)
        return self.gym_name

    def make_env(
        self, spec: TaskSpec | str, *, frame_views: tuple[str, ...] = (), image_size: int = 84, **kwargs: Any
    ) -> gym.Env:
        self.resolve(spec)
        env = self.env_class(frame_views=self.check_views(tuple(frame_views)), image_size=image_size, **kwargs)
        return TimeLimit(env, max_episode_steps=self.episode_steps)

    def expert(self, spec: TaskSpec | str) -> Policy:
        self.resolve(spec)
        return self.expert_class()

    def record_demo(
        self, spec: TaskSpec | str, demonstrator: str, seed: int, *, views: tuple[str, ...] = (), image_size: int = 84
    ) -> Trajectory:
        spec = self.resolve(spec)
        demonstrator = self.check_demonstrator(demonstrator)
        views = self.check_views(tuple(views))
        if demonstrator == "hand":
            return self.record_hand(seed, views, image_size, spec=str(spec))
        if self._demo_env is None:  # one env (and its renderers) for all robot demos of this task object
            self._demo_env = self.env_class()
        return self.record_robot(self._demo_env, seed, views, image_size, spec=str(spec))
