"""Speed of the MuJoCo tasks (xArm Push, xArm Peg in Box, state Pusher): env steps/s against raw physics,
and the two-view frame rate at 84x84.

Targets (issue 4): ``env.step`` without rendering at >= 0.5x the rate of the raw ``mj_step`` x substeps
on the same model with the same motions (so the ratio is what the env adds: action checks, workspace
limits, Push's gliding pusher proxy, observation, distances, boxes, info), and >= 50 frame
pairs/s for the task's two views at 84x84 with software EGL. Both rates of a ratio come from one run,
interleaved; medians of 5 repeats are printed.
Run: pytest -m benchmark tests/benchmarks/test_bench_mujoco_tasks.py -p no:cacheprovider --benchmark-enable -s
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
TASKS = ("xarm/push", "xarm/peg-in-box", "mujoco/state-pusher")


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t)


def _raw_stepper(env, actions: np.ndarray, episode: int):
    """``raw_steps(n)``: from the env's post-reset state, the same motions as the env's (the xArm mocap target,
    Push's pusher proxy, the state Pusher's servo targets moved by the actions and kept in the workspace),
    and the env's substeps as one ``mj_step(model, data, substeps)`` call."""
    model = env.model
    start = mujoco.MjData(model)
    mujoco.mj_copyData(start, model, env.data)
    data = mujoco.MjData(model)
    names = [model.body(i).name for i in range(model.nbody)]
    dim = actions.shape[1]
    if model.nu:  # state pusher: position servos on the effector
        def move(a: np.ndarray) -> None:
            data.ctrl[:2] = np.clip(data.ctrl[:2] + 0.02 * a, (-0.28, 0.3), (0.28, 0.9))
        substeps = 5
    else:
        ee = int(model.body("ee_mocap").mocapid[0])
        pusher = int(model.body("pusher").mocapid[0]) if "pusher" in names else -1
        low, high = np.array([1.35, 0.10, 0.77]), np.array([1.75, 0.50, 1.17])

        def move(a: np.ndarray) -> None:
            pos = data.mocap_pos[ee]
            pos[:dim] = np.clip(pos[:dim] + 0.05 * a, low[:dim], high[:dim])
            if pusher >= 0:
                data.mocap_pos[pusher] = pos - (0.0, 0.0, 0.172)
        substeps = 20

    def raw_steps(n: int) -> None:
        for i in range(n):
            if i % episode == 0:
                mujoco.mj_copyData(data, model, start)
            move(actions[i % episode])
            mujoco.mj_step(model, data, substeps)

    return raw_steps


@pytest.mark.parametrize("name", TASKS)
def test_env_step_rate_vs_raw_physics(name):
    task = get_task(name)
    env = task.make_env(task.resolve(name))  # with its TimeLimit, as RL uses it
    inner = env.unwrapped
    episode = task.episode_steps
    actions = np.random.default_rng(0).uniform(-1, 1, (episode, inner.action_space.shape[0])).astype(np.float32)
    env.reset(seed=0)
    raw_steps = _raw_stepper(inner, actions, episode)

    def env_steps(n: int) -> None:
        env.reset(seed=0)
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % episode])
            if terminated or truncated:
                env.reset()

    n = 1000 if name != "mujoco/state-pusher" else 3000
    env_steps(n // 5)  # warm up
    raw_steps(n // 5)
    env_rates, raw_rates = [], []
    for _ in range(REPEATS):  # interleaved, so drifts in machine load hit both alike
        raw_rates.append(_rate(raw_steps, n))
        env_rates.append(_rate(env_steps, n))
    env_med, raw_med = statistics.median(env_rates), statistics.median(raw_rates)
    ratio = env_med / raw_med
    print(f"\n{name}, median of {REPEATS}: env.step {env_med:.0f} steps/s (resets included), "
          f"raw mj_step x substeps {raw_med:.0f}/s; ratio {ratio:.2f} (target >= 0.5)")
    env.close()
    assert ratio >= 0.5


@pytest.mark.parametrize("name", TASKS)
def test_two_view_frame_rate(name):
    task = get_task(name)
    env = task.make_env(task.resolve(name)).unwrapped
    env.reset(seed=0)
    views = task.views

    def render_pairs(n: int) -> None:
        for _ in range(n):
            env.render_views(views, 84)

    render_pairs(10)  # warm up (GL context, shaders)
    rates = [_rate(render_pairs, 100) for _ in range(REPEATS)]
    med = statistics.median(rates)

    framed = task.make_env(task.resolve(name), frame_views=views, image_size=84)
    framed.reset(seed=0)
    a = np.full(framed.action_space.shape, 0.3, np.float32)
    t = time.perf_counter()
    for _ in range(100):
        *_, truncated, _ = framed.step(a)
        if truncated:
            framed.reset()
    stepped = 100 / (time.perf_counter() - t)
    print(f"\n{name} 84x84 {views}, median of {REPEATS}: {med:.0f} frame pairs/s "
          f"(ratio {med / 50:.2f} of the 50/s target); env.step with both views {stepped:.0f} steps/s")
    env.close()
    framed.close()
    assert med / 50 >= 1.0
