"""xArm Reach speed: env steps/s against raw physics, and two-camera frame rate at 84x84.

Targets: ``env.step`` (no rendering) at >= 0.5x the rate of 20 raw ``mj_step`` calls on the same
model and the same motions, and >= 50 frame pairs/s (third-person + egocentric) at 84x84 with software EGL.
Run: pytest -m benchmark tests/benchmarks -p no:cacheprovider --benchmark-enable -s
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import

import statistics
import time

import mujoco
import numpy as np
import pytest

from irlbench.tasks import get_task

pytestmark = pytest.mark.benchmark

REPEATS = 5


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t)


def test_env_step_rate_vs_raw_physics():
    task = get_task("xarm/reach")
    env = task.make_env(task.resolve("xarm/reach"))  # with its TimeLimit, as RL uses it
    model = env.unwrapped.model
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 2)).astype(np.float32)
    # The raw baseline simulates the same motions: the env's post-reset state, the mocap moved by
    # the same actions (kept in the workspace), 20 mj_step per step. Only the env's own work differs.
    env.reset(seed=0)
    start = mujoco.MjData(model)
    mujoco.mj_copyData(start, model, env.unwrapped.data)
    raw_data = mujoco.MjData(model)
    mocap = int(model.body("ee_mocap").mocapid[0])

    def env_steps(n: int) -> None:
        env.reset(seed=0)
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % 50])
            if terminated or truncated:
                env.reset()

    def raw_steps(n: int) -> None:
        for i in range(n):
            if i % 50 == 0:
                mujoco.mj_copyData(raw_data, model, start)
            xy = raw_data.mocap_pos[mocap, :2]
            raw_data.mocap_pos[mocap, :2] = np.clip(xy + 0.05 * actions[i % 50], (1.35, 0.10), (1.75, 0.50))
            mujoco.mj_step(model, raw_data, 20)

    env_steps(200)  # warm up
    raw_steps(200)
    env_rates, raw_rates = [], []
    for _ in range(REPEATS):  # interleaved, so drifts in machine load hit both alike
        raw_rates.append(_rate(raw_steps, 2000))
        env_rates.append(_rate(env_steps, 2000))
    env_med, raw_med = statistics.median(env_rates), statistics.median(raw_rates)
    ratio = env_med / raw_med
    print(f"\nxArm Reach, median of {REPEATS}: env.step {env_med:.0f} steps/s (resets included), "
          f"raw mj_step x20 {raw_med:.0f}/s; ratio {ratio:.2f} (target >= 0.5)")
    assert ratio >= 0.5


def test_two_camera_frame_rate():
    task = get_task("xarm/reach")
    env = task.make_env(task.resolve("xarm/reach")).unwrapped
    env.reset(seed=0)
    views = ("third_person", "first_person")

    def render_pairs(n: int) -> None:
        for _ in range(n):
            env.render_views(views, 84)

    render_pairs(10)  # warm up (GL context, shaders)
    rates = [_rate(render_pairs, 100) for _ in range(REPEATS)]
    med = statistics.median(rates)

    # The same, stepping with frames in info (what a frame-based reward wrapper sees).
    framed = task.make_env(task.resolve("xarm/reach"), frame_views=views, image_size=84)
    framed.reset(seed=0)
    a = np.array([0.5, 0.2], np.float32)
    t = time.perf_counter()
    for _ in range(100):
        *_, truncated, _ = framed.step(a)
        if truncated:
            framed.reset()
    stepped = 100 / (time.perf_counter() - t)
    print(f"\nxArm Reach 84x84, median of {REPEATS}: {med:.0f} frame pairs/s "
          f"(ratio {med / 50:.2f} of the 50/s target); env.step with both views {stepped:.0f} steps/s")
    assert med / 50 >= 1.0
