"""xArm Push: env contract, success and reward on constructed states, physics, bad input, expert and demonstrators."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import (also in conftest.py)

import json
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tasks
from tasks import ShapeError, UnknownNameError, get_task
from tasks.xarm import push as P
from tasks.xarm.camera import camera_matrix
from tasks.xarm.hand import HandScene
from tasks.xarm.scene import TABLE_TOP_Z

SPEC = "xarm/push"
INFO_KEYS = {"success", "is_success", "score", "env_reward", "distance", "success_05", "success_15", "unstable",
             "boxes"}


@pytest.fixture(scope="module")
def task() -> P.PushTask:
    return get_task(SPEC)


@pytest.fixture()
def env() -> P.PushEnv:
    e = P.PushEnv()
    yield e
    e.close()


def _check_info(info: dict, frames: tuple[int, ...] | None = None) -> None:
    assert INFO_KEYS | ({"frames"} if frames else set()) == set(info)
    assert type(info["success"]) is bool and info["is_success"] is info["success"]
    assert info["score"] == (1.0 if info["success"] else 0.0) and isinstance(info["score"], float)
    assert isinstance(info["env_reward"], float) and info["unstable"] is False
    assert info["success_05"] == (info["distance"] < 0.05) and info["success_15"] == (info["distance"] < 0.15)
    assert info["boxes"].dtype == np.float32 and info["boxes"].shape == (3, 4)
    assert np.all(info["boxes"][:, 2:] > info["boxes"][:, :2])
    if frames:
        assert info["frames"].dtype == np.uint8 and info["frames"].shape == frames


def _settle(env: P.PushEnv, seed: int = 0, **options) -> np.ndarray:
    obs, _ = env.reset(seed=seed, options=options or None)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2, np.float32))
    return obs


# --- gymnasium API ----------------------------------------------------------------------------


def test_check_env_and_render_mode():
    tasks.register_gym_envs()
    env = gym.make("irlbench/XArmPush-v0", render_mode="rgb_array", image_size=32).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is.*")
        check_env(env)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    env.close()


def test_gym_registration_and_time_limit(task):
    tasks.register_gym_envs()
    assert task.gym_id(task.resolve(SPEC)) == "irlbench/XArmPush-v0"
    made = gym.make("irlbench/XArmPush-v0")
    assert made.spec.max_episode_steps == 50 and isinstance(made.unwrapped, P.PushEnv)
    env = task.make_env(task.resolve(SPEC))
    assert isinstance(env, gym.wrappers.TimeLimit) and env._max_episode_steps == 50
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        assert not terminated and truncated == (t == 50)
    env.close()
    made.close()


def test_documented_spaces_match(env):
    doc = P.PushEnv.__doc__
    assert "``Box(-1, 1, (2,), float32)``" in doc and "``Box(-inf, inf, (20,), float32)``" in doc
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (20,), np.float32)
    obs_section = doc.split("## Observation Space")[1].split("## Rewards")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", obs_section, flags=re.M)] == list(range(20))
    act_section = doc.split("## Action Space")[1].split("## Observation Space")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", act_section, flags=re.M)] == [0, 1]
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Success and Score",
                    "Starting State", "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc


def test_task_attributes(task):
    assert task.name == "xarm/push" and task.embodiments == ("xarm",) and task.variants == ("standard",)
    assert task.demonstrators == ("hand", "xarm") and task.views == ("third_person", "first_person")
    assert task.objects == ("effector", "object", "goal") and task.full_demo_count == 198
    assert task.episode_steps == 50
    with pytest.raises(UnknownNameError, match="unknown demonstrator of xarm/push 'robot'"):
        task.record_demo(task.resolve(SPEC), "robot", 0)


def test_info_contract_every_step():
    env = P.PushEnv(frame_views=("third_person", "first_person"), image_size=24)
    obs, info = env.reset(seed=3)
    _check_info(info, (2, 24, 24, 3))
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        _check_info(info, (2, 24, 24, 3))
        assert obs.dtype == np.float32 and obs.shape == (20,) and info["env_reward"] == reward
    env.close()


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
        s = P.START_CENTRE + rng.uniform(P.START_LOW, P.START_HIGH)
        o = P.OBJECT_CENTRE + rng.uniform(P.OBJECT_LOW, P.OBJECT_HIGH)
        g = P.GOAL_CENTRE + rng.uniform(-P.GOAL_RANGE, P.GOAL_RANGE)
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


# --- bad input --------------------------------------------------------------------------------


def test_action_validation(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step([0.0, -np.inf])
    with pytest.raises(ShapeError, match=r"shape \(2,\).*got shape \(3,\)"):
        env.step(np.zeros(3))
    a, b = P.PushEnv(), P.PushEnv()
    for e in (a, b):
        e.reset(seed=5, options={"start_xy": (1.45, 0.3), "object_xy": (1.6, 0.2)})
    oa, ra, *_ = a.step(np.array([5.0, -30.0]))  # clipped to (1, -1)
    ob, rb, *_ = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(oa, ob)
    assert ra == rb and np.all(np.isfinite(oa))


def test_unstable_simulation_ends_the_episode(env):
    env.reset(seed=0)
    last, *_ = env.step(np.zeros(2, np.float32))
    env.data.qvel[env._obj_dadr] = 1e12  # an absurd velocity: MuJoCo flags it and resets its state
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert truncated and not terminated and info["unstable"] and "MuJoCo" in info["unstable_reason"]
    assert np.all(np.isfinite(obs)) and np.array_equal(obs, last) and np.isfinite(reward)
    with pytest.raises(RuntimeError, match="unstable.*call reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    env.data.qvel[env._obj_dadr + 3] = 5000.0  # finite but absurd spin
    info = env.step(np.zeros(2, np.float32))[-1]
    assert info["unstable"]
    obs, info = env.reset(seed=1)
    assert not info["unstable"] and not env.step(np.zeros(2, np.float32))[-1]["unstable"]


def test_seeded_rollouts_are_deterministic():
    def rollout(seed: int) -> list:
        env = P.PushEnv()
        obs, info = env.reset(seed=seed)
        out = [obs, info["boxes"]]
        rng = np.random.default_rng(1)
        for _ in range(12):
            obs, r, *_rest, info = env.step(rng.uniform(-1, 1, 2))
            out += [obs, np.float64(r), info["boxes"]]
        env.close()
        return out

    for x, y in zip(rollout(7), rollout(7)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(rollout(8)[0], rollout(7)[0])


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
    scene = HandScene(task="push")
    scene.set_body("goal", env.goal_pos)
    scene.set_body("object", env.object_pos, env.data.xquat[env._obj_body])
    scene.set_body("hand", env.effector_pos, forward=True)
    np.testing.assert_allclose(scene.geom_box("object_geom"), boxes[1], atol=1e-5)
    np.testing.assert_allclose(scene.geom_box("goal_marker", min_z=TABLE_TOP_Z), boxes[2], atol=1e-5)
    np.testing.assert_allclose(scene.effector_box(), boxes[0], atol=1e-5)
    frames = env.render_views(("third_person", "first_person"), 48)
    assert frames.shape == (2, 48, 48, 3) and all(f.std() > 5 for f in frames)
    scene.close()


# --- expert and demonstrators -----------------------------------------------------------------


def test_expert_success_rate(task):
    env = task.make_env(task.resolve(SPEC))
    expert = task.expert(task.resolve(SPEC))
    wins = 0
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        expert.reset(env)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            done = terminated or truncated
        wins += info["success"]
    env.close()
    assert wins / 40 >= 0.9


@pytest.mark.parametrize("demonstrator", ["hand", "xarm"])
def test_demonstrator_success_and_lengths(task, demonstrator):
    spec = task.resolve(SPEC)
    n = 40 if demonstrator == "hand" else 20
    trajs = [task.record_demo(spec, demonstrator, seed) for seed in range(n)]
    assert sum(t.success for t in trajs) / n >= 0.9
    lengths = np.array([len(t) for t in trajs]) * 0.04
    if demonstrator == "hand":
        assert lengths.min() >= 1.76 - 1e-9 and lengths.max() <= 9.23 + 1e-9 and 3.0 < lengths.mean() < 6.0
    for t in trajs:
        T = len(t)
        assert t.frames.shape == (T, 0, 84, 84, 3) and t.boxes.shape == (T, 3, 4) and t.states.shape == (T, 20)
        assert t.actions.shape == (T - 1, 2) and np.all(np.abs(t.actions) <= 1) and t.scores.shape == (T,)
        assert t.spec == "xarm/push:xarm:standard" and t.demonstrator == demonstrator
        assert np.all(np.diff(t.scores) >= 0) and t.scores[-1] == float(t.success)
        assert t.meta["duration_s"] == pytest.approx(T * 0.04)
        json.dumps(t.meta)
        d, a = t.states[1:, 17].astype(np.float64), t.actions.astype(np.float64)
        np.testing.assert_allclose(t.env_rewards, np.round(-3 * d - 0.5 * np.sum(a**2, axis=1), 4), atol=2e-4)
        assert np.all(t.boxes[:, :, 2:] > t.boxes[:, :, :2])
    if demonstrator == "hand":
        assert len({t.meta["goal_marker"] for t in trajs}) >= 10 and len({t.meta["object_colour"] for t in trajs}) >= 4
        assert len({t.meta["push_edge"] for t in trajs}) >= 2
        moved = [np.linalg.norm(t.states[-1, 6:8] - t.states[0, 6:8]) for t in trajs]
        assert min(moved) > 0.01  # every demo pushes the cube


@pytest.mark.parametrize("demonstrator", ["hand", "xarm"])
def test_demos_are_deterministic_with_frames(task, demonstrator):
    spec = task.resolve(SPEC)
    views = ("third_person", "first_person")
    a = task.record_demo(spec, demonstrator, 11, views=views, image_size=24)
    b = get_task(SPEC).record_demo(spec, demonstrator, 11, views=views, image_size=24)
    assert a.content_hash() == b.content_hash()
    assert a.frames.shape == (len(a), 2, 24, 24, 3) and a.frames.std() > 5
    assert task.record_demo(spec, demonstrator, 12).content_hash() != a.content_hash()
    plain = task.record_demo(spec, demonstrator, 11)
    np.testing.assert_array_equal(plain.boxes, a.boxes)
    np.testing.assert_array_equal(plain.states, a.states)
