"""SweepToTop speed against the original x-magical 0.0.4, measured side by side in one run.

Targets (issue 5): state-only env steps/s >= 10x the original's State env (which draws a 384 x 384 frame every
step); with allocentric frames at 384 x 384 >= 2x the original's Pixels env; at 112 x 112 faster than at 384.
The original runs in its own venv (``irlbench/tools/xmagical_agreement.py``); without it these tests skip.
Run: pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_xmagical.py -p no:cacheprovider
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from irlbench.tasks.xmagical.sweep_to_top import SweepToTopTask
from irlbench.tools.xmagical_agreement import CREATE_HINT, ref_python, run_probe

pytestmark = pytest.mark.benchmark

STEPS = 400
EMBS = ("gripper", "longstick")
MODES = {"state": ((), 84, "state", 10.0), "pixels384": (("allocentric",), 384, "pixels", 2.0)}


@pytest.fixture(scope="module")
def reference() -> dict:
    py = ref_python()
    if py is None:
        pytest.skip(f"the original x-magical 0.0.4 is not installed; create its venv with: {CREATE_HINT}")
    return {emb: run_probe({"speed": {"embodiment": emb, "steps": 1500}}, py)["speed"] for emb in EMBS}


def _env_and_run(emb: str, frame_views: tuple[str, ...], size: int):
    task = SweepToTopTask()
    env = task.make_env(task.resolve(f"xmagical/sweep-to-top:{emb}"), frame_views=frame_views, image_size=size)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, env.action_space.shape[0])).astype(np.float32)
    env.reset(seed=0)

    def run() -> None:
        for a in actions:
            *_, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return run


def _best_rate(run, repeats: int = 3) -> float:
    best = 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        run()
        best = max(best, STEPS / (time.perf_counter() - t))
    return best


@pytest.mark.parametrize("emb", EMBS)
@pytest.mark.parametrize("mode", list(MODES))
def test_speed_against_the_original(benchmark, reference, emb, mode):
    views, size, ref_key, target = MODES[mode]
    run = _env_and_run(emb, views, size)
    run()  # warm-up: renderer caches, first allocations
    benchmark.pedantic(run, rounds=5, iterations=1)
    stats = getattr(benchmark, "stats", None)
    ours = STEPS / stats.stats.min if stats else _best_rate(run)
    ref = reference[emb][ref_key]
    ratio = ours / ref
    benchmark.extra_info.update({"ours_steps_per_s": round(ours), "original_steps_per_s": round(ref),
                                 "ratio": round(ratio, 2), "target": target})
    assert ratio >= target, f"{emb} {mode}: {ours:.0f} steps/s is {ratio:.1f}x the original's {ref:.0f} (< {target}x)"


@pytest.mark.parametrize("emb", EMBS)
def test_pixels_112_faster_than_384(benchmark, reference, emb):
    run112 = _env_and_run(emb, ("allocentric",), 112)
    run384 = _env_and_run(emb, ("allocentric",), 384)
    run112()
    run384()
    benchmark.pedantic(run112, rounds=5, iterations=1)
    stats = getattr(benchmark, "stats", None)
    r112 = STEPS / stats.stats.min if stats else _best_rate(run112)
    r384 = _best_rate(run384, repeats=5)
    ratio = r112 / reference[emb]["pixels"]
    benchmark.extra_info.update({"ours_112_steps_per_s": round(r112), "ours_384_steps_per_s": round(r384),
                                 "ratio_112_vs_original_pixels": round(ratio, 2)})
    assert r112 > r384, f"{emb}: 112 x 112 ({r112:.0f}/s) is not faster than 384 x 384 ({r384:.0f}/s)"
