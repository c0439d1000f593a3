"""xArm Peg in Box: 3-D success and reward on constructed states, the table-collision failure, boxes, demo lengths
and rewards (the contract all MuJoCo tasks keep is in test_mujoco_tasks.py)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import (also in conftest.py)

import numpy as np
import pytest

from irlbench.tasks.mujoco.hand import HandScene
from irlbench.tasks.xarm import peg_in_box as G
from irlbench.tasks.xarm.scene import BOX_GOAL_OFFSET, BOX_WALLS, GRASP_OFFSET, SceneOptions, build_scene_xml
from tests.tasks.mujoco_cases import env_fixture, recorded_demos, task_fixture

SPEC = "xarm/peg-in-box"
task = task_fixture(SPEC)
env = env_fixture(G.PegInBoxEnv)


def _still(env: G.PegInBoxEnv, steps: int = 5) -> np.ndarray:
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(3, np.float32))
    return obs


def _put_goal_at(env: G.PegInBoxEnv, goal: np.ndarray) -> None:
    env.set_box(goal - np.asarray(BOX_GOAL_OFFSET))


# --- task attributes --------------------------------------------------------------------------


def test_task_attributes(task):
    assert task.name == "xarm/peg-in-box" and task.demonstrators == ("hand", "xarm")
    assert task.objects == ("peg", "box") and task.full_demo_count == 162 and task.episode_steps == 50
    assert task.views == ("third_person", "first_person")


# --- success, reward, observation on constructed states ---------------------------------------


def test_peg_hangs_under_the_gripper(env):
    obs, _ = env.reset(seed=0)
    obs = _still(env)
    assert obs[9:12] - obs[0:3] == pytest.approx([0.0, 0.0, -0.08], abs=2e-3)
    assert obs[2] == pytest.approx(env.mocap_pos[2] - GRASP_OFFSET, abs=3e-3)
    assert obs[6:9] == pytest.approx(env.goal_pos) and obs[9:12] == pytest.approx(env.peg_pos)


@pytest.mark.parametrize(("dist", "success"), [(0.079, True), (0.081, False)])
def test_success_threshold_is_3d(env, dist, success):
    env.reset(seed=0)
    peg = _still(env)[9:12].astype(np.float64)
    direction = np.array([0.3, 0.4, -np.sqrt(1 - 0.25)])  # the peg inside the box, clear of its walls
    _put_goal_at(env, env.peg_pos + dist * direction)
    obs, reward, _, _, info = env.step(np.zeros(3, np.float32))
    assert info["distance"] == pytest.approx(dist, abs=5e-4) and obs[23] == pytest.approx(dist, abs=5e-4)
    assert info["success"] is success and not info["table_contact"]
    assert info["distance_xy"] == pytest.approx(0.5 * dist, abs=5e-4) and peg[2] > 0.6
    assert not info["success_05"] and info["success_15"]


def test_reward_formula_and_latch(env):
    env.reset(seed=0)
    _still(env)
    # bonus region: d_xy <= 0.05
    _put_goal_at(env, env.peg_pos + [0.02, -0.01, -0.06])
    a = np.array([0.0, 0.0, 0.0], np.float32)
    obs, reward, _, _, info = env.step(a)
    p, g = env.peg_pos, env.goal_pos
    dxy = float(np.hypot(*(np.round(p[:2], 4) - np.round(g[:2], 4))))
    dxyz = float(np.linalg.norm(np.round(p, 4) - np.round(g, 4)))
    assert info["distance_xy"] == pytest.approx(dxy, abs=1e-12) and info["distance"] == pytest.approx(dxyz, abs=1e-12)
    assert dxy <= 0.05 and reward == pytest.approx(-4 * dxy + 10 - 20 * dxyz, abs=1e-12)
    assert info["success"] and info["success_05"] is (dxyz < 0.05)
    # outside the bonus region, with an action penalty; success stays latched
    _put_goal_at(env, env.peg_pos + [0.15, 0.1, -0.06])
    a = np.array([0.5, -0.2, 0.1], np.float32)
    obs, reward, _, _, info = env.step(a)
    p, g = env.peg_pos, env.goal_pos
    dxy = float(np.hypot(*(np.round(p[:2], 4) - np.round(g[:2], 4))))
    assert dxy > 0.05 and reward == pytest.approx(-float(np.sum(a.astype(np.float64) ** 2)) - 4 * dxy, abs=1e-9)
    assert info["success"] and not info["success_15"]
    assert not env.reset(seed=1)[1]["success"]


def test_workspace_limits_in_z(env):
    env.reset(seed=0, options={"start_xyz": (1.3, 0.3, 0.6 + GRASP_OFFSET + 0.01)})
    z0 = env.mocap_pos[2]
    env.step(np.array([0.0, 0.0, -1.0]))  # from inside the z range: may go one step below
    assert env.mocap_pos[2] == pytest.approx(z0 - 0.05)
    env.step(np.array([0.0, 0.0, -1.0]))  # now below: blocked
    assert env.mocap_pos[2] == pytest.approx(z0 - 0.05)
    env.step(np.array([1.0, 0.0, 1.0]))
    assert env.mocap_pos[2] == pytest.approx(z0) and env.mocap_pos[0] == pytest.approx(1.35)


def test_box_range_keeps_the_goal_reachable():
    env = G.PegInBoxEnv()
    goals = np.array([env.reset(seed=s)[0][6:9] for s in range(60)])
    assert goals[:, 1].max() <= 0.3 + 0.1 + 0.075 + 1e-9 and goals[:, 1].min() >= 0.3 - 0.2 + 0.075 - 1e-9
    assert goals[:, 0].min() >= 1.505 - 1e-9 and goals[:, 0].max() <= 1.705 + 1e-9
    assert goals[:, 2] == pytest.approx(0.585)
    env.close()


# --- the appendix's Figure 8 failure: the peg driven into the table ---------------------------


def test_peg_driven_into_the_table_is_reachable_and_detected(task):
    env = task.make_env(task.resolve(SPEC)).unwrapped
    obs, info = env.reset(seed=0)
    assert not info["table_contact"] and not info["table_collision"]
    hits = []
    for _ in range(15):  # straight down, away from the box
        obs, reward, _, truncated, info = env.step(np.array([0.0, 0.0, -1.0], np.float32))
        hits.append(info["table_contact"])
        assert not info["unstable"] and np.all(np.isfinite(obs))
    assert any(hits) and hits[-1] and info["table_force"] > 0.5 and info["table_collision"]
    assert not info["success"]
    assert obs[2] < 0.6 and obs[11] < 0.64  # the gripper at its lowest, the peg pressed onto the table
    for _ in range(10):  # lifting off clears the contact, the episode flag stays
        obs, *_, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert not info["table_contact"] and info["table_force"] == 0.0 and info["table_collision"]
    # the expert never touches the table
    expert = task.expert(task.resolve(SPEC))
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        expert.reset(env)
        for _ in range(50):
            obs, *_, info = env.step(expert.act(obs))
        assert info["success"] and not info["table_collision"]
    env.close()


# --- boxes ------------------------------------------------------------------------------------


def test_boxes_match_the_hand_scene(env):
    env.reset(seed=2)
    _still(env, 3)
    boxes = env.boxes()
    scene = HandScene(build_scene_xml(SceneOptions(agent="hand", task="peg")))
    scene.set_body("box", env.data.mocap_pos[env._box])
    scene.set_body("peg", env.peg_pos, env.data.xquat[env._peg_body])
    scene.forward()
    np.testing.assert_allclose(scene.geom_box("peg_geom"), boxes[0], atol=1e-5)
    np.testing.assert_allclose(scene.geom_box(BOX_WALLS), boxes[1], atol=1e-5)
    assert boxes[1, 2] - boxes[1, 0] > boxes[0, 2] - boxes[0, 0]  # the box is wider than the peg
    scene.close()


# --- demonstrators ----------------------------------------------------------------------------


def _upright(quat: np.ndarray) -> bool:
    """Whether a (w, x, y, z) rotation keeps the body's axis vertical (up or down): |R[2, 2]| = 1."""
    _, x, y, _ = quat
    return abs(1.0 - 2.0 * (x * x + y * y)) > 0.999


