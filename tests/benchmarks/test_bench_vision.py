"""Vision-method speed, ratios from one run (issue 3), on one torch thread.

* Encoder throughput, frames/s, inference: ResNet-18 at 112×112 (the paper profile) against the
  small CNN at 64×64 (the CPU profile) and at 112×112.
* SAC env steps/s with a learned vision reward (small CNN, third-person view rendered at 64 px) against
  SAC with the env reward (nothing rendered). Target: ratio >= 0.5. The time per step is split into
  rendering, the reward model and the rest (SAC's update and the env's physics).
* TCC loss forward + backward for a batch of 4 videos × 40 frames (E = 32), and one full XIRL training
  step (augmentation, encoder forward/backward, TCC, Adam) with each encoder.

Run: pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_vision.py -s
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import

import statistics
import time

import numpy as np
import pytest
import torch

from irlbench.methods.base import ObsBatch
from irlbench.methods.nets.encoders import build_encoder
from irlbench.methods.nets.frames import video_batch
from irlbench.methods.nets.tcc import tcc_loss
from irlbench.methods.registry import get_learner
from irlbench.protocols.rl import train_sac
from irlbench.protocols.spec import RLConfig
from irlbench.tasks import get_task
from irlbench.tasks.demos import DemoRequest, collect_demos

pytestmark = pytest.mark.benchmark

CPU_SIZE = 64
"""The CPU profile's resolution (``irlbench.reports.reward_check.PROFILES['small'].image_size``)."""


