"""SAC env-steps/s with the GraphIRL reward vs with the env reward, measured in the same run.

Target (issue 2): ratio >= 0.9 — the batched reward wrapper must not slow RL down noticeably.
Run: pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_rl.py -s
"""

from __future__ import annotations

import statistics

import pytest

from irlbench.methods.registry import get_learner
from irlbench.protocols.rl import train_sac
from irlbench.protocols.spec import RLConfig
from irlbench.tasks import get_task
from irlbench.tasks.demos import DemoRequest, collect_demos

pytestmark = pytest.mark.benchmark


def test_sac_speed_graphirl_vs_env_reward():
    task = get_task("xarm/reach")
    spec = task.resolve("xarm/reach")
    demos = collect_demos(DemoRequest(spec="xarm/reach", n=4, seed=0, demonstrator="xarm"))
    graphirl = get_learner("graphirl")
    models = {
        "env_reward": get_learner("env_reward").fit(demos),
        # Speed does not depend on how well the encoder is trained: a few steps at paper width.
        "graphirl": graphirl.fit(demos, graphirl.make_config({"iterations": 5, "num_frames": 16})),
    }
    rl = RLConfig(total_steps=1500, eval_every=100_000, eval_episodes=1, learning_starts=300)
    rates: dict[str, list[float]] = {m: [] for m in models}
    for repeat in range(3):  # alternate, so drifts in machine load hit both alike
        for name, model in models.items():
            _, timings = train_sac(lambda: task.make_env(spec), model, rl, seed=repeat)
            rates[name].append(timings["env_steps_per_s"])
    med = {m: statistics.median(v) for m, v in rates.items()}
    ratio = med["graphirl"] / med["env_reward"]
    print(f"\nSAC env steps/s, median of 3 (1 torch thread): env_reward {med['env_reward']:.0f}, "
          f"graphirl {med['graphirl']:.0f}; ratio {ratio:.3f} (target >= 0.9)")
    assert ratio >= 0.9
