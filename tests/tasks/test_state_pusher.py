"""State Pusher: env contract, RLV's success indicator on constructed states, the goal-conditioned observation,
bad input, expert and demonstrators."""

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
from tasks import ShapeError, get_task
from tasks.pusher import state_pusher as S
from tasks.xarm.hand import HandScene

SPEC = "mujoco/state-pusher"
INFO_KEYS = {"success", "is_success", "score", "env_reward", "indicator", "distance", "distance_l2", "success_05",
             "success_15", "unstable", "boxes"}


@pytest.fixture(scope="module")
def task() -> S.StatePusherTask:
    return get_task(SPEC)


@pytest.fixture()
def env() -> S.StatePusherEnv:
    e = S.StatePusherEnv()
    yield e
    e.close()


def _check_info(info: dict, frames: tuple[int, ...] | None = None) -> None:
    assert INFO_KEYS | ({"frames"} if frames else set()) == set(info)
    assert type(info["success"]) is bool and info["is_success"] is info["success"]
    assert info["score"] == (1.0 if info["success"] else 0.0) and info["unstable"] is False
    assert info["env_reward"] in (0.0, 1.0) and info["indicator"] == (info["distance"] < 0.03)
    assert info["boxes"].dtype == np.float32 and info["boxes"].shape == (3, 4)
    assert np.all(info["boxes"][:, 2:] > info["boxes"][:, :2])
    if frames:
        assert info["frames"].dtype == np.uint8 and info["frames"].shape == frames


ZERO = np.zeros(2, np.float32)


# --- gymnasium API ----------------------------------------------------------------------------


def test_check_env_and_render_mode():
    tasks.register_gym_envs()
    env = gym.make("irlbench/StatePusher-v0", render_mode="rgb_array", image_size=32).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is.*")
        check_env(env)
    env.reset(seed=0)
    assert env.render().shape == (32, 32, 3)
    env.close()


def test_gym_registration_and_time_limit(task):
    tasks.register_gym_envs()
    assert task.gym_id(task.resolve(SPEC)) == "irlbench/StatePusher-v0"
    made = gym.make("irlbench/StatePusher-v0")
    assert made.spec.max_episode_steps == 100 and isinstance(made.unwrapped, S.StatePusherEnv)
    env = task.make_env(task.resolve(SPEC))
    assert isinstance(env, gym.wrappers.TimeLimit) and env._max_episode_steps == 100
    env.reset(seed=0)
    for t in range(1, 101):
        _, _, terminated, truncated, _ = env.step(ZERO)
        assert not terminated and truncated == (t == 100)
    env.close()
    made.close()


def test_documented_spaces_and_choices(env):
    doc = S.StatePusherEnv.__doc__
    assert "``Box(-1, 1, (2,), float32)``" in doc and "``Box(-inf, inf, (7,), float32)``" in doc
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
    obs_section = doc.split("## Observation Space")[1].split("## Rewards")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", obs_section, flags=re.M)] == list(range(7))
    act_section = doc.split("## Action Space")[1].split("## Observation Space")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", act_section, flags=re.M)] == [0, 1]
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Success and Score",
                    "Starting State", "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc
    flat = " ".join(doc.split())
    # the open choices are named next to the values the env uses
    for phrase in ("Our choices", "U(-0.15, 0.15)", "U(0.70, 0.85)", "(0, 0.4)", "0.02 m of target motion",
                   "0.004 s", "success latched", "L1 norm", "100-step horizon"):
        assert phrase in flat, phrase
    assert (S.GOAL_LOW.tolist(), S.GOAL_HIGH.tolist()) == ([-0.15, 0.70], [0.15, 0.85])
    assert S.ACTION_SCALE == 0.02 and S.TIMESTEP == 0.004 and S.N_SUBSTEPS == 5 and S.HAND_START.tolist() == [0, 0.4]


def test_task_attributes(task):
    assert task.name == "mujoco/state-pusher" and task.embodiments == ("effector",)
    assert task.demonstrators == ("hand", "effector") and task.views == ("third_person", "top_down")
    assert task.objects == ("effector", "puck", "goal") and task.episode_steps == 100


def test_info_contract_every_step():
    env = S.StatePusherEnv(frame_views=("third_person", "top_down"), image_size=24)
    obs, info = env.reset(seed=3)
    _check_info(info, (2, 24, 24, 3))
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        _check_info(info, (2, 24, 24, 3))
        assert obs.dtype == np.float32 and obs.shape == (7,) and info["env_reward"] == reward
    env.close()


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


# --- bad input --------------------------------------------------------------------------------


