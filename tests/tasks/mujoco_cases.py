"""What the MuJoCo task tests share: each task's facts (:data:`CASES`), the info checks every step of every
task env passes, fixture factories and a cache of recorded demos.

``test_mujoco_tasks.py`` runs the contract every MuJoCo task keeps (gymnasium API, info, bad input,
determinism, expert and demo contracts) once per case; each task's own file tests what is particular to it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import (also in conftest.py)

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from irlbench.tasks import get_task
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.pusher.state_pusher import StatePusherEnv
from irlbench.tasks.xarm.peg_in_box import PegInBoxEnv
from irlbench.tasks.xarm.push import PushEnv
from irlbench.tasks.xarm.reach import ReachEnv
from irlbench.tasks.xarm.scene import GRASP_OFFSET

COMMON_INFO_KEYS = frozenset({"success", "is_success", "score", "env_reward", "distance", "unstable", "boxes"})
CONTACT_INFO_KEYS = frozenset({"success_05", "success_15"})
"""Also in the info of the tasks with contacts (all but Reach): this step's success at the logged thresholds."""
TABLE_INFO_KEYS = frozenset({"table_contact", "table_force", "table_collision"})
"""Also in Peg in Box's info: the peg pressed onto the table (appendix A's failure)."""


def _no_more_checks(info: dict) -> None:
    pass


def _peg_info(info: dict) -> None:
    assert type(info["table_contact"]) is bool and type(info["table_collision"]) is bool
    assert info["table_force"] >= 0.0 and (info["table_force"] > 0) <= info["table_contact"]


def _pusher_info(info: dict) -> None:
    assert info["env_reward"] in (0.0, 1.0) and info["indicator"] == (info["distance"] < 0.03)


# Each task's env put where a hand demo's scene was at its first state (the hand and the objects still there), from
# the demo's meta where it records the place: ``hand_start_in_env(env, demo) -> the env's observation there``.


def _reach_hand_start(env: ReachEnv, demo: Trajectory) -> np.ndarray:
    m = demo.meta
    return env.reset(seed=0, options={"start_xy": m["start_xyz"][:2], "goal_xy": m["goal_xy"]})[0]


def _push_hand_start(env: PushEnv, demo: Trajectory) -> np.ndarray:
    m = demo.meta
    options = {"start_xy": m["start_xyz"][:2], "object_xy": m["object_xy"], "goal_xy": m["goal_xy"]}
    return env.reset(seed=0, options=options)[0]


def _peg_hand_start(env: PegInBoxEnv, demo: Trajectory) -> np.ndarray:
    # The meta's start is the held object's; the palm's is the state's own (the mocap target is 0.172 above it).
    palm = demo.states[0, 0:3].astype(np.float64)
    options = {"start_xyz": palm + (0.0, 0.0, GRASP_OFFSET), "box_xy": demo.meta["box_xy"]}
    return env.reset(seed=0, options=options)[0]


def _pusher_hand_start(env: StatePusherEnv, demo: Trajectory) -> np.ndarray:
    # The meta has no hand start: the palm's is the state's own.
    m = demo.meta
    options = {"hand_xy": demo.states[0, 0:2], "puck_xy": m["puck_xy"], "goal_xy": m["goal_xy"]}
    return env.reset(seed=0, options=options)[0]


@dataclass(frozen=True)
class Case:
    """One MuJoCo task's facts, as the shared tests check them."""

    spec: str
    gym_id: str
    env_class: type
    episode_steps: int
    action_dim: int
    obs_dim: int
    dt: float
    """Seconds per env step (and per demo observation)."""
    info_keys: frozenset[str]
    """The keys of every step's ``info`` (``frames`` comes on top when the env renders views)."""
    success_rate: float
    """The least success rate of the expert (40 RL episodes) and of each demonstrator."""
    demonstrators: tuple[str, ...]
    hand_start_in_env: Callable[[Any, Trajectory], np.ndarray]
    """The env's observation with its effector, goal and objects where a hand demo's scene had them at its start."""
    xy_option: str = "goal_xy"
    """A ``reset`` option that places something at an (x, y)."""
    held_object_entries: tuple[int, ...] = ()
    """State entries a hand demo fills otherwise than the env can: the object a hand holds beside its palm (the
    robot's peg hangs 8 cm under the gripper, its frame turned with the gripper's)."""
    check_info: Callable[[dict], None] = _no_more_checks
    """The task's own checks of an ``info``, after :func:`check_info`'s."""
    clip_options: dict[str, Any] | None = None
    """``reset`` options for the action-clipping check: room to move along every axis."""
    blow_up_joint: str = ""
    """A joint whose absurd speed must end the episode as unstable."""
    absurd_spin: tuple[int, float] | None = None
    """(dof offset from ``blow_up_joint``'s first dof, speed): a finite speed that must end the episode too."""

    def __str__(self) -> str:
        return self.spec.replace("/", "-")


