"""The contract every MuJoCo task keeps (xArm Reach, Push, Peg in Box; the state Pusher), once per task:
gymnasium API, documented spaces, info, bad input, instability, determinism, expert, demos.

The tasks' facts are in ``mujoco_cases.CASES``; what is particular to a task is in its own test file.
"""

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

import irlbench.tasks
from irlbench.tasks import ShapeError, UnknownNameError, get_task
from tests.tasks.mujoco_cases import CASES, DEMO_CASES, Case, check_info, recorded_demos

each_task = pytest.mark.parametrize("case", CASES, ids=str)

# --- gymnasium API ----------------------------------------------------------------------------


@each_task
def test_check_env_and_render_mode(case: Case):
    irlbench.tasks.register_gym_envs()
    # Through gym.make, so the env has a spec and check_env can try each render mode.
    env = gym.make(case.gym_id, render_mode="rgb_array", image_size=32).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Box(-inf, inf) is the documented observation space (as gymnasium's own MuJoCo envs).
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is.*")
        check_env(env)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    env.close()


@each_task
def test_gym_registration_and_time_limit(case: Case):
    irlbench.tasks.register_gym_envs()
    task = get_task(case.spec)
    assert task.gym_id(task.resolve(case.spec)) == case.gym_id
    made = gym.make(case.gym_id)
    assert made.spec.max_episode_steps == case.episode_steps and isinstance(made.unwrapped, case.env_class)
    env = task.make_env(task.resolve(case.spec))
    assert isinstance(env, gym.wrappers.TimeLimit) and env._max_episode_steps == case.episode_steps
    assert isinstance(env.unwrapped, case.env_class) and task.episode_steps == case.episode_steps
    for e in (made, env):
        e.reset(seed=0)
        for t in range(1, case.episode_steps + 1):
            _, _, terminated, truncated, _ = e.step(np.zeros(case.action_dim, np.float32))
            assert not terminated and truncated == (t == case.episode_steps)
        e.close()


@each_task
def test_documented_spaces_match(case: Case):
    doc = case.env_class.__doc__
    n, m = case.action_dim, case.obs_dim
    assert f"``Box(-1, 1, ({n},), float32)``" in doc and f"``Box(-inf, inf, ({m},), float32)``" in doc
    env = case.env_class()
    assert env.action_space == gym.spaces.Box(-1, 1, (n,), np.float32)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (m,), np.float32)
    env.close()
    obs_section = doc.split("## Observation Space")[1].split("## Rewards")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", obs_section, flags=re.M)] == list(range(m))
    act_section = doc.split("## Action Space")[1].split("## Observation Space")[0]
    assert [int(r) for r in re.findall(r"^\s*\| (\d+) \|", act_section, flags=re.M)] == list(range(n))
    for section in (
        "Description",
        "Action Space",
        "Observation Space",
        "Rewards",
        "Success and Score",
        "Starting State",
        "Episode End",
        "Arguments",
        "Version History",
    ):
        assert f"## {section}" in doc


@each_task
def test_info_contract_every_step(case: Case):
    views = case.env_class.views
    env = case.env_class(frame_views=views, image_size=24)
    obs, info = env.reset(seed=3)
    check_info(case, info, (len(views), 24, 24, 3))
    rng = np.random.default_rng(0)
    for _ in range(8):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, case.action_dim).astype(np.float32))
        check_info(case, info, (len(views), 24, 24, 3))
        assert obs.dtype == np.float32 and obs.shape == (case.obs_dim,) and info["env_reward"] == reward
    env.close()
    plain = case.env_class()
    _, info = plain.reset(seed=3)
    check_info(case, info)
    check_info(case, plain.step(np.zeros(case.action_dim))[-1])
    plain.close()


# --- bad input --------------------------------------------------------------------------------


@each_task
def test_unknown_names_are_errors(case: Case):
    task = get_task(case.spec)
    with pytest.raises(UnknownNameError, match=f"unknown demonstrator of {case.spec} 'robot'"):
        task.record_demo(task.resolve(case.spec), "robot", 0)
    with pytest.raises(UnknownNameError, match="camera view"):
        task.make_env(task.resolve(case.spec), frame_views=("top",))


