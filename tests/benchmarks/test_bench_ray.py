"""Ray scaling: the same grid on 2 local workers vs on 1, end to end, measured in the same run.

Target (issue 6): time(2 workers) <= 0.6 x time(1 worker). The grid is 4 SAC runs on xArm Reach with the env
reward (nothing to fit, so every second of it can run in parallel); each time includes starting Ray and its
workers, as a user's `irlbench run` does. Needs 2 idle cores: on a loaded machine the ratio says nothing.
Run: pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_ray.py -s
"""

from __future__ import annotations

import time

import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import RayExecutor, run_protocol

pytestmark = pytest.mark.benchmark

GRID = """
name = "ray-scaling"
version = 1
tasks = ["xarm/reach"]
methods = ["env_reward"]
[profiles.smoke]
seeds = 4
[profiles.smoke.rl]
total_steps = 3000
eval_every = 1500
eval_episodes = 5
learning_starts = 500
"""


def _grid_seconds(proto, out, workers: int) -> float:
    t0 = time.perf_counter()
    executor = RayExecutor(num_cpus=workers)
    try:
        summary = run_protocol(proto, "smoke", out, executor, reuse=False)
    finally:
        executor.close()
    assert summary.finished == 4 and not summary.failures
    return time.perf_counter() - t0


def test_two_ray_workers_vs_one(tmp_path):
    path = tmp_path / "ray-scaling.toml"
    path.write_text(GRID)
    proto = load_protocol(path)
    one = _grid_seconds(proto, tmp_path / "one", 1)
    two = _grid_seconds(proto, tmp_path / "two", 2)
    ratio = two / one
    print(f"\nRay grid of 4 SAC runs (3000 steps each): 1 worker {one:.0f} s, 2 workers {two:.0f} s, "
          f"ratio {ratio:.2f} (target <= 0.6)")
    assert ratio <= 0.6