def test_hand_demo_states_hold_the_object_in_the_peg_entries(env):
    # The hand holds its object beside the palm, the robot's peg hangs under the gripper: these entries are the held
    # object's, with the distances following them (the layout the env writes; see test_mujoco_tasks).
    for demo in recorded_demos(SPEC, "hand")[:10]:
        s = demo.states.astype(np.float64)
        assert s[0, 9:12] == pytest.approx(demo.meta["start_xyz"], abs=1e-4)  # where the object starts
        np.testing.assert_allclose(s[:, 23], [G.distance3(p, g) for p, g in zip(s[:, 9:12], s[:, 6:9])], atol=2e-4)
        np.testing.assert_allclose(s[:, 24], [G.distance3(e, p) for e, p in zip(s[:, 0:3], s[:, 9:12])], atol=2e-4)
        assert all(_upright(q) for q in s[:, 12:16])  # the object stands upright in the hand
    env.reset(seed=0)
    assert _upright(_still(env)[12:16].astype(np.float64))  # as the robot's peg hangs (its frame turned, z down)


@pytest.mark.parametrize("demonstrator", ["hand", "xarm"])
def test_demonstrator_lengths_and_rewards(demonstrator):
    trajs = recorded_demos(SPEC, demonstrator)
    seconds = np.array([len(t) for t in trajs]) * 0.02
    if demonstrator == "hand":  # appendix E.2: 1.73 / 4.74 / 11.7 s
        assert seconds.min() >= 1.73 - 0.02 and seconds.max() <= 11.7 and 3.5 < seconds.mean() < 6.0
        assert {t.meta["object"] for t in trajs} == {"cylinder", "block", "capsule", "egg"}
        assert len({t.meta["box_colour"] for t in trajs}) >= 4
    for t in trajs:
        d = t.states[1:, 23].astype(np.float64)
        goal, peg = t.states[1:, 6:9].astype(np.float64), t.states[1:, 9:12].astype(np.float64)
        dxy = np.hypot(*(np.round(peg[:, :2], 4) - np.round(goal[:, :2], 4)).T)
        a2 = np.sum(t.actions.astype(np.float64) ** 2, axis=1)
        expect = -a2 - 4 * dxy + np.where(dxy <= 0.05, 10 - 20 * d, 0.0)
        np.testing.assert_allclose(t.env_rewards, expect, atol=2e-3)