@each_task
def test_bad_reset_options_are_errors(case: Case):
    env = case.env_class()
    key = case.xy_option
    for bad in ((1.5, np.nan), (1.5, 0.3, 0.0), "far"):
        with pytest.raises(ValueError, match=f"{key} must be 2 finite numbers, got"):
            env.reset(seed=0, options={key: bad})
    _, info = env.reset(seed=0, options={key: None})  # None: drawn as without the option
    assert not info["unstable"]
    env.close()


@each_task
def test_action_validation(case: Case):
    n = case.action_dim
    env = case.env_class()
    env.reset(seed=0)
    for i in range(n):
        for bad in (np.nan, np.inf, -np.inf):
            with pytest.raises(ValueError, match="NaN or inf"):
                env.step(np.array([bad if k == i else 0.0 for k in range(n)]))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step([0.0] * (n - 1) + [-np.inf])  # a list, too
    for wrong in (n - 1, n + 1):
        with pytest.raises(ShapeError, match=rf"shape \({n},\).*got shape \({wrong},\)"):
            env.step(np.zeros(wrong))
    env.close()
    a, b = case.env_class(), case.env_class()
    for e in (a, b):
        e.reset(seed=5, options=case.clip_options)
    oa, ra, *_ = a.step(np.array([5.0, -30.0, 2.0][:n]))  # clipped to (1, -1, 1)
    ob, rb, *_ = b.step(np.array([1.0, -1.0, 1.0][:n]))
    np.testing.assert_array_equal(oa, ob)
    assert ra == rb and np.all(np.isfinite(oa))
    a.close()
    b.close()


@each_task
def test_unstable_simulation_ends_the_episode(case: Case):
    env = case.env_class()
    zero = np.zeros(case.action_dim, np.float32)
    env.reset(seed=0)
    last, *_ = env.step(zero)
    dof = env.model.jnt_dofadr[env.model.joint(case.blow_up_joint).id]
    env.data.qvel[dof] = 1e12  # an absurd velocity: MuJoCo flags it and resets its state
    obs, reward, terminated, truncated, info = env.step(zero)
    assert truncated and not terminated and info["unstable"] and "MuJoCo" in info["unstable_reason"]
    assert np.all(np.isfinite(obs)) and np.array_equal(obs, last) and np.isfinite(reward)
    assert info["env_reward"] == reward
    case.check_info(info)  # the task's own keys, as the last finite step left them
    with pytest.raises(RuntimeError, match="unstable.*call reset"):
        env.step(zero)
    if case.absurd_spin:
        env.reset(seed=0)
        offset, speed = case.absurd_spin
        env.data.qvel[dof + offset] = speed  # finite but absurd
        assert env.step(zero)[-1]["unstable"]
    obs, info = env.reset(seed=1)
    assert not info["unstable"] and not env.step(zero)[-1]["unstable"]
    env.close()


# --- determinism ------------------------------------------------------------------------------


