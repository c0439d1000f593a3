"""X-MAGICAL SweepToTop on pymunk 7: env contract, state, reward, determinism, bad input, experts, demos."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import irlbench.tasks
from irlbench.tasks.base import TaskSpec
from irlbench.tasks.errors import ConfigError, ShapeError, UnknownNameError
from irlbench.tasks.xmagical import entities as E
from irlbench.tasks.xmagical.sweep_to_top import InvalidActionError, SweepToTopEnv, SweepToTopTask, gym_id

EMBS = ("gripper", "shortstick", "mediumstick", "longstick")
VARS = ("standard", "diverse")
IDS = [gym_id(e, v) for e in EMBS for v in VARS]
ROW = [(-0.8, 0.2, 0.0), (0.16, 0.2, 0.0), (0.64, 0.2, 0.0)]


@pytest.fixture(scope="module", autouse=True)
def _registered():
    irlbench.tasks.register_gym_envs()


def test_import_tasks_does_not_load_pymunk():
    code = "import sys, irlbench.tasks; irlbench.tasks.get_task; print('pymunk' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


@pytest.mark.parametrize("env_id", IDS)
def test_env_checker_and_registration(env_id):
    env = gym.make(env_id)
    emb = E.EMBODIMENTS[env.unwrapped.embodiment]
    assert env.spec.max_episode_steps == emb.horizon == (50 if emb.name == "longstick" else 100)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()
    pixels = gym.make(env_id, render_mode="rgb_array", frame_views=("allocentric",), image_size=32)
    check_env(pixels.unwrapped)
    _, info = pixels.reset(seed=0)
    assert info["frames"].shape == (1, 32, 32, 3)


@pytest.mark.parametrize("emb", EMBS)
@pytest.mark.parametrize("var", VARS)
def test_spaces_match_docstring(emb, var):
    env = SweepToTopEnv(emb, var)
    doc = SweepToTopEnv.__doc__
    expected = (17 if emb == "gripper" else 16) + (1 if var == "diverse" else 0)
    assert env.observation_space.shape == (expected,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (3 if emb == "gripper" else 2,)
    assert "S = 16 for sticks and 17 for the gripper" in doc and "``Box(-1, 1, (A,), float32)``" in doc
    # the observation table lists every index of the standard state in order
    section = doc.split("## Observation Space")[1].split("## Rewards")[0]
    listed = []
    for cell in re.findall(r"^\s*\| (\d+(?:-\d+)?) \|", section, flags=re.M):
        lo, _, hi = cell.partition("-")
        listed += list(range(int(lo), int(hi or lo) + 1))
    assert listed == list(range(17))
    assert len(env.state_names) == expected
    per_block = SweepToTopEnv(emb, var, size_state="per_block")
    assert per_block.observation_space.shape == (expected + (2 if var == "diverse" else 0),)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)


def test_state_layout_by_hand():
    env = SweepToTopEnv("gripper")
    obs, _ = env.reset(seed=0, options={"debris_poses": ROW, "robot_pose": (0.3, -0.2, 0.7)})
    rx, ry, a = 0.3, -0.2, 0.7
    want = [rx, ry, -0.8, 0.2, 0.16, 0.2, 0.64, 0.2, math.cos(a), math.sin(a)]
    want += [math.hypot(rx - x, ry - y) / (2 * math.sqrt(2)) for x, y, _ in ROW]
    want += [abs(1 - y) / (2 * math.sqrt(2)) for _, y, _ in ROW]
    want += [1.0]  # fingers open
    np.testing.assert_allclose(obs, np.array(want, np.float32), atol=1e-6)
    stick = SweepToTopEnv("longstick")
    obs, _ = stick.reset(seed=0, options={"debris_poses": ROW})
    assert obs.shape == (16,) and obs[8] == 1.0 and obs[9] == 0.0


def test_standard_reset_distribution():
    env = SweepToTopEnv("shortstick")
    ys, slots = [], []
    for seed in range(60):
        obs, _ = env.reset(seed=seed)
        assert tuple(obs[:2]) == pytest.approx((0.0, -0.6))
        xs, y = obs[2:8:2], obs[3:8:2]
        assert len(set(np.round(xs, 3))) == 3
        assert all(np.isclose(x, E.SLOTS_X, atol=1e-6).any() for x in xs)
        assert np.ptp(y) == 0 and -0.1 <= y[0] <= 0.5
        ys.append(y[0])
        slots += [round(float(x), 2) for x in xs]
        assert env.layout.shapes == ["square"] * 3 and env.layout.colors == ["red"] * 3
    assert 0.1 < np.mean(ys) < 0.3 and len(set(slots)) == 4


def test_diverse_randomises_appearance():
    env = SweepToTopEnv("mediumstick", "diverse")
    seen = {"shapes": set(), "colors": set()}
    sizes = []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        seen["shapes"].update(env.layout.shapes)
        seen["colors"].update(env.layout.colors)
        sizes += env.layout.sizes
        assert obs[-1] == pytest.approx(np.mean(env.layout.sizes))
    assert seen["shapes"] == set(E.SHAPES) and seen["colors"] == set(E.COLORS)
    assert 0.75 <= min(sizes) and max(sizes) <= 1.25


@pytest.mark.parametrize("y, n_in", [(0.95, 1), (0.76, 0), (0.7, 0)])
def test_score_counts_blocks_fully_inside(y, n_in):
    """A block whose box straddles the goal line (y = 0.76: half inside) scores 0."""
    env = SweepToTopEnv("longstick")
    poses = [(-0.8, y, 0.0), (0.16, 0.0, 0.0), (0.64, 0.0, 0.0)]
    _, info = env.reset(seed=0, options={"debris_poses": poses})
    assert info["score"] == pytest.approx(n_in / 3) and info["env_reward"] == pytest.approx(n_in / 3)
    assert info["success"] is False and info["is_success"] is False


def test_success_and_dense_reward():
    env = SweepToTopEnv("gripper", dense_reward=True)
    poses = [(-0.8, 0.95, 0.0), (0.16, 0.95, 0.0), (0.64, 0.95, 0.0)]
    _, info = env.reset(seed=0, options={"debris_poses": poses})
    assert info["success"] and info["score"] == 1.0 and info["env_reward"] == 0.0
    _, info = env.reset(seed=0, options={"debris_poses": [(-0.8, 0.95, 0.0), (0.16, 0.5, 0.0), (0.64, 0.0, 0.0)]})
    assert info["env_reward"] == pytest.approx(-(0.5 + 1.0) / 3)
    assert info["score"] == pytest.approx(1 / 3)


def test_boxes_are_normalised_image_boxes():
    env = SweepToTopEnv("shortstick", render_mode="rgb_array", image_size=96)
    _, info = env.reset(seed=0, options={"debris_poses": ROW})
    boxes = info["boxes"]
    assert boxes.shape == (4, 4) and boxes.dtype == np.float32
    assert (boxes >= 0).all() and (boxes <= 1).all() and (boxes[:, 2] > boxes[:, 0]).all()
    assert (boxes[:, 3] > boxes[:, 1]).all()
    frame = env.render()
    for box, color in zip(boxes[1:], [E.DEBRIS_COLORS["red"][0]] * 3):
        x1, y1, x2, y2 = (box * 96).astype(int)
        patch = frame[y1 + 2:y2 - 1, x1 + 2:x2 - 1].reshape(-1, 3)
        assert (patch == color).all(1).mean() > 0.8  # the box frames the drawn block
    agent = boxes[0]
    assert agent[0] < 0.5 < agent[2]  # robot at x = 0
    assert agent[1] > 0.5  # below the image centre (y from the top)


def test_seeded_determinism_with_frames():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (30, 3)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = SweepToTopEnv("gripper", "diverse", frame_views=("allocentric",), image_size=48)
        obs, info = env.reset(seed=11)
        out = [obs]
        for a in actions:
            obs, r, *_, info = env.step(a)
            out += [obs, info["boxes"], info["frames"], np.float32(r)]
        runs.append(out)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    # a reset with the same seed does not depend on the episode before
    env = SweepToTopEnv("gripper", "diverse")
    env.reset(seed=5)
    for a in actions:
        env.step(a)
    obs_again, _ = env.reset(seed=11)
    np.testing.assert_array_equal(obs_again, runs[0][0])


def test_gripper_fingers_open_and_close():
    env = SweepToTopEnv("gripper")
    obs, _ = env.reset(seed=0)
    assert obs[16] == pytest.approx(1.0, abs=1e-5)
    for _ in range(4):
        obs, *_ = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert obs[16] < 0.05
    for _ in range(2):
        obs, *_ = env.step(np.array([0.0, 0.0, E.FINGER_LIMIT / 2], np.float32))
    assert 0.3 < obs[16] < 0.7  # a half grip holds the fingers half open
    for _ in range(4):
        obs, *_ = env.step(np.array([0.0, 0.0, -1.0], np.float32))
    assert obs[16] > 0.97


def test_robot_speed_and_turn_limits():
    env = SweepToTopEnv("shortstick")
    env.reset(seed=0, options={"debris_poses": [(-0.8, 0.9, 0), (0.16, 0.9, 0), (0.64, 0.9, 0)]})
    for _ in range(4):
        obs, *_ = env.step(np.array([5.0, 0.0], np.float32))  # clipped to 0.8 units/s
    assert obs[1] - (-0.6) < 0.8 * 0.5 + 1e-6
    for _ in range(2):
        obs, *_ = env.step(np.array([0.0, 5.0], np.float32))
    assert math.atan2(obs[9], obs[8]) <= 2.5 * 0.25 + 1e-6  # at most 2.5 rad/s


def test_bad_actions_raise_and_leave_state_untouched():
    env = SweepToTopEnv("shortstick")
    ref = SweepToTopEnv("shortstick")
    obs0, _ = env.reset(seed=4)
    ref.reset(seed=4)
    with pytest.raises(ShapeError, match=re.escape("must have shape (2,)")):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ShapeError):
        env.step([[0.1, 0.2]])
    with pytest.raises(InvalidActionError, match="NaN or infinite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(InvalidActionError):
        env.step(np.array([0.0, np.inf], np.float32))
    np.testing.assert_array_equal(env._obs(), obs0)
    a = np.array([0.5, 0.1], np.float32)
    np.testing.assert_array_equal(env.step(a)[0], ref.step(a)[0])
    with pytest.raises(gym.error.ResetNeeded):
        SweepToTopEnv().step(np.zeros(3))


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(UnknownNameError, match="known: gripper, longstick, mediumstick, shortstick"):
        SweepToTopEnv("midstick")
    with pytest.raises(UnknownNameError, match="known: diverse, standard"):
        SweepToTopEnv("gripper", "testlayout")
    with pytest.raises(UnknownNameError, match="camera view"):
        SweepToTopEnv(frame_views=("egocentric",))
    task = SweepToTopTask()
    with pytest.raises(UnknownNameError, match="did you mean 'longstick'"):
        task.resolve("xmagical/sweep-to-top:longstik")
    with pytest.raises(UnknownNameError, match="reset option"):
        SweepToTopEnv().reset(seed=0, options={"debris": []})


def test_render_sizes_and_colours():
    env = SweepToTopEnv("gripper", "diverse", render_mode="rgb_array", image_size=384)
    env.reset(seed=2)
    img = env.render()
    assert img.shape == (384, 384, 3) and img.dtype == np.uint8
    top, middle = img[10, 192], img[200, 30]
    assert tuple(top) == E.GOAL_FILL and tuple(middle) == E.BACKGROUND
    for size in (32, 84, 112, 200):
        assert SweepToTopEnv("longstick", render_mode="rgb_array", image_size=size).reset(seed=0) is not None
    small = SweepToTopEnv("longstick", render_mode="rgb_array", image_size=64)
    small.reset(seed=0)
    assert small.render().shape == (64, 64, 3)
    with pytest.raises(ConfigError):
        SweepToTopEnv(render_mode="rgb_array", image_size=4)


# --- task contract ---------------------------------------------------------------------------------------------


def test_task_contract_and_horizon():
    task = irlbench.tasks.get_task("xmagical/sweep-to-top")
    assert isinstance(task, SweepToTopTask)
    assert task.embodiments[0] == "gripper" and task.variants == ("standard", "diverse")
    assert task.objects == ("agent", "debris1", "debris2", "debris3") and task.full_demo_count == 1000
    assert task.horizon("xmagical/sweep-to-top:longstick") == 50 and task.horizon("xmagical/sweep-to-top") == 100
    spec = task.resolve("xmagical/sweep-to-top:longstick:diverse")
    env = task.make_env(spec)
    assert isinstance(env, gym.wrappers.TimeLimit) and env._max_episode_steps == 50
    assert task.gym_id(spec) == "irlbench/SweepToTop-Longstick-Diverse-v0"
    env.reset(seed=0)
    steps = 0
    while True:
        *_, term, trunc, info = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            break
    assert steps == 50


def test_state_only_demo_draws_nothing(monkeypatch):
    from irlbench.tasks.xmagical import render

    def boom(*args, **kwargs):
        raise AssertionError("a state-only demo must not render")

    monkeypatch.setattr(render.Renderer, "render", boom)
    task = SweepToTopTask()
    traj = task.record_demo(TaskSpec.parse("xmagical/sweep-to-top:longstick"), "scripted", 0)
    assert traj.frames.shape[:2] == (len(traj), 0)
    assert traj.states.shape == (len(traj), 16) and traj.actions.shape == (len(traj) - 1, 2)
    assert traj.boxes.shape == (len(traj), 4, 4) and traj.success and traj.scores[-1] == 1.0


def test_demo_with_frames_and_variety():
    task = SweepToTopTask()
    spec = task.resolve("xmagical/sweep-to-top:shortstick")
    a = task.record_demo(spec, "scripted", 1, views=("allocentric",), image_size=40)
    assert a.frames.shape == (len(a), 1, 40, 40, 3) and a.frames.dtype == np.uint8
    again = task.record_demo(spec, "scripted", 1, views=("allocentric",), image_size=40)
    assert a.content_hash() == again.content_hash()
    json.dumps(a.meta)
    # different seeds: different layouts and styles, so different action sequences
    b = task.record_demo(spec, "scripted", 2)
    assert a.meta["params"] != b.meta["params"] and not np.array_equal(a.actions[:10], b.actions[:10])


@pytest.mark.parametrize("emb", EMBS)
def test_scripted_experts_do_the_task(emb):
    """The issue's level, a mean final score >= 0.9 in both environments, with the demos' styles on a few seeds
    (a regression guard; the report's means use 100 seeds per embodiment and environment)."""
    task = SweepToTopTask()
    for var in VARS:
        spec = task.resolve(f"xmagical/sweep-to-top:{emb}:{var}")
        scores = [task.record_demo(spec, "scripted", seed).scores[-1] for seed in range(12)]
        assert np.mean(scores) >= 0.9, (emb, var, scores)


def test_gripper_expert_is_seeded_and_styles_differ():
    from irlbench.tasks.xmagical.controller import GripperSweeper, Sweeper
    from irlbench.tasks.xmagical.experts import sample_params

    assert type(Sweeper("gripper")) is GripperSweeper and type(Sweeper("shortstick")) is Sweeper
    task = SweepToTopTask()
    spec = task.resolve("xmagical/sweep-to-top:gripper:diverse")
    a, again = (task.record_demo(spec, "scripted", 3) for _ in range(2))
    assert a.content_hash() == again.content_hash() and a.success
    # one layout, two styles: different paths to the same end
    env = SweepToTopEnv("gripper")
    runs = []
    for style in (1, 2):
        env.reset(seed=5)
        sweeper = Sweeper("gripper", sample_params("gripper", style))
        actions, info = [], {"success": False}
        while not info["success"] and len(actions) < env.horizon:
            actions.append(sweeper.act(env.scene()))
            *_, info = env.step(actions[-1])
        assert info["success"], style
        runs.append(np.array(actions))
    assert len(runs[0]) != len(runs[1]) or not np.allclose(runs[0], runs[1])


def test_sac_expert_loads_plain_weights(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    from irlbench.tasks.xmagical.experts import EXPERTS_ENV

    task = SweepToTopTask()
    spec = task.resolve("xmagical/sweep-to-top:longstick")
    monkeypatch.delenv(EXPERTS_ENV, raising=False)
    with pytest.raises(ConfigError, match=EXPERTS_ENV):
        task.record_demo(spec, "sac", 0)
    folder = tmp_path / "longstick-standard"
    folder.mkdir()
    torch.manual_seed(0)
    state = {"latent_pi.0.weight": torch.randn(8, 16), "latent_pi.0.bias": torch.zeros(8),
             "latent_pi.2.weight": torch.randn(8, 8), "latent_pi.2.bias": torch.zeros(8),
             "mu.weight": torch.randn(2, 8), "mu.bias": torch.tensor([1.0, 0.0]),
             "log_std.weight": torch.zeros(2, 8), "log_std.bias": torch.zeros(2)}
    torch.save(state, folder / "policy_0.pt")
    (folder / "policy_0.json").write_text(json.dumps(
        {"format": "irlbench-sac-actor-1", "obs_dim": 16, "act_dim": 2, "net_arch": [8, 8], "frame_stack": 1}))
    monkeypatch.setenv(EXPERTS_ENV, str(tmp_path))
    traj = task.record_demo(spec, "sac", 0)
    assert traj.demonstrator == "sac" and len(traj) == 51
    assert (np.abs(traj.actions) <= 1).all() and traj.meta["sac_policy"]["obs_dim"] == 16
    with pytest.raises(ConfigError, match="no SAC experts"):
        task.record_demo(task.resolve("xmagical/sweep-to-top:gripper"), "sac", 0)
