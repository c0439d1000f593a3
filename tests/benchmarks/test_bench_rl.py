"""The RL engine's speed and memory, ratios from one run on one thread (issue 19).

* env steps/s of the new default (SBX, the reference's sacv2 settings) against what ``small`` ran before it
  (stable-baselines3's torch SAC, 128x128, batch 256, an update every env step, fused Adam), on xArm Reach
  with the env reward and with the GraphIRL reward. Target: >= 5x for both.
* The learned-reward overhead on the new default: GraphIRL reward >= 0.9 x env reward.
* The torch backend at the same settings, for the record (the backend choice: reports/engines/sac-backends.md).
* Peak memory of one worker process (a fresh interpreter running one run) per backend.

Each run's process CPU time over its wall time says how many cores it used (target: one).

Each engine runs in a fresh process per round, as a worker running one protocol does (in one process, an sbx
run after a torch run of the sacv2 settings measured ~15 % slower than after none). Whole runs are timed as a
protocol runs them: random steps, the burst of updates, training; the evaluation is
excluded (``env_steps_per_s``). Each engine first runs once untimed, so JAX's compilation (once per worker
process and network shape) is not counted.

Run: pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_rl.py -s
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import subprocess
import sys
import time

import pytest

from irlbench.methods.registry import get_learner
from irlbench.protocols.rl import train_sac
from irlbench.protocols.spec import rl_config
from irlbench.tasks import get_task
from irlbench.tasks.demos import DemoRequest, collect_demos

pytestmark = pytest.mark.benchmark

BUDGET = {"total_steps": 4000, "eval_every": 100_000, "eval_episodes": 1, "learning_starts": 1000}
ENGINES = {
    "sbx-sacv2": rl_config("sacv2", **BUDGET),  # the new default
    "sb3-sacv2": rl_config("sacv2", backend="sb3", **BUDGET),
    "before": rl_config("sb3-defaults", net_arch=(128, 128), adam_fused=True, **BUDGET),  # small until now
}
MODELS = ("env_reward", "graphirl")


def engine_worker(engine: str) -> None:
    """One engine's timed runs in this process (``python -m tests.benchmarks.test_bench_rl <engine>``): a fresh
    process per engine, as a worker running one protocol is; prints {reward: [env steps/s, cores]} as JSON."""
    import torch

    torch.set_num_threads(1)
    task = get_task("xarm/reach")
    spec = task.resolve("xarm/reach")
    demos = collect_demos(DemoRequest(spec="xarm/reach", n=4, seed=0, demonstrator="xarm"))
    graphirl = get_learner("graphirl")
    models = {
        "env_reward": get_learner("env_reward").fit(demos),
        # Speed does not depend on how well the encoder is trained: a few steps at paper width.
        "graphirl": graphirl.fit(demos, graphirl.make_config({"iterations": 5, "num_frames": 16})),
    }
    rl = ENGINES[engine]
    for model in models.values():  # untimed: JAX compiles once per process and shape, as a worker does
        train_sac(lambda: task.make_env(spec), model, dataclasses.replace(rl, total_steps=1200), seed=99)
    out = {}
    for name, model in models.items():
        wall, cpu = time.perf_counter(), time.process_time()
        _, timings = train_sac(lambda: task.make_env(spec), model, rl, seed=0)
        out[name] = [timings["env_steps_per_s"], (time.process_time() - cpu) / (time.perf_counter() - wall)]
    print(json.dumps(out))


def test_sac_engine_speed_and_learned_reward_overhead():
    rates: dict[tuple[str, str], list[float]] = {(e, m): [] for e in ENGINES for m in MODELS}
    cores: dict[tuple[str, str], list[float]] = {(e, m): [] for e in ENGINES for m in MODELS}
    for _ in range(3):  # alternate, so drifts in machine load hit every engine alike
        for engine in ENGINES:
            out = subprocess.run([sys.executable, "-m", "tests.benchmarks.test_bench_rl", engine], capture_output=True,
                                 text=True, check=True)
            for name, (rate, used) in json.loads(out.stdout.strip().splitlines()[-1]).items():
                rates[(engine, name)].append(rate)
                cores[(engine, name)].append(used)
    med = {k: statistics.median(v) for k, v in rates.items()}
    used = {k: statistics.median(v) for k, v in cores.items()}
    lines = ["", "SAC env steps/s on xArm Reach, median of 3 whole 4000-step runs (a process per engine and round):"]
    for (engine, name), v in med.items():
        lines.append(f"  {engine:10s} {name:10s} {v:6.0f}  ({v / med[('before', name)]:.2f}x the engine before; "
                     f"{used[(engine, name)]:.2f} cores: process CPU time / wall time)")
    overhead = med[("sbx-sacv2", "graphirl")] / med[("sbx-sacv2", "env_reward")]
    lines.append(f"  GraphIRL reward / env reward on the new default: {overhead:.3f} (target >= 0.9)")
    print("\n".join(lines))
    for name in MODELS:
        assert med[("sbx-sacv2", name)] / med[("before", name)] >= 5, f"new default < 5x the engine before ({name})"
    assert overhead >= 0.9
    assert all(used[(e, m)] < 1.1 for e in ENGINES for m in MODELS), "an engine took more than one core"


WORKER = """
import json, sys, torch
torch.set_num_threads(1)
from irlbench.methods.env_reward import EnvRewardConfig, EnvRewardModel
from irlbench.protocols.rl import train_sac
from irlbench.protocols.spec import rl_config
from irlbench.tasks import get_task
task = get_task("xarm/reach"); spec = task.resolve("xarm/reach")
rl = rl_config("sacv2", backend=sys.argv[1], total_steps=2000, eval_every=2000, eval_episodes=2)
train_sac(lambda: task.make_env(spec), EnvRewardModel(EnvRewardConfig()), rl, seed=0)
# VmHWM: this process's peak resident memory (ru_maxrss would carry the parent's peak across fork and exec)
hwm_kib = int(open("/proc/self/status").read().split("VmHWM:")[1].split()[0])
print(json.dumps({"max_rss_mib": hwm_kib / 1024, "jax": "jax" in sys.modules}))
"""


def test_worker_memory_per_backend():
    """Peak RSS of a fresh process that imports the engine and runs one short Reach run."""
    peak = {}
    for backend in ("sbx", "sb3"):
        out = subprocess.run([sys.executable, "-c", WORKER, backend], capture_output=True, text=True, check=True)
        doc = json.loads(out.stdout.strip().splitlines()[-1])
        assert doc["jax"] == (backend == "sbx")  # the torch backend never loads JAX
        peak[backend] = doc["max_rss_mib"]
    print(f"\npeak memory of one worker process running a Reach run: sbx {peak['sbx']:.0f} MiB, "
          f"sb3 {peak['sb3']:.0f} MiB")
    assert peak["sbx"] < 4096 and peak["sb3"] < 4096


if __name__ == "__main__":
    engine_worker(sys.argv[1])