@each_task
def test_seeded_rollouts_are_deterministic(case: Case):
    def rollout(seed: int) -> list:
        env = case.env_class()
        obs, info = env.reset(seed=seed)
        out = [obs, info["boxes"]]
        rng = np.random.default_rng(1)
        for _ in range(20):
            obs, r, *_rest, info = env.step(rng.uniform(-1, 1, case.action_dim))
            out += [obs, np.float64(r), info["boxes"]]
        env.close()
        return out

    for x, y in zip(rollout(7), rollout(7)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(rollout(8)[0], rollout(7)[0])


# --- expert and demonstrators -----------------------------------------------------------------


@each_task
def test_expert_success_rate(case: Case):
    task = get_task(case.spec)
    env = task.make_env(task.resolve(case.spec))
    expert = task.expert(task.resolve(case.spec))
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
    assert wins / 40 >= case.success_rate


@pytest.mark.parametrize(("case", "demonstrator"), DEMO_CASES)
def test_demos_keep_the_trajectory_contract(case: Case, demonstrator: str):
    task = get_task(case.spec)
    trajs = recorded_demos(case.spec, demonstrator)
    assert sum(t.success for t in trajs) / len(trajs) >= case.success_rate
    n_objects = len(case.env_class.objects)
    for t in trajs:
        T = len(t)
        assert t.frames.shape == (T, 0, 84, 84, 3) and t.boxes.shape == (T, n_objects, 4)
        assert t.states.shape == (T, case.obs_dim) and t.actions.shape == (T - 1, case.action_dim)
        assert t.env_rewards.shape == (T - 1,) and t.scores.shape == (T,)
        assert t.actions.dtype == np.float32 and np.all(np.abs(t.actions) <= 1)
        assert t.spec == str(task.resolve(case.spec)) and t.demonstrator == demonstrator
        assert np.all(np.diff(t.scores) >= 0) and t.scores[-1] == float(t.success)
        assert t.meta["duration_s"] == pytest.approx(T * case.dt) and t.meta["fps"] == round(1 / case.dt)
        json.dumps(t.meta)
        assert np.all(t.boxes[:, :, 2:] > t.boxes[:, :, :2])


@each_task
def test_hand_demo_states_are_the_env_observation(case: Case):
    """A hand demo's first state is the env's own observation with the effector, goal and objects where the demo's
    scene had them (all at rest): the hand demonstrator records the env's layout, entry by entry. The robot's
    demos record the env's observations themselves."""
    env = case.env_class()
    same = np.setdiff1d(np.arange(case.obs_dim), case.held_object_entries)
    for demo in recorded_demos(case.spec, "hand")[:10]:
        obs = case.hand_start_in_env(env, demo)
        assert obs.shape == demo.states[0].shape
        np.testing.assert_allclose(obs[same], demo.states[0, same], atol=1e-4)  # the meta rounds to 4 decimals
    env.close()


@pytest.mark.parametrize(("case", "demonstrator"), DEMO_CASES)
def test_demos_are_deterministic_with_frames(case: Case, demonstrator: str):
    task = get_task(case.spec)
    spec = task.resolve(case.spec)
    views = task.views
    a = task.record_demo(spec, demonstrator, 11, views=views, image_size=24)
    b = get_task(case.spec).record_demo(spec, demonstrator, 11, views=views, image_size=24)
    assert a.content_hash() == b.content_hash()
    assert a.frames.shape == (len(a), 2, 24, 24, 3) and a.frames.std() > 5
    assert not np.array_equal(a.frames[0], a.frames[-1])  # the effector moved
    c = task.record_demo(spec, demonstrator, 12, views=views, image_size=24)
    assert c.content_hash() != a.content_hash()
    plain = task.record_demo(spec, demonstrator, 11)
    np.testing.assert_array_equal(plain.boxes, a.boxes)
    np.testing.assert_array_equal(plain.states, a.states)


@pytest.mark.parametrize("spec", ["xarm/push", "mujoco/state-pusher"])
def test_a_hand_push_demo_ends_holding_behind_the_object_it_pushed(spec):
    """The hand's push demos end when the push is done: after the object's last move the hand holds still behind
    it for a few frames and does not draw back (a withdrawal made every learned reward's goal a hand far from the
    object, which the robot never does; ``tasks.DEMONSTRATOR_CODE`` 2)."""
    task = get_task(spec)
    tspec = task.resolve(spec)

    def centres(b):
        return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2], -1)

    for seed in range(6):
        demo = task.record_demo(tspec, "hand", seed)
        c = centres(demo.boxes)
        hand, obj = c[:, 0], c[:, 1]
        moved = np.flatnonzero(np.linalg.norm(np.diff(obj, axis=0), axis=1) > 1e-4)
        assert len(moved), f"seed {seed}: the object never moved"
        last = moved[-1] + 1  # the object's last new position
        assert len(demo) - last >= 3, f"seed {seed}: only {len(demo) - last} frames after the push"
        drift = np.linalg.norm(hand[last:] - hand[last], axis=1).max()
        assert drift < 2e-3, f"seed {seed}: the hand moves {drift:.3f} (image units) after the push"
        assert demo.success
