"""Stage 1: tasks — environments, experts, cameras, object boxes, demonstrations.

``import tasks`` is cheap: it loads neither MuJoCo nor pymunk. Task families register
themselves here by ``"module:attr"`` and are imported at first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from irlbench.tasks.base import Policy, Task, TaskSpec
from irlbench.tasks.errors import ConfigError, CorruptFileError, IrlbenchError, ShapeError, UnknownNameError
from irlbench.tasks.registry import Registry

if TYPE_CHECKING:
    import gymnasium as gym

registry: Registry[type[Task]] = Registry("task")
registry.register("xarm/reach", "irlbench.tasks.xarm.reach:ReachTask")
registry.register("xarm/push", "irlbench.tasks.xarm.push:PushTask")
registry.register("xarm/peg-in-box", "irlbench.tasks.xarm.peg_in_box:PegInBoxTask")
registry.register("mujoco/state-pusher", "irlbench.tasks.pusher.state_pusher:StatePusherTask")
registry.register("xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopTask")

_GYM_IDS = {
    "irlbench/XArmReach-v0": ("xarm/reach", "irlbench.tasks.xarm.reach:ReachEnv", {"max_episode_steps": 50}),
    "irlbench/XArmPush-v0": ("xarm/push", "irlbench.tasks.xarm.push:PushEnv", {"max_episode_steps": 50}),
    "irlbench/XArmPegInBox-v0": (
        "xarm/peg-in-box", "irlbench.tasks.xarm.peg_in_box:PegInBoxEnv", {"max_episode_steps": 50}),
    "irlbench/StatePusher-v0": (
        "mujoco/state-pusher", "irlbench.tasks.pusher.state_pusher:StatePusherEnv", {"max_episode_steps": 100}),
    "irlbench/SweepToTop-Gripper-Standard-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "gripper", "variant": "standard"}}),
    "irlbench/SweepToTop-Gripper-Diverse-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "gripper", "variant": "diverse"}}),
    "irlbench/SweepToTop-Shortstick-Standard-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "shortstick", "variant": "standard"}}),
    "irlbench/SweepToTop-Shortstick-Diverse-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "shortstick", "variant": "diverse"}}),
    "irlbench/SweepToTop-Mediumstick-Standard-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "mediumstick", "variant": "standard"}}),
    "irlbench/SweepToTop-Mediumstick-Diverse-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 100, "kwargs": {"embodiment": "mediumstick", "variant": "diverse"}}),
    "irlbench/SweepToTop-Longstick-Standard-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 50, "kwargs": {"embodiment": "longstick", "variant": "standard"}}),
    "irlbench/SweepToTop-Longstick-Diverse-v0": (
        "xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv",
        {"max_episode_steps": 50, "kwargs": {"embodiment": "longstick", "variant": "diverse"}}),
}


def get_task(name: str | TaskSpec) -> Task:
    """The task object for a name or spec (``xarm/reach``, ``xarm/reach:xarm``)."""
    spec = TaskSpec.parse(name)
    return registry.get(spec.task)()


def make_env(spec: str | TaskSpec, **kwargs: object) -> gym.Env:
    """Make the env of a task spec (see :meth:`Task.make_env`)."""
    task = get_task(spec)
    return task.make_env(task.resolve(spec), **kwargs)


def register_gym_envs() -> None:
    """Register every task env with gymnasium under the ``irlbench/`` namespace (idempotent)."""
    import gymnasium as gym

    for gym_id, (_, entry, *extra) in _GYM_IDS.items():
        # An optional third item holds more gym.register arguments (e.g. max_episode_steps).
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=entry, **(extra[0] if extra else {}))


__all__ = [
    "ConfigError",
    "CorruptFileError",
    "IrlbenchError",
    "Policy",
    "ShapeError",
    "Task",
    "TaskSpec",
    "UnknownNameError",
    "get_task",
    "make_env",
    "register_gym_envs",
    "registry",
]