def _best_rate(fn, n_items: int, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return n_items / best


def test_encoder_throughput():
    torch.set_num_threads(1)
    rates = {}
    for name, size in (("resnet18", 112), ("small_cnn", 112), ("small_cnn", CPU_SIZE)):
        enc = build_encoder(name, 32).eval()
        x = torch.rand(64, 3, size, size)
        with torch.no_grad():
            enc(x[:8])  # warm-up
            rates[(name, size)] = _best_rate(lambda enc=enc, x=x: enc(x), len(x))
    r18, cnn112, cnn64 = rates[("resnet18", 112)], rates[("small_cnn", 112)], rates[("small_cnn", CPU_SIZE)]
    print(f"\nencoder inference, frames/s on 1 thread (batch 64): resnet18@112 {r18:.0f}, small_cnn@112 "
          f"{cnn112:.0f}, small_cnn@{CPU_SIZE} {cnn64:.0f}; ratios small_cnn/resnet18 at 112: {cnn112 / r18:.1f}x, "
          f"CPU profile vs paper profile: {cnn64 / r18:.1f}x")
    assert cnn64 > cnn112 > r18


def test_sac_speed_vision_reward_vs_env_reward():
    torch.set_num_threads(1)
    task = get_task("xarm/reach")
    spec = task.resolve("xarm/reach")
    views = ("third_person",)
    demos = collect_demos(DemoRequest(spec="xarm/reach", n=4, seed=0, demonstrator="xarm", views=views,
                                      image_size=CPU_SIZE))
    xirl = get_learner("xirl")
    # Speed does not depend on how well the encoder is trained: a few steps of the CPU profile's net.
    vision = xirl.fit(demos, xirl.make_config({"encoder": "small_cnn", "image_size": CPU_SIZE, "iterations": 3}))
    models = {"env_reward": (get_learner("env_reward").fit(demos), ()), "xirl": (vision, views)}
    rl = RLConfig(total_steps=1000, eval_every=100_000, eval_episodes=1, learning_starts=300)
    rates: dict[str, list[float]] = {m: [] for m in models}
    for repeat in range(3):  # alternate, so drifts in machine load hit both alike
        for name, (model, frame_views) in models.items():
            def make_env(fv=frame_views):
                return task.make_env(spec, frame_views=fv, image_size=CPU_SIZE)

            _, timings = train_sac(make_env, model, rl, seed=repeat)
            rates[name].append(timings["env_steps_per_s"])
    med = {m: statistics.median(v) for m, v in rates.items()}
    ratio = med["xirl"] / med["env_reward"]

    # Where the time goes: the same steps without SAC, with and without rendering, and the reward model alone.
    env_plain = task.make_env(spec)
    env_frames = task.make_env(spec, frame_views=views, image_size=CPU_SIZE)
    actions = np.random.default_rng(0).uniform(-1, 1, (200, 2)).astype(np.float32)

    def steps(env):
        def run():
            env.reset(seed=0)
            for a in actions:
                *_, term, trunc, info = env.step(a)
                if term or trunc:
                    env.reset()
        return run

    plain = _best_rate(steps(env_plain), len(actions))
    rendered = _best_rate(steps(env_frames), len(actions))
    _, info = env_frames.reset(seed=0)
    one = ObsBatch(frames=info["frames"][None])
    model_rate = _best_rate(lambda: [vision.rewards(one) for _ in range(200)], 200)
    per_step_ms = 1000 / med["xirl"]
    render_ms = 1000 / rendered - 1000 / plain
    model_ms = 1000 / model_rate
    print(f"\nSAC env steps/s, median of 3 (1 torch thread): env_reward {med['env_reward']:.0f}, xirl (small_cnn, "
          f"{CPU_SIZE} px third-person) {med['xirl']:.0f}; ratio {ratio:.3f} (target >= 0.5)\n"
          f"  per vision-reward step {per_step_ms:.1f} ms: rendering {render_ms:.1f} ms, reward model "
          f"{model_ms:.1f} ms (one frame per call), the rest (SAC update, physics, wrappers) "
          f"{per_step_ms - render_ms - model_ms:.1f} ms (a whole env-reward step: {1000 / med['env_reward']:.1f} ms); "
          f"env alone {plain:.0f} steps/s, with rendering {rendered:.0f} steps/s")
    assert ratio >= 0.5


def test_tcc_loss_and_training_step_time():
    torch.set_num_threads(1)
    embs = torch.randn(4, 40, 32, requires_grad=True)
    idxs = torch.sort(torch.randint(0, 100, (4, 40)), dim=1).values
    lens = torch.full((4,), 100)

    def tcc_step():
        for _ in range(20):
            loss = tcc_loss(embs, idxs, lens, temperature=1.0)
            loss.backward()

    tcc_ms = 1000 / _best_rate(tcc_step, 20)
    rng = np.random.default_rng(0)
    step_s = {}
    for name, size, n in (("small_cnn", CPU_SIZE, 3), ("resnet18", 112, 1)):
        videos = [rng.integers(0, 256, (120, size, size, 3), dtype=np.uint8) for _ in range(4)]
        frame_idxs = [np.sort(rng.choice(120, 40, replace=False)) for _ in range(4)]
        enc = build_encoder(name, 32).train()
        opt = torch.optim.Adam(enc.parameters(), lr=1e-5)

        def train_step(enc=enc, opt=opt, videos=videos, frame_idxs=frame_idxs, size=size):
            x = video_batch(videos, frame_idxs, size, rng)
            e = enc(x.flatten(0, 1)).reshape(4, 40, -1)
            loss = tcc_loss(e, torch.from_numpy(np.stack(frame_idxs)), lens, temperature=1.0)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step_s[name] = 1 / _best_rate(train_step, 1, repeats=n)
    print(f"\nTCC loss forward+backward, 4 x 40 frames, E=32: {tcc_ms:.2f} ms (1 thread); one XIRL training step "
          f"(augment, encode 160 frames, TCC, Adam): small_cnn@{CPU_SIZE} {step_s['small_cnn']:.2f} s, "
          f"resnet18@112 {step_s['resnet18']:.2f} s -> 4000 paper iterations ~ "
          f"{4000 * step_s['resnet18'] / 3600:.1f} h on this CPU")
    assert tcc_ms < 1000 * step_s["small_cnn"]