def test_action_validation(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.inf, 0.0]))
    with pytest.raises(ShapeError, match=r"shape \(2,\).*got shape \(1,\)"):
        env.step(np.zeros(1))
    a, b = S.StatePusherEnv(), S.StatePusherEnv()
    a.reset(seed=5)
    b.reset(seed=5)
    oa, ra, *_ = a.step(np.array([7.0, -2.0]))
    ob, rb, *_ = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(oa, ob)
    assert ra == rb and np.all(np.isfinite(oa))


def test_unstable_simulation_ends_the_episode(env):
    env.reset(seed=0)
    last, *_ = env.step(ZERO)
    puck = env.model.jnt_dofadr[env.model.joint("puck_joint").id]
    env.data.qvel[puck] = 1e12
    obs, reward, terminated, truncated, info = env.step(ZERO)
    assert truncated and not terminated and info["unstable"] and info["unstable_reason"]
    assert np.array_equal(obs, last) and reward in (0.0, 1.0)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(ZERO)
    env.reset(seed=0)
    env.data.qvel[puck + 5] = 3000.0  # finite but absurd spin
    assert env.step(ZERO)[-1]["unstable"]
    assert not env.reset(seed=0)[1]["unstable"]


def test_seeded_rollouts_are_deterministic():
    def rollout(seed: int) -> list:
        env = S.StatePusherEnv()
        obs, info = env.reset(seed=seed)
        out = [obs, info["boxes"]]
        rng = np.random.default_rng(1)
        for _ in range(20):
            obs, r, *_rest, info = env.step(rng.uniform(-1, 1, 2))
            out += [obs, np.float64(r), info["boxes"]]
        env.close()
        return out

    for x, y in zip(rollout(7), rollout(7)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(rollout(8)[0], rollout(7)[0])


def test_boxes_and_views(env):
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.array([0.3, 1.0], np.float32))
    boxes = env.boxes()
    scene = HandScene(task="pusher", xml=S.build_pusher_xml(agent="hand"))
    scene.set_body("puck", env.puck_pos, env.data.xquat[env._puck_body])
    scene.set_body("goal", env.goal_pos, forward=True)
    np.testing.assert_allclose(scene.geom_box("puck_geom"), boxes[1], atol=1e-5)
    np.testing.assert_allclose(scene.geom_box("goal_marker", min_z=0.0), boxes[2], atol=1e-5)
    scene.close()
    frames = env.render_views(("third_person", "top_down"), 48)
    assert frames.shape == (2, 48, 48, 3) and all(f.std() > 5 for f in frames)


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


@pytest.mark.parametrize("demonstrator", ["hand", "effector"])
def test_demonstrator_success_and_lengths(task, demonstrator):
    spec = task.resolve(SPEC)
    n = 40 if demonstrator == "hand" else 20
    trajs = [task.record_demo(spec, demonstrator, seed) for seed in range(n)]
    assert sum(t.success for t in trajs) / n >= 0.9
    if demonstrator == "hand":
        seconds = np.array([len(t) for t in trajs]) * S.CONTROL_DT
        assert seconds.min() >= 1.5 - 1e-9 and seconds.max() <= 6.0 + 1e-9 and 2.0 < seconds.mean() < 4.0
        assert len({t.meta["goal_marker"] for t in trajs}) >= 8 and len({t.meta["object_colour"] for t in trajs}) >= 4
    for t in trajs:
        T = len(t)
        assert t.boxes.shape == (T, 3, 4) and t.states.shape == (T, 7) and t.actions.shape == (T - 1, 2)
        assert np.all(np.abs(t.actions) <= 1) and np.all(np.diff(t.scores) >= 0) and t.scores[-1] == float(t.success)
        assert t.spec == "mujoco/state-pusher:effector:standard" and t.demonstrator == demonstrator
        json.dumps(t.meta)
        d = np.abs(t.states[1:, 3:5] - t.states[1:, 5:7]).sum(axis=1)
        np.testing.assert_array_equal(t.env_rewards, (d < 0.03).astype(np.float32))
        assert np.all(t.states[:, 2] == pytest.approx(0.05, abs=1e-3))


@pytest.mark.parametrize("demonstrator", ["hand", "effector"])
def test_demos_are_deterministic_with_frames(task, demonstrator):
    spec = task.resolve(SPEC)
    views = ("third_person", "top_down")
    a = task.record_demo(spec, demonstrator, 11, views=views, image_size=24)
    b = get_task(SPEC).record_demo(spec, demonstrator, 11, views=views, image_size=24)
    assert a.content_hash() == b.content_hash()
    assert a.frames.shape == (len(a), 2, 24, 24, 3) and a.frames.std() > 5
    assert task.record_demo(spec, demonstrator, 12).content_hash() != a.content_hash()
    np.testing.assert_array_equal(task.record_demo(spec, demonstrator, 11).boxes, a.boxes)
