"""State Pusher: documented choices, RLV's success indicator on constructed states, the goal-conditioned
observation, the effector's servo target, boxes, demo lengths and rewards (the contract all MuJoCo tasks keep is
in test_mujoco_tasks.py)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import (also in conftest.py)

import numpy as np
import pytest

from irlbench.tasks.mujoco.hand import HandScene
from irlbench.tasks.pusher import state_pusher as S
from tests.tasks.mujoco_cases import env_fixture, recorded_demos, task_fixture

SPEC = "mujoco/state-pusher"
task = task_fixture(SPEC)
env = env_fixture(S.StatePusherEnv)


ZERO = np.zeros(2, np.float32)


# --- documented choices and task attributes ---------------------------------------------------


def test_documented_choices():
    flat = " ".join(S.StatePusherEnv.__doc__.split())
    # the open choices are named next to the values the env uses
    for phrase in (
        "Our choices",
        "U(-0.15, 0.15)",
        "U(0.70, 0.85)",
        "(0, 0.4)",
        "0.02 m of target motion",
        "0.004 s",
        "success latched",
        "L1 norm",
        "100-step horizon",
    ):
        assert phrase in flat, phrase
    assert (S.GOAL_LOW.tolist(), S.GOAL_HIGH.tolist()) == ([-0.15, 0.70], [0.15, 0.85])
    assert S.ACTION_SCALE == 0.02 and S.TIMESTEP == 0.004 and S.N_SUBSTEPS == 5 and S.HAND_START.tolist() == [0, 0.4]


def test_task_attributes(task):
    assert task.name == "mujoco/state-pusher" and task.embodiments == ("effector",)
    assert task.demonstrators == ("hand", "effector") and task.views == ("third_person", "top_down")
    assert task.objects == ("effector", "puck", "goal") and task.episode_steps == 100


# --- the goal-conditioned state and RLV's indicator on constructed states ---------------------


def test_observation_and_randomised_goal(env):
    goals = []
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        assert obs[0:3] == pytest.approx([0.0, 0.4, 0.05], abs=1e-4)
        assert obs[4] == pytest.approx(0.6, abs=1e-3) and -0.1 <= obs[3] <= 0.1
        assert obs[5:7] == pytest.approx(env.goal_pos[:2]) and obs[3:5] == pytest.approx(env.puck_pos[:2])
        goals.append(obs[5:7])
    goals = np.array(goals)
    assert np.all(goals >= S.GOAL_LOW - 1e-6) and np.all(goals <= S.GOAL_HIGH + 1e-6)
    assert goals.std(axis=0).min() > 0.03  # the goal moves


@pytest.mark.parametrize(("l1", "success"), [(0.029, True), (0.031, False)])
def test_success_indicator_is_l1(env, l1, success):
    env.reset(seed=0, options={"puck_xy": (0.0, 0.6), "goal_xy": (0.1, 0.8)})
    for _ in range(3):
        env.step(ZERO)
    puck = env.puck_pos[:2]
    env.set_goal(puck + [0.4 * l1, -0.6 * l1])  # L2 distance 0.72 x L1: the norm matters
    obs, reward, _, _, info = env.step(ZERO)
    assert info["distance"] == pytest.approx(l1, abs=2e-4) and info["distance_l2"] < 0.025
    assert info["indicator"] is success and info["success"] is success and reward == float(success)
    assert info["success_05"] and info["success_15"] and obs[5:7] == pytest.approx(env.goal_pos[:2])


def test_success_latches_but_the_reward_does_not(env):
    env.reset(seed=0, options={"puck_xy": (0.0, 0.6), "goal_xy": (0.0, 0.62)})
    env.set_goal(env.puck_pos[:2] + [0.01, 0.0])
    _, reward, _, _, info = env.step(ZERO)
    assert info["success"] and reward == 1.0
    env.set_goal((0.1, 0.8))
    _, reward, _, _, info = env.step(ZERO)
    assert info["success"] and info["is_success"] and not info["indicator"] and reward == 0.0
    assert not info["success_15"]
    assert not env.reset(seed=1)[1]["success"]


def test_effector_follows_its_target_within_the_hand_box(env):
    env.reset(seed=0, options={"puck_xy": (0.1, 0.6)})
    for _ in range(40):  # push the target past the hand box's corner
        env.step(np.array([-1.0, -1.0], np.float32))
    assert env.target_pos == pytest.approx([-0.28, 0.3])
    assert env.effector_pos == pytest.approx([-0.28, 0.3, 0.05], abs=2e-3)
    env.step(np.array([1.0, 0.5], np.float32))
    assert env.target_pos == pytest.approx([-0.26, 0.31])
    for _ in range(5):
        obs, *_ = env.step(ZERO)
    assert obs[0:2] == pytest.approx([-0.26, 0.31], abs=1e-3)


# --- boxes and views --------------------------------------------------------------------------


def test_boxes_and_views(env):
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.array([0.3, 1.0], np.float32))
    boxes = env.boxes()
    scene = HandScene(S.build_pusher_xml(agent="hand"))
    scene.set_body("puck", env.puck_pos, env.data.xquat[env._puck_body])
    scene.set_body("goal", env.goal_pos)
    scene.forward()
    np.testing.assert_allclose(scene.geom_box("puck_geom"), boxes[1], atol=1e-5)
    np.testing.assert_allclose(scene.geom_box("goal_marker", min_z=0.0), boxes[2], atol=1e-5)
    scene.close()
    frames = env.render_views(("third_person", "top_down"), 48)
    assert frames.shape == (2, 48, 48, 3) and all(f.std() > 5 for f in frames)


# --- demonstrators ----------------------------------------------------------------------------


@pytest.mark.parametrize("demonstrator", ["hand", "effector"])
def test_demonstrator_lengths_and_rewards(demonstrator):
    trajs = recorded_demos(SPEC, demonstrator)
    if demonstrator == "hand":
        seconds = np.array([len(t) for t in trajs]) * S.CONTROL_DT
        assert seconds.min() >= 1.5 - 1e-9 and seconds.max() <= 6.0 + 1e-9 and 2.0 < seconds.mean() < 4.0
        assert len({t.meta["goal_marker"] for t in trajs}) >= 8 and len({t.meta["object_colour"] for t in trajs}) >= 4
    for t in trajs:
        d = np.abs(t.states[1:, 3:5] - t.states[1:, 5:7]).sum(axis=1)
        np.testing.assert_array_equal(t.env_rewards, (d < 0.03).astype(np.float32))
        assert np.all(t.states[:, 2] == pytest.approx(0.05, abs=1e-3))
