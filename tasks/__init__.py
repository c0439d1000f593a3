"""Stage 1: tasks — environments, experts, cameras, object boxes, demonstrations.

``import irlbench.tasks`` is cheap: it loads neither MuJoCo nor pymunk. Task families register themselves here
by ``"module:attr"`` and are imported at first use; the import also registers every task env with gymnasium
under the ``irlbench/`` namespace, with string entry points (as gymnasium-robotics does), so::

    import gymnasium as gym
    import irlbench.tasks

    gym.register_envs(irlbench.tasks)  # a no-op that keeps linters from dropping the import
    env = gym.make("irlbench/XArmReach-v0")

works without more calls (:func:`register_gym_envs` stays, idempotent, for callers that call it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from irlbench.tasks.base import Policy, Task, TaskSpec
from irlbench.tasks.errors import ConfigError, CorruptFileError, IrlbenchError, ShapeError, UnknownNameError
from irlbench.tasks.registry import Registry

registry: Registry[type[Task]] = Registry("task")
registry.register("xarm/reach", "irlbench.tasks.xarm.reach:ReachTask")
registry.register("xarm/push", "irlbench.tasks.xarm.push:PushTask")
registry.register("xarm/peg-in-box", "irlbench.tasks.xarm.peg_in_box:PegInBoxTask")
registry.register("mujoco/state-pusher", "irlbench.tasks.pusher.state_pusher:StatePusherTask")
registry.register("xmagical/sweep-to-top", "irlbench.tasks.xmagical.sweep_to_top:SweepToTopTask")

TASK_CODE: dict[str, int] = {
    "xmagical/sweep-to-top": 2,  # 2: the finger motor's dead band and squares' vertex order as the original (issue 21)
}
"""A task family's code version: bump it when a change to the family's env, experts or demonstrators changes what
runs on it, so demo recipes, fit keys and run ids on its tasks change (and nothing computed before is reused). A
family not listed is at version 1, which leaves every id as it was before versions existed."""


def task_code(spec: str | TaskSpec) -> int:
    """The code version of ``spec``'s task family (:data:`TASK_CODE`); cheap: imports no env."""
    return TASK_CODE.get(TaskSpec.parse(spec).task, 1)


DEMONSTRATOR_CODE: dict[tuple[str, str], int] = {
    # 2: the hand's push ends holding behind the pushed object, without withdrawing (issue 23: the withdrawal made
    # every reward's goal a hand far from the object, a pose the robot's pushes never reach)
    ("xarm/push", "hand"): 2,
    ("mujoco/state-pusher", "hand"): 2,
}
"""A demonstrator's code version on a task family: bump it when a change to how that demonstrator records demos
changes them, so its demo recipes and fit keys change (and the learned-reward runs reading them) while the env and
every env-reward run keep their ids. Not listed: version 1, every id as before versions existed."""


def demonstrator_code(spec: str | TaskSpec, demonstrator: str) -> int:
    """The code version of ``demonstrator``'s demos on ``spec``'s family (:data:`DEMONSTRATOR_CODE`); ``""`` is
    the family's default demonstrator. Cheap: makes no env."""
    family = TaskSpec.parse(spec).task
    if not any(f == family for f, _ in DEMONSTRATOR_CODE):
        return 1
    if not demonstrator:  # only for a listed family: its module is imported, no env made
        demonstrator = get_task(family).demonstrators[0]
    return DEMONSTRATOR_CODE.get((family, demonstrator), 1)


# gymnasium ids: entry points are "module:Class" strings, imported at gym.make (the env's module is the
# task's: a Task's ``gym_id`` names the same id, which the tests check).
GYM_ENVS: dict[str, dict[str, Any]] = {
    "irlbench/XArmReach-v0": {"entry_point": "irlbench.tasks.xarm.reach:ReachEnv", "max_episode_steps": 50},
    "irlbench/XArmPush-v0": {"entry_point": "irlbench.tasks.xarm.push:PushEnv", "max_episode_steps": 50},
    "irlbench/XArmPegInBox-v0": {
        "entry_point": "irlbench.tasks.xarm.peg_in_box:PegInBoxEnv", "max_episode_steps": 50},
    "irlbench/StatePusher-v0": {
        "entry_point": "irlbench.tasks.pusher.state_pusher:StatePusherEnv", "max_episode_steps": 100},
}
# X-MAGICAL's eight (embodiment, variant) envs, named as ``sweep_to_top.gym_id`` names them; the long stick's
# episodes are 50 steps (appendix).
for _embodiment, _steps in (("gripper", 100), ("shortstick", 100), ("mediumstick", 100), ("longstick", 50)):
    for _variant in ("standard", "diverse"):
        GYM_ENVS[f"irlbench/SweepToTop-{_embodiment.capitalize()}-{_variant.capitalize()}-v0"] = {
            "entry_point": "irlbench.tasks.xmagical.sweep_to_top:SweepToTopEnv", "max_episode_steps": _steps,
            "kwargs": {"embodiment": _embodiment, "variant": _variant}}


def get_task(name: str | TaskSpec) -> Task:
    """The task object for a name or spec (``xarm/reach``, ``xarm/reach:xarm``)."""
    spec = TaskSpec.parse(name)
    return registry.get(spec.task)()


def make_env(spec: str | TaskSpec, **kwargs: object) -> gym.Env:
    """Make the env of a task spec (see :meth:`Task.make_env`)."""
    task = get_task(spec)
    return task.make_env(task.resolve(spec), **kwargs)


def register_gym_envs() -> None:
    """Register every task env with gymnasium under the ``irlbench/`` namespace (idempotent; done at import)."""
    for gym_id, spec in GYM_ENVS.items():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, **spec)


register_gym_envs()

__all__ = [
    "GYM_ENVS",
    "DEMONSTRATOR_CODE",
    "TASK_CODE",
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
