"""A machine-speed reference measured beside every run and fit, so times from different days compare.

The same 2-core machine can be three times slower on one day than on another (shared hosts), so a
protocol's hours mean little without the speed they were measured at. ``reference_speed`` times the work
that dominates a run on a CPU — a SAC-sized update: a 256x256 MLP on a batch of 256, forward, backward and
an Adam step — on one thread for a fraction of a second, and returns updates per second. Runs
(``timings['speed_ref']``) and fits (``fit_speed_ref`` in the model's meta) record it; reports quote the
median beside their hours.

``calibrate`` ties the reference to the one speed the environment notes measured (SB3 SAC, 90 env steps/s on
one thread): ``write_calibration`` stores it as ``speed_calibration.json`` in the folder its caller names
(``irlbench speed --write``: the committed ``reports/baselines/``), and reports, given that file's path by
their caller, scale each run's and fit's hours to that machine by the speed it recorded.

Importing this module imports no torch (reports read ``read_calibration`` and ``REFERENCE_WORK`` from it); the
functions that time things import it.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from irlbench.tasks.errors import ConfigError

REFERENCE_WORK = "a 26-256-256-1 MLP, batch 256: forward, backward, Adam step, on 1 thread"


def reference_speed(seconds: float = 0.3, min_steps: int = 5) -> float:
    """Updates per second of ``REFERENCE_WORK``: the median of three timings of ``seconds / 3`` each.

    Leaves the caller's torch random state and thread count as they were.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            net = torch.nn.Sequential(torch.nn.Linear(26, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                      torch.nn.ReLU(), torch.nn.Linear(256, 1))
            x, y = torch.randn(256, 26), torch.randn(256, 1)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)

        def step() -> None:
            loss = (net(x) - y).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        step()  # warm-up: allocations, kernel selection
        rates = []
        for _ in range(3):
            n, t0 = 0, time.perf_counter()
            while n < min_steps or time.perf_counter() - t0 < seconds / 3:
                step()
                n += 1
            rates.append(n / (time.perf_counter() - t0))
        return sorted(rates)[1]
    finally:
        torch.set_num_threads(threads)


# The environment notes' one speed measured the same way we can measure it here: stable-baselines3 SAC with its
# default MLP, on one torch thread, is update-bound at about 90 env steps/s on the machine the notes describe.
NOTES_SAC_STEPS_PER_S = 90.0
CALIBRATION_NAME = "speed_calibration.json"


def sac_speed(steps: int = 300, warmup: int = 150) -> float:
    """Env steps per second of SB3 SAC (default MLP, one gradient step per env step) on Pendulum-v1, 1 thread.

    Timed after ``warmup`` steps (learning starts at 100), so every timed step includes an update. Leaves the
    caller's torch random state and thread count as they were.
    """
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]):
            model = SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=100, seed=0, device="cpu")
            model.learn(warmup)
            t0 = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            return steps / (time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)


def calibrate(rounds: int = 5, sac_steps: int = 300, progress: Callable[[str], None] | None = None) -> dict:
    """How many reference updates/s the environment notes' machine would measure.

    Each round times ``reference_speed`` before and after a ``sac_speed`` measurement; the ratio of the two
    is about the same on any CPU (both are small-MLP SAC work on one thread), so the notes' 90 SAC steps/s
    times the median ratio is the notes' machine in reference updates per second.
    """
    rows = []
    for i in range(rounds):
        before = reference_speed()
        sac = sac_speed(sac_steps)
        after = reference_speed()
        rows.append({"reference_speed": (before + after) / 2, "sac_steps_per_s": sac,
                     "ratio": (before + after) / 2 / sac})
        if progress:
            progress(f"[round {i + 1}/{rounds}] reference {rows[-1]['reference_speed']:.0f} updates/s, "
                     f"SAC {sac:.1f} env steps/s, ratio {rows[-1]['ratio']:.2f}")
    ratio = float(np.median([r["ratio"] for r in rows]))
    return {"ratio": ratio, "reference_speed": float(np.median([r["reference_speed"] for r in rows])),
            "notes_sac_steps_per_s": NOTES_SAC_STEPS_PER_S,
            "notes_reference_speed": NOTES_SAC_STEPS_PER_S * ratio, "rounds": rows,
            "reference_work": REFERENCE_WORK, "host": platform.node(),
            "date": datetime.now(UTC).isoformat(timespec="seconds")}


def write_calibration(calibration: dict, out: Path) -> Path:
    """Write ``calibration`` (from ``calibrate``) as ``out/speed_calibration.json``; returns its path."""
    out = Path(out)
    path = out / CALIBRATION_NAME
    try:
        out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(calibration, indent=1) + "\n")
        tmp.replace(path)  # a reader never sees half a file
    except OSError as e:
        raise ConfigError(f"cannot write the speed calibration to {path}: {e.strerror or e}; "
                          "pass --out a writable folder") from e
    return path


def read_calibration(path: Path | None = None) -> dict | None:
    """The calibration stored at ``path`` (``irlbench speed --write``), or None when there is none.

    The caller names the file (the CLI: the committed ``reports/baselines/speed_calibration.json``); without
    one there is no calibration to read, and the answer is None.
    """
    if path is None or not Path(path).exists():
        return None
    path = Path(path)
    try:
        cal = json.loads(path.read_text())
        speed = float(cal["notes_reference_speed"])
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a speed calibration ({e}); rewrite it with `irlbench speed --write`") from e
    if not speed > 0:
        raise ValueError(f"{path}: notes_reference_speed must be positive, got {speed}; rewrite it with "
                         "`irlbench speed --write`")
    return cal
