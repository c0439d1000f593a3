"""xArm Push: success and reward on constructed states, start states, physics, boxes, demo lengths and rewards
(the contract all MuJoCo tasks keep is in test_mujoco_tasks.py)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import (also in conftest.py)

import numpy as np
import pytest

from irlbench.tasks.mujoco.camera import camera_matrix
from irlbench.tasks.mujoco.hand import HandScene
from irlbench.tasks.xarm import push as P
from irlbench.tasks.xarm.arm import EFFECTOR_BOX_HALF, GOAL_CENTRE, GOAL_RANGE, START_CENTRE, START_HIGH, START_LOW
from irlbench.tasks.xarm.scene import TABLE_TOP_Z, SceneOptions, build_scene_xml
from tests.tasks.mujoco_cases import env_fixture, recorded_demos, task_fixture

SPEC = "xarm/push"
task = task_fixture(SPEC)
env = env_fixture(P.PushEnv)


def _settle(env: P.PushEnv, seed: int = 0, **options) -> np.ndarray:
    obs, _ = env.reset(seed=seed, options=options or None)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2, np.float32))
    return obs


# --- task attributes --------------------------------------------------------------------------


def test_task_attributes(task):
    assert task.name == "xarm/push" and task.embodiments == ("xarm",) and task.variants == ("standard",)
    assert task.demonstrators == ("hand", "xarm") and task.views == ("third_person", "first_person")
    assert task.objects == ("effector", "object", "goal") and task.full_demo_count == 198
    assert task.episode_steps == 50


# --- success, reward, observation on constructed states ---------------------------------------


@pytest.mark.parametrize(("offset", "success"), [(0.099, True), (0.101, False)])
def test_success_threshold(env, offset, success):
    _settle(env, start_xy=(1.25, 0.3), object_xy=(1.45, 0.3), goal_xy=(1.7, 0.45))
    cube = env.object_pos[:2]
    env.set_goal(cube + offset * np.array([0.6, 0.8]))
    obs, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["distance"] == pytest.approx(offset, abs=3e-4) and obs[17] == pytest.approx(offset, abs=3e-4)
    assert info["success"] is success and info["score"] == float(success)
    assert not info["success_05"] and info["success_15"]


def test_success_latches_and_logged_thresholds_do_not(env):
    _settle(env, start_xy=(1.25, 0.3), object_xy=(1.45, 0.3), goal_xy=(1.7, 0.45))
    cube = env.object_pos[:2]
    env.set_goal(cube + [0.04, 0.0])
    info = env.step(np.zeros(2, np.float32))[-1]
    assert info["success"] and info["success_05"] and info["success_15"]
    env.set_goal(cube + [0.12, 0.12])  # far again: success stays, the 5 / 15 cm flags are this step's
    info = env.step(np.zeros(2, np.float32))[-1]
    assert info["success"] and info["is_success"] and not info["success_05"] and not info["success_15"]
    assert not env.reset(seed=1, options={"object_xy": (1.45, 0.3), "goal_xy": (1.7, 0.45)})[1]["success"]


def test_reward_formula_and_observation(env):
    env.reset(seed=0, options={"start_xy": (1.25, 0.25), "object_xy": (1.40, 0.30), "goal_xy": (1.62, 0.40)})
    a = np.array([0.6, -0.8], np.float32)
    obs, reward, _, _, info = env.step(a)
    g, o, e = env.goal_pos[:2], env.object_pos[:2], env.effector_pos[:2]
    d = float(np.linalg.norm(np.round(o, 4) - np.round(g, 4)))
    assert info["distance"] == pytest.approx(d, abs=1e-12) and obs[17] == pytest.approx(d, abs=1e-6)
    assert reward == round(-3 * d - 0.5 * float(np.sum(a.astype(np.float64) ** 2)), 4)
    assert obs[0:2] == pytest.approx(e, abs=1e-6) and obs[4:6] == pytest.approx(g) and obs[6:8] == pytest.approx(o)
    assert obs[16] == pytest.approx(np.linalg.norm(np.round(e, 4) - np.round(g, 4)), abs=1e-6)
    assert obs[18] == pytest.approx(np.linalg.norm(np.round(e, 4) - np.round(o, 4)), abs=1e-6)
    assert np.linalg.norm(obs[8:12]) == pytest.approx(1.0, abs=1e-5) and obs[19] == 0.0
    # a cube set at rest on the table reads back as placed
    env.set_object((1.5, 0.35), yaw=0.3)
    obs = env.step(np.zeros(2, np.float32))[0]
    assert obs[6:8] == pytest.approx([1.5, 0.35], abs=1e-3) and obs[11] == pytest.approx(np.sin(0.15), abs=2e-3)


def test_start_states_are_pushable():
    env = P.PushEnv()
    rejected = 0
    rng = np.random.default_rng(0)
    for _ in range(2000):  # the reference's ranges, before the redraw
        s = START_CENTRE + rng.uniform(START_LOW, START_HIGH)
        o = P.OBJECT_CENTRE + rng.uniform(P.OBJECT_LOW, P.OBJECT_HIGH)
        g = GOAL_CENTRE + rng.uniform(-GOAL_RANGE, GOAL_RANGE)
        rejected += not P.push_start_ok(s, o, g)
    assert 0.2 < rejected / 2000 < 0.6
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        assert P.push_start_ok(obs[0:2], obs[6:8], obs[4:6])
        assert obs[6] - obs[0] >= P.OBJECT_AHEAD - 0.005 or np.hypot(*(obs[6:8] - obs[4:6])) < 0.1
    env.close()


def test_workspace_limits_and_pusher_follows_the_target(env):
    env.reset(seed=0, options={"start_xy": (1.30, 0.30), "object_xy": (1.6, 0.2), "goal_xy": (1.6, 0.3)})
    x0 = env.mocap_pos
    env.step(np.array([-1.0, 0.0]))  # below x_min: -x is blocked
    assert env.mocap_pos == pytest.approx(x0)
    env.step(np.array([1.0, 0.5]))
    assert env.mocap_pos[:2] == pytest.approx(x0[:2] + [0.05, 0.025])
    pusher = env.data.mocap_pos[env._proxy]
    assert pusher == pytest.approx(env.mocap_pos - [0, 0, 0.172])
    assert np.linalg.norm(env.effector_pos - pusher) < 0.01  # the drawn fingers are where the pusher is


def test_cube_stays_upright_under_the_expert(task):
    env = P.PushEnv()
    expert = task.expert(task.resolve(SPEC))
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        expert.reset(env)
        for _ in range(50):
            obs, *_ = env.step(expert.act(obs))
            w, x, y, z = obs[8:12]
            tilt = np.degrees(2 * np.arcsin(min(1.0, float(np.hypot(x, y)))))
            assert tilt < 15, (seed, tilt)
            assert abs(env.object_pos[2] - (TABLE_TOP_Z + 0.035)) < 0.01
    env.close()


# --- boxes ------------------------------------------------------------------------------------


def test_boxes_follow_the_objects_and_match_the_hand_scene(env):
    env.reset(seed=2)
    for _ in range(4):
        env.step(np.array([1.0, 0.2]))
    boxes = env.boxes()
    P3 = camera_matrix(env.model, env.data, "third_person")
    for k, point in ((0, env.effector_pos), (1, env.object_pos)):
        h = P3 @ np.append(point, 1.0)
        assert (boxes[k, :2] + boxes[k, 2:]) / 2 == pytest.approx(h[:2] / h[2], abs=4e-3)
    scene = HandScene(build_scene_xml(SceneOptions(agent="hand", task="push")))
    scene.set_body("goal", env.goal_pos)
    scene.set_body("object", env.object_pos, env.data.xquat[env._obj_body])
    scene.set_body("hand", env.effector_pos)
    scene.forward()
    np.testing.assert_allclose(scene.geom_box("object_geom"), boxes[1], atol=1e-5)
    np.testing.assert_allclose(scene.geom_box("goal_marker", min_z=TABLE_TOP_Z), boxes[2], atol=1e-5)
    np.testing.assert_allclose(scene.effector_box(EFFECTOR_BOX_HALF), boxes[0], atol=1e-5)
    frames = env.render_views(("third_person", "first_person"), 48)
    assert frames.shape == (2, 48, 48, 3) and all(f.std() > 5 for f in frames)
    scene.close()


# --- demonstrators ----------------------------------------------------------------------------


@pytest.mark.parametrize("demonstrator", ["hand", "xarm"])
def test_demonstrator_lengths_and_rewards(demonstrator):
    trajs = recorded_demos(SPEC, demonstrator)
    lengths = np.array([len(t) for t in trajs]) * 0.04
    if demonstrator == "hand":
        assert lengths.min() >= 1.76 - 1e-9 and lengths.max() <= 9.23 + 1e-9 and 3.0 < lengths.mean() < 6.0
    for t in trajs:
        d, a = t.states[1:, 17].astype(np.float64), t.actions.astype(np.float64)
        np.testing.assert_allclose(t.env_rewards, np.round(-3 * d - 0.5 * np.sum(a**2, axis=1), 4), atol=2e-4)
    if demonstrator == "hand":
        assert len({t.meta["goal_marker"] for t in trajs}) >= 10 and len({t.meta["object_colour"] for t in trajs}) >= 4
        assert len({t.meta["push_edge"] for t in trajs}) >= 2
        moved = [np.linalg.norm(t.states[-1, 6:8] - t.states[0, 6:8]) for t in trajs]
        assert min(moved) > 0.01  # every demo pushes the cube