CASES = (
    Case(
        spec="xarm/reach",
        gym_id="irlbench/XArmReach-v0",
        env_class=ReachEnv,
        episode_steps=50,
        action_dim=2,
        obs_dim=8,
        dt=0.04,
        info_keys=COMMON_INFO_KEYS,
        success_rate=0.95,
        clip_options={"start_xy": (1.45, 0.3)},
        blow_up_joint="joint1",
        demonstrators=("hand", "xarm"),
        hand_start_in_env=_reach_hand_start,
    ),
    Case(
        spec="xarm/push",
        gym_id="irlbench/XArmPush-v0",
        env_class=PushEnv,
        episode_steps=50,
        action_dim=2,
        obs_dim=20,
        dt=0.04,
        info_keys=COMMON_INFO_KEYS | CONTACT_INFO_KEYS,
        success_rate=0.9,
        clip_options={"start_xy": (1.45, 0.3), "object_xy": (1.6, 0.2)},
        blow_up_joint="object_joint",
        absurd_spin=(3, 5000.0),
        demonstrators=("hand", "xarm"),
        hand_start_in_env=_push_hand_start,
    ),
    Case(
        spec="xarm/peg-in-box",
        gym_id="irlbench/XArmPegInBox-v0",
        env_class=PegInBoxEnv,
        episode_steps=50,
        action_dim=3,
        obs_dim=26,
        dt=0.02,
        info_keys=COMMON_INFO_KEYS | CONTACT_INFO_KEYS | TABLE_INFO_KEYS | {"distance_xy"},
        success_rate=0.9,
        check_info=_peg_info,
        blow_up_joint="chain1_joint",
        demonstrators=("hand", "xarm"),
        hand_start_in_env=_peg_hand_start,
        xy_option="box_xy",
        held_object_entries=(9, 10, 11, 12, 13, 14, 15, 23, 24),
    ),
    Case(
        spec="mujoco/state-pusher",
        gym_id="irlbench/StatePusher-v0",
        env_class=StatePusherEnv,
        episode_steps=100,
        action_dim=2,
        obs_dim=7,
        dt=0.02,
        info_keys=COMMON_INFO_KEYS | CONTACT_INFO_KEYS | {"indicator", "distance_l2"},
        success_rate=0.9,
        check_info=_pusher_info,
        blow_up_joint="puck_joint",
        absurd_spin=(5, 3000.0),
        demonstrators=("hand", "effector"),
        hand_start_in_env=_pusher_hand_start,
    ),
)
DEMO_CASES = [pytest.param(c, d, id=f"{c}-{d}") for c in CASES for d in c.demonstrators]


def check_info(case: Case, info: dict, frames: tuple[int, ...] | None = None) -> None:
    """The info contract of ``irlbench.tasks.base`` and the task's own keys, on one ``info`` (of a reset or a step)."""
    assert case.info_keys | ({"frames"} if frames else set()) == set(info)
    assert type(info["success"]) is bool and info["is_success"] is info["success"]
    assert info["score"] == (1.0 if info["success"] else 0.0) and isinstance(info["score"], float)
    assert isinstance(info["env_reward"], float) and info.get("unstable", False) is False
    if "success_05" in info:  # this step's distance at the logged thresholds, not latched
        assert info["success_05"] == (info["distance"] < 0.05) and info["success_15"] == (info["distance"] < 0.15)
    assert info["boxes"].dtype == np.float32 and info["boxes"].shape == (len(case.env_class.objects), 4)
    assert np.all(info["boxes"][:, 2:] > info["boxes"][:, :2])
    if frames:
        assert info["frames"].dtype == np.uint8 and info["frames"].shape == frames
    case.check_info(info)


def task_fixture(spec: str):
    """A module-scoped ``task`` fixture: the registry's task object of ``spec``."""

    @pytest.fixture(scope="module")
    def task():
        return get_task(spec)

    return task


def env_fixture(env_class: type):
    """An ``env`` fixture: a fresh, unwrapped ``env_class()``, closed after the test."""

    @pytest.fixture()
    def env():
        e = env_class()
        yield e
        e.close()

    return env


@functools.cache
def recorded_demos(spec: str, demonstrator: str) -> tuple[Trajectory, ...]:
    """Demos of seeds 0, 1, ... (40 of ``hand``, 20 of the robot) without frames, recorded once per test session."""
    task = get_task(spec)
    n = 40 if demonstrator == "hand" else 20
    return tuple(task.record_demo(task.resolve(spec), demonstrator, seed) for seed in range(n))
