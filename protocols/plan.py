"""What a protocol costs before it runs: exact counts from its own expansion, and hours from speeds measured here.

``plan(proto, profile)`` counts what ``run_protocol`` would do from scratch, from the same ``Protocol.expand``:
runs, distinct reward fits (by fit key), demo sets and episodes to generate, env steps, SAC gradient updates (the
``RLConfig`` schedule: ``learning_starts``, ``train_freq`` / ``gradient_steps``, ``initial_updates``) and
evaluation episodes, per (task, method) and in total.

``needed_benches(plan)`` names the unit rates that price it, each timed by a micro-benchmark of a few seconds on
one thread (as a Ray worker has one core): seconds per fit iteration and per reward-model call (per method and
the config that sets its arithmetic, on ``tiny_demos`` shaped like the task's demos: content does not change the
arithmetic), per SAC update and per env step of SAC's loop (per RL engine and task), per step of rendering the
frames a run renders, and per demo episode. ``load_or_measure`` keeps them in ``<out>/cache/plan-speeds.json``,
each with the reference speed (``speed.reference_speed``) measured beside it, so a second plan measures nothing
and ``estimate`` can scale the hours to the environment notes' machine (``speed.read_calibration``).

``estimate(plan, rates, workers)`` is count x rate, summed; its ``assumptions`` say what the model leaves out.
``so_far(estimate, out)`` counts what ``out`` holds already (demo sets and models in its cache, run records of
this protocol or reusable from another's), the measured over planned seconds of the done fits and runs, and what
is left, as planned and at those ratios.
"""

from __future__ import annotations

import json
import os
import platform
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from irlbench.protocols.protocol import Protocol
from irlbench.protocols.spec import RLConfig, RunSpec, content_hash
from irlbench.tasks.errors import ConfigError

SPEEDS_NAME = "plan-speeds.json"
SPEEDS_FORMAT = 1
NOT_ARITHMETIC = ("iterations", "log_every")
"""Config fields that set how long a fit runs or how often it logs, not what one iteration computes."""

ASSUMPTIONS = (
    "the table and totals: from scratch, nothing cached yet; 'done under' counts what --out already holds (demo "
    "sets and models in its cache, run records here or another protocol's with the same work) and 'left' prices "
    "the rest, as planned and scaled by the stage's measured/planned ratio of the done items that recorded "
    "their time (the ratio holds whatever the plan's model misses: fixed costs, two workers sharing the memory "
    "bus, the machine's speed that day)",
    "one core per Ray worker (workers = cores), as the runner schedules num_cpus=1; rates timed on one thread",
    "stages in the runner's order, each waiting for the one before: demos, then fits, then RL runs; no overlap "
    "between stages; within a stage, items go longest first to the least loaded worker",
    "an RL step costs SAC's loop step (actor, env, buffer) + rendering the frames the reward reads + one "
    "reward-model call on one observation; evaluation steps cost the same (an upper bound: evaluation scores "
    "its episodes in one batch), and every evaluation episode runs to the task's time limit",
    "a fit costs its iterations x seconds per iteration; its fixed part (loading demos, the goal embedding over "
    "the demos' frames, saving) is left out",
    "demo episodes: every episode succeeds (failed ones are retried and cost more); detector boxes are free",
    "the measurement stage after the runs (zero-action, offline checks, example episodes) is counted, not "
    "priced",
    "core-hours: every rate is this machine's CPU on one thread; GPU-hours (where a GPU was timed) are apart "
    "from them, with the runner's default GPU shares",
)


# --- counts ----------------------------------------------------------------------------------------


def sac_updates(rl: RLConfig) -> int:
    """Gradient updates SAC makes in ``rl.total_steps`` env steps (stable-baselines3's off-policy loop).

    It collects ``train_freq`` steps per env per round; after every round past ``learning_starts`` steps it
    trains ``gradient_steps`` updates, the first such round ``initial_updates`` instead (the sacv2 burst).
    """
    per_round = rl.train_freq * rl.n_envs
    rounds = -(-rl.total_steps // per_round)
    calls = max(0, rounds - rl.learning_starts // per_round)
    if calls == 0:
        return 0
    per_call = rl.gradient_steps if rl.gradient_steps >= 0 else per_round
    return (calls - 1) * per_call + (rl.initial_updates or per_call)


def evaluations(rl: RLConfig) -> int:
    """How many times a run is evaluated: before training, every ``eval_every`` env steps and at the end."""
    n = 1 + rl.total_steps // rl.eval_every
    return n + (1 if rl.total_steps % rl.eval_every else 0)


@dataclass
class Counts:
    """What one (task, method) cell, or the whole protocol, does."""

    runs: int = 0
    fits: int = 0
    """Distinct fit keys first needed by these runs (a fit shared with an earlier cell counts there)."""
    fit_iterations: int = 0
    env_steps: int = 0
    updates: int = 0
    eval_episodes: int = 0
    eval_steps: int = 0
    demo_sets: int = 0
    demo_episodes: int = 0

    def add(self, other: Counts) -> None:
        for k, v in asdict(other).items():
            setattr(self, k, getattr(self, k) + v)


@dataclass
class Plan:
    """Exact counts of what ``run_protocol(proto, profile)`` does from scratch."""

    protocol: str
    version: int
    profile: str
    cells: dict[tuple[str, str], Counts]
    total: Counts
    measurements: dict[str, int]
    runs: list[RunSpec] = field(repr=False)
    fits: dict[str, Any] = field(repr=False)
    """Distinct FitSpecs by key (those that learn from demos and those that do not)."""
    demo_requests: dict[str, Any] = field(repr=False)
    """Distinct DemoRequests by recipe."""
    fit_cell: dict[str, tuple[str, str]] = field(repr=False, default_factory=dict)
    demo_cell: dict[str, tuple[str, str]] = field(repr=False, default_factory=dict)

    def to_json(self) -> dict:
        return {"protocol": self.protocol, "version": self.version, "profile": self.profile,
                "cells": [{"task": t, "method": m, **asdict(c)} for (t, m), c in self.cells.items()],
                "total": asdict(self.total), "measurements": self.measurements}


def resolved_config(fit: Any) -> dict[str, Any]:
    """Every field of ``fit``'s method config: the method's defaults under the fit's resolved overrides."""
    import dataclasses

    from irlbench.methods.registry import get_learner

    return dataclasses.asdict(get_learner(fit.method).make_config(dict(fit.config)))


def fit_iterations(fit: Any) -> int:
    """Optimizer steps of a fit that learns from demos (its config's ``iterations``; 0 without one)."""
    return int(resolved_config(fit).get("iterations", 0)) if fit.demos is not None else 0


def plan(proto: Protocol, profile: str) -> Plan:
    """Count runs, fits, demos, env steps, updates and evaluations of ``proto`` at ``profile``."""
    from irlbench.protocols.measure import PROTOCOL_MEASURES, plan_measurements
    from irlbench.tasks import get_task

    runs = proto.expand(profile)  # the runner's own grid
    cells: dict[tuple[str, str], Counts] = {}
    fits: dict[str, Any] = {}
    fit_cell: dict[str, tuple[str, str]] = {}
    demos: dict[str, Any] = {}
    demo_cell: dict[str, tuple[str, str]] = {}
    for r in runs:
        cell = (r.task, r.method)
        c = cells.setdefault(cell, Counts())
        episode = get_task(r.task).episode_steps
        c.runs += 1
        c.env_steps += r.rl.total_steps
        c.updates += sac_updates(r.rl)
        c.eval_episodes += evaluations(r.rl) * r.rl.eval_episodes
        c.eval_steps += evaluations(r.rl) * r.rl.eval_episodes * episode
        f = r.fit
        if f.key in fits:
            continue
        fits[f.key], fit_cell[f.key] = f, cell
        c.fits += 1
        c.fit_iterations += fit_iterations(f)
        for req in f.demos.requests() if f.demos else ():
            if req.recipe() not in demos:
                demos[req.recipe()], demo_cell[req.recipe()] = req, cell
                c.demo_sets += 1
                c.demo_episodes += req.n
    total = Counts()
    for c in cells.values():
        total.add(c)
    measures: dict[str, int] = {}
    for m in plan_measurements(proto, profile, runs, PROTOCOL_MEASURES):
        measures[m.kind] = measures.get(m.kind, 0) + 1
    return Plan(proto.name, proto.version, profile, cells, total, measures, runs, fits, demos, fit_cell, demo_cell)


# --- what to time, and timing it --------------------------------------------------------------------


@dataclass(frozen=True)
class Bench:
    """One micro-benchmark: ``kind`` with ``params``; ``key`` names its rates in the speeds file."""

    kind: str
    """``fit`` (fit_iter_s, reward_s), ``sac`` (update_s, step_s), ``render`` (render_s, env_step_s) or
    ``demo`` (episode_s)."""
    params: tuple[tuple[str, Any], ...]
    about: str

    @property
    def key(self) -> str:
        return f"{self.kind}/{content_hash({'kind': self.kind, 'params': [list(p) for p in self.params]})}"


def _fit_bench(fit: Any, task_name: str) -> Bench:
    from irlbench.methods.registry import get_learner
    from irlbench.tasks import get_task

    learner = get_learner(fit.method)
    config = {k: v for k, v in resolved_config(fit).items() if k not in NOT_ARITHMETIC}
    shape: dict[str, Any] = {}
    if "frames" in learner.consumes:
        shape.update(views=len(fit.demos.views), image_size=fit.demos.image_size)
    if "boxes" in learner.consumes:
        shape["objects"] = len(get_task(task_name).objects)
    about = ", ".join(f"{k} {config[k]}" for k in ("encoder", "image_size", "batch_size", "num_frames")
                      if k in config)
    about += "".join(f", {k} {v}" for k, v in shape.items() if k == "objects")
    about = about.removeprefix(", ")
    params = (("method", fit.method), ("config", tuple(sorted(config.items()))),
              ("shape", tuple(sorted(shape.items()))), ("code", fit.code_version))
    return Bench("fit", params, f"{fit.method} fit ({about or 'its config'})")


def _run_frames(r: RunSpec) -> tuple[tuple[str, ...], int]:
    """The views and size a run's env renders (``execute_run``: what the reward model reads, or nothing)."""
    from irlbench.methods.registry import get_learner

    if r.demos is not None and "frames" in get_learner(r.method).consumes:
        return tuple(r.demos.views), r.demos.image_size
    return (), 0


def _sac_bench(r: RunSpec) -> Bench:
    rl = r.rl
    params = (("task", r.task), ("backend", rl.backend), ("net_arch", tuple(rl.net_arch)),
              ("batch_size", rl.batch_size), ("adam_fused", rl.adam_fused), ("n_envs", rl.n_envs))
    return Bench("sac", params, f"SAC {rl.backend} {'x'.join(map(str, rl.net_arch))} batch {rl.batch_size} on {r.task}")


def _render_bench(task: str, views: tuple[str, ...], size: int) -> Bench:
    return Bench("render", (("task", task), ("views", views), ("image_size", size)),
                 f"{task} env steps rendering {', '.join(views)} at {size} px")


def _demo_bench(req: Any) -> Bench:
    params = (("spec", req.spec), ("demonstrator", req.demonstrator), ("views", tuple(req.views)),
              ("image_size", req.image_size))
    return Bench("demo", params, f"{req.demonstrator or 'default'} demo episodes of {req.spec}"
                 + (f" ({', '.join(req.views)} at {req.image_size} px)" if req.views else ""))


@dataclass
class Pricing:
    """Which benchmark prices each part of a plan (filled by ``needed_benches``)."""

    benches: dict[str, Bench]
    run_rates: list[tuple[RunSpec, str, str, str | None]]
    """Per run: its sac bench key, its fit bench key (reward calls), its render bench key (None: no frames)."""
    fit_rates: dict[str, str]
    """Fit key (fits that learn from demos) -> its fit bench key."""
    demo_rates: dict[str, str]
    """Demo recipe -> its demo bench key."""


def needed_benches(p: Plan) -> Pricing:
    benches: dict[str, Bench] = {}

    def need(b: Bench) -> str:
        benches.setdefault(b.key, b)
        return b.key

    fit_rates = {}
    fit_task = {}
    for r in p.runs:
        fit_task.setdefault(r.fit.key, r.task)
    for key, f in p.fits.items():
        if f.demos is not None:
            fit_rates[key] = need(_fit_bench(f, fit_task[key]))
    run_rates = []
    for r in p.runs:
        views, size = _run_frames(r)
        render = need(_render_bench(r.task, views, size)) if views else None
        fit = fit_rates.get(r.fit.key)
        run_rates.append((r, need(_sac_bench(r)), fit, render))
    demo_rates = {recipe: need(_demo_bench(req)) for recipe, req in p.demo_requests.items()}
    return Pricing(benches, run_rates, fit_rates, demo_rates)


def _repeat(fn: Callable[[], None], seconds: float, min_n: int, max_n: int) -> float:
    """Median seconds of ``fn`` over calls made for about ``seconds`` (at least ``min_n``, at most ``max_n``)."""
    times: list[float] = []
    t_start = time.perf_counter()
    while len(times) < max_n and (len(times) < min_n or time.perf_counter() - t_start < seconds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _stand_in_demos(views: int, image_size: int, objects: int, n: int = 2, length: int | None = None) -> Any:
    """``tiny_demos`` shaped like a task's: ``views`` views of ``image_size`` px, ``objects`` boxes; each episode
    cut to ``length`` steps (None: as long as it is)."""
    import dataclasses

    from irlbench.methods.testing import tiny_demos
    from irlbench.tasks.demos import DemoSet

    demos = tiny_demos("frames", n=n, image_size=image_size or 16)
    trajs = []
    for t in demos:
        frames = np.repeat(t.frames, max(views, 1), axis=1)
        boxes = t.boxes[:, np.arange(max(objects, 1)) % t.boxes.shape[1]]
        t = dataclasses.replace(t, frames=frames, boxes=np.ascontiguousarray(boxes))
        if length is not None and len(t) > length:
            t = dataclasses.replace(t, frames=t.frames[:length], boxes=t.boxes[:length], states=t.states[:length],
                                    actions=t.actions[:length - 1], env_rewards=t.env_rewards[:length - 1],
                                    scores=t.scores[:length])
        trajs.append(t)
    return DemoSet(trajs)


def _time_fit(b: Bench, device: str = "cpu") -> dict[str, float]:
    from irlbench.methods.base import ObsBatch
    from irlbench.methods.nets.goal_reward import slice_batch
    from irlbench.methods.registry import get_learner

    p = dict(b.params)
    shape = dict(p["shape"])
    learner = get_learner(p["method"])
    base = dict(p["config"])
    # Frames only as long as one sample needs (TCN's windows): the goal embedding over them is not timed.
    length = max(int(base.get("num_frames", 0)), 16) if "views" in shape else None
    demos = _stand_in_demos(shape.get("views", 1), shape.get("image_size", 16), shape.get("objects", 2), length=length)
    fields = set(learner.config_cls.__dataclass_fields__)

    def fit(iterations: int) -> tuple[Any, list[float], float]:
        stamps: list[float] = []
        config = learner.make_config({**base, "iterations": iterations,
                                      **({"log_every": 1} if "log_every" in fields else {})})
        t0 = time.perf_counter()
        model = learner.fit(demos, config, seed=0, log=lambda step, values: stamps.append(time.perf_counter()),
                            device=device)
        return model, stamps, time.perf_counter() - t0

    model, stamps, _ = fit(2)  # the first iteration warms up; the second is timed between their logs
    per_iter = float(np.mean(np.diff(stamps))) if len(stamps) >= 2 else None
    if per_iter is not None and per_iter < 0.05:  # a cheap iteration: time more of them
        model, stamps, _ = fit(min(200, 3 + int(1.0 / max(per_iter, 1e-4))))
        per_iter = float(np.median(np.diff(stamps)))
    if per_iter is None:  # a learner that does not log each step: the difference of two fits
        _, _, short = fit(1)
        model, _, long = fit(4)
        per_iter = max(0.0, (long - short) / 3)
    one = slice_batch(ObsBatch.from_trajectory(demos[0]), 0, 1)
    model.rewards(one)
    reward_s = _repeat(lambda: model.rewards(one), 0.3, 5, 200)
    return {"fit_iter_s": per_iter, "reward_s": reward_s}


def time_fit(fit: Any, task: str) -> dict[str, float]:
    """Seconds per fit iteration (``fit_iter_s``) and per reward call (``reward_s``) of ``fit`` (a FitSpec) on
    stand-in demos shaped like ``task``'s, with ``reference_speed`` beside it (``speed_ref``); a few seconds, or
    a few iterations of an expensive fit."""
    from irlbench.protocols.speed import reference_speed

    speed = reference_speed()
    rates = _time_fit(_fit_bench(fit, task))
    return {**rates, "speed_ref": (speed + reference_speed()) / 2}


def _time_sac(b: Bench, device: str = "cpu") -> dict[str, float]:
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from irlbench.methods.registry import get_learner
    from irlbench.protocols.rl import LearnedRewardVecEnv, make_sac
    from irlbench.tasks import get_task

    p = dict(b.params)
    task = get_task(p["task"])
    spec = task.resolve(p["task"])
    rl = RLConfig(total_steps=10**6, eval_every=10**6, eval_episodes=1, learning_starts=p["batch_size"],
                  n_envs=p["n_envs"], batch_size=p["batch_size"], train_freq=1, gradient_steps=1,
                  buffer_size=20_000, net_arch=tuple(p["net_arch"]), adam_fused=p["adam_fused"], backend=p["backend"],
                  initial_updates=0)
    env_reward = get_learner("env_reward")
    venv = DummyVecEnv([lambda: task.make_env(spec) for _ in range(rl.n_envs)])
    venv.seed(0)
    env = LearnedRewardVecEnv(venv, env_reward.model_cls(env_reward.make_config({}), {}))
    try:
        agent = make_sac(rl, env, 0, device=device)
        agent.learn(rl.batch_size + 5)  # fills the buffer; compiles (sbx) the update and the actor's step
        update_s = _repeat(lambda: agent.train(gradient_steps=1, batch_size=rl.batch_size), 1.0, 3, 100)
        agent.gradient_steps = 0  # SAC's loop without updates: actor, env step, reward wrapper, buffer
        steps = max(20, min(400, int(1.5 / max(update_s, 1e-3))))
        torch_threads = torch.get_num_threads()
        t0 = time.perf_counter()
        agent.learn(steps, reset_num_timesteps=False)
        step_s = (time.perf_counter() - t0) / steps
        if torch.get_num_threads() != torch_threads:  # a rate timed on another thread count would misprice runs
            raise RuntimeError(f"SAC's loop changed torch's threads from {torch_threads} to "
                               f"{torch.get_num_threads()} while it was timed; the rate is not kept")
    finally:
        env.close()
    return {"update_s": update_s, "step_s": step_s}


def _time_render(b: Bench) -> dict[str, float]:
    from irlbench.tasks import get_task

    p = dict(b.params)
    task = get_task(p["task"])
    spec = task.resolve(p["task"])

    def per_step(**kw: Any) -> float:
        env = task.make_env(spec, **kw)
        try:
            env.reset(seed=0)
            env.action_space.seed(0)
            n, t0 = 0, time.perf_counter()
            while n < 20 or (n < 500 and time.perf_counter() - t0 < 1.0):
                _, _, terminated, truncated, _ = env.step(env.action_space.sample())
                if terminated or truncated:
                    env.reset()
                n += 1
            return (time.perf_counter() - t0) / n
        finally:
            env.close()

    plain = per_step()
    framed = per_step(frame_views=tuple(p["views"]), image_size=p["image_size"])
    return {"render_s": max(0.0, framed - plain), "env_step_s": plain}


def _time_demo(b: Bench) -> dict[str, float]:
    from irlbench.tasks import get_task

    p = dict(b.params)
    task = get_task(p["spec"])
    spec = task.resolve(p["spec"])
    demonstrator = task.check_demonstrator(p["demonstrator"])
    seeds = iter(range(10**6))
    return {"episode_s": _repeat(lambda: task.record_demo(spec, demonstrator, next(seeds), views=tuple(p["views"]),
                                                          image_size=p["image_size"]), 1.5, 2, 20)}


TIMERS: dict[str, Callable[[Bench], dict[str, float]]] = {"fit": _time_fit, "sac": _time_sac,
                                                         "render": _time_render, "demo": _time_demo}


def measure(benches: Iterable[Bench], progress: Callable[[int, int, str], None] | None = None) -> dict[str, dict]:
    """Time ``benches`` on one thread; each rate with the reference speed measured beside the session's timings."""
    import torch

    from irlbench.protocols.speed import reference_speed

    benches = list(benches)
    if any(b.kind == "sac" and dict(b.params)["backend"] == "sbx" for b in benches):
        from irlbench.protocols.rl import _sbx_sac

        _sbx_sac()  # JAX on one core, as in a worker, before anything else starts it
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out: dict[str, dict] = {}
    try:
        speed_before = reference_speed()
        for i, b in enumerate(benches):
            if progress:
                progress(i, len(benches), b.about)
            t0 = time.perf_counter()
            with torch.random.fork_rng(devices=[]):
                rates = TIMERS[b.kind](b)
            out[b.key] = {"kind": b.kind, "about": b.about, **rates, "bench_s": time.perf_counter() - t0,
                          "params": json.loads(json.dumps(b.params, default=str))}
        speed = (speed_before + reference_speed()) / 2
    finally:
        torch.set_num_threads(threads)
    if progress:
        progress(len(benches), len(benches), "done")
    stamp = {"speed_ref": speed, "host": platform.node(), "date": datetime.now(UTC).isoformat(timespec="seconds")}
    return {k: {**v, **stamp} for k, v in out.items()}


# --- the speeds file ----------------------------------------------------------------------------------


def speeds_path(out: Path) -> Path:
    return Path(out) / "cache" / SPEEDS_NAME


def read_speeds(path: Path) -> dict[str, dict]:
    """The rates stored at ``path`` ({} when there is no file). A file that cannot be read is a warning and
    reads as empty: the rates are measured again and the file rewritten."""
    from irlbench.protocols.speed import REFERENCE_WORK

    path = Path(path)
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != SPEEDS_FORMAT or doc.get("reference_work") != REFERENCE_WORK:
            raise ValueError(f"format {doc.get('format')!r} / reference {doc.get('reference_work')!r}, this "
                             f"irlbench writes format {SPEEDS_FORMAT}")
        rates = doc["rates"]
        for key, r in rates.items():
            if not isinstance(r, dict) or not float(r["speed_ref"]) > 0:
                raise ValueError(f"rate {key!r} has no positive speed_ref")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        warnings.warn(f"the plan's speeds file {path} is unreadable ({e}); measuring again and rewriting it",
                      RuntimeWarning, stacklevel=2)
        return {}
    return rates


def write_speeds(path: Path, rates: dict[str, dict]) -> None:
    from irlbench.protocols.speed import REFERENCE_WORK

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"format": SPEEDS_FORMAT, "reference_work": REFERENCE_WORK, "rates": rates},
                                  indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)
    except OSError as e:
        raise ConfigError(f"cannot write the plan's speeds to {path}: {e.strerror or e}; pass --out a writable "
                          "folder") from e


def load_or_measure(pricing: Pricing, path: Path, remeasure: bool = False,
                    progress: Callable[[int, int, str], None] | None = None,
                    measure_fn: Callable[..., dict[str, dict]] | None = None) -> tuple[dict[str, dict], int]:
    """The rates ``pricing`` needs: those stored at ``path``, the others (all, with ``remeasure``) measured now
    and stored. Returns the rates and how many benchmarks ran."""
    stored = {} if remeasure else read_speeds(path)
    missing = [b for k, b in pricing.benches.items() if k not in stored]
    if missing:
        fresh = (measure_fn or measure)(missing, progress)
        kept = read_speeds(path) if remeasure else stored
        stored = {**kept, **fresh}
        write_speeds(path, stored)
    return {k: stored[k] for k in pricing.benches}, len(missing)


# --- the estimate ---------------------------------------------------------------------------------------


@dataclass
class Cost:
    """Core-seconds of one cell or of the whole protocol, by stage."""

    demos: float = 0.0
    fits: float = 0.0
    rl: float = 0.0
    eval: float = 0.0
    notes: float = 0.0
    """The same work on the environment notes' machine (0 without a calibration)."""

    @property
    def total(self) -> float:
        return self.demos + self.fits + self.rl + self.eval

    def add(self, other: Cost) -> None:
        for k in ("demos", "fits", "rl", "eval", "notes"):
            setattr(self, k, getattr(self, k) + getattr(other, k))


@dataclass
class Estimate:
    plan: Plan
    cells: dict[tuple[str, str], Cost]
    total: Cost
    workers: int
    wall_s: float
    """Hours on ``workers`` cores, stage by stage (``ASSUMPTIONS``)."""
    stage_wall_s: dict[str, float]
    rates: dict[str, dict]
    calibration: dict | None = None
    measured: int = 0
    """Benchmarks run for this estimate (0: every rate came from the speeds file)."""
    gpu: str = "no GPU measured"
    gpu_fit_hours: float = 0.0
    gpu_run_hours: float = 0.0
    assumptions: tuple[str, ...] = ASSUMPTIONS
    items: dict[str, dict[str, float]] = field(default_factory=dict)
    """Core-seconds of each item by stage: ``demos`` (recipe), ``fits`` (fit key), ``runs`` (run id)."""
    so_far: SoFar | None = None
    """What of the plan is already done under ``--out``, and how long it took against its price (``so_far``)."""

    @property
    def notes_wall_s(self) -> float:
        return self.wall_s * (self.total.notes / self.total.total) if self.total.total and self.total.notes else 0.0

    def to_json(self) -> dict:
        cells = [{"task": t, "method": m, **asdict(self.plan.cells[(t, m)]),
                  "core_hours": c.total / 3600, **{f"{k}_core_hours": getattr(c, k) / 3600
                                                   for k in ("demos", "fits", "rl", "eval")},
                  "notes_core_hours": c.notes / 3600} for (t, m), c in self.cells.items()]
        return {**self.plan.to_json(), "cells": cells, "core_hours": self.total.total / 3600,
                "notes_core_hours": self.total.notes / 3600 if self.calibration else None,
                "workers": self.workers, "wall_hours": self.wall_s / 3600,
                "stage_wall_hours": {k: v / 3600 for k, v in self.stage_wall_s.items()},
                "notes_wall_hours": self.notes_wall_s / 3600 if self.calibration else None,
                "gpu_hours": (self.gpu_fit_hours + self.gpu_run_hours) or None, "gpu_fit_hours": self.gpu_fit_hours,
                "gpu_run_hours": self.gpu_run_hours, "gpu": self.gpu, "rates": self.rates,
                "assumptions": list(self.assumptions),
                "so_far": self.so_far.to_json() if self.so_far else None,
                "calibration": {k: self.calibration[k] for k in ("notes_reference_speed", "host", "date")
                                if k in self.calibration} if self.calibration else None}


def makespan(durations: Iterable[float], workers: int) -> float:
    """Longest-first list scheduling of ``durations`` onto ``workers``: when the last one finishes."""
    import heapq

    loads = [0.0] * max(1, workers)
    for d in sorted(durations, reverse=True):
        heapq.heapreplace(loads, loads[0] + d)
    return max(loads)


def estimate(p: Plan, pricing: Pricing, rates: dict[str, dict], workers: int,
             calibration: dict | None = None) -> Estimate:
    """Core-seconds of ``p`` at ``rates`` (count x rate per item), per cell and in total, and the wall time on
    ``workers`` cores; with ``calibration`` (``speed.read_calibration``), also on the environment notes' machine:
    each rate times its own ``speed_ref`` over the notes' reference speed."""
    notes_speed = float(calibration["notes_reference_speed"]) if calibration else 0.0

    def to_notes(key: str) -> float:
        return float(rates[key]["speed_ref"]) / notes_speed if notes_speed else 0.0

    cells = {cell: Cost() for cell in p.cells}
    items: dict[str, dict[str, float]] = {"demos": {}, "fits": {}, "runs": {}}
    for recipe, req in p.demo_requests.items():
        key = pricing.demo_rates[recipe]
        s = req.n * rates[key]["episode_s"]
        c = cells[p.demo_cell[recipe]]
        c.demos += s
        c.notes += s * to_notes(key)
        items["demos"][recipe] = s
    for fit_key, key in pricing.fit_rates.items():
        s = fit_iterations(p.fits[fit_key]) * rates[key]["fit_iter_s"]
        c = cells[p.fit_cell[fit_key]]
        c.fits += s
        c.notes += s * to_notes(key)
        items["fits"][fit_key] = s
    for r, sac, fit, render in pricing.run_rates:
        c = cells[(r.task, r.method)]
        step = rates[sac]["step_s"] + (rates[render]["render_s"] if render else 0.0) + (
            rates[fit]["reward_s"] if fit else 0.0)
        evals = evaluations(r.rl) * r.rl.eval_episodes * _episode_steps(r.task)
        rl_s = r.rl.total_steps * step + sac_updates(r.rl) * rates[sac]["update_s"]
        eval_s = evals * step
        c.rl += rl_s
        c.eval += eval_s
        # each part on the notes' machine by the speed its own rate was measured at
        c.notes += (r.rl.total_steps + evals) * (rates[sac]["step_s"] * to_notes(sac) + (
            rates[render]["render_s"] * to_notes(render) if render else 0.0) + (
            rates[fit]["reward_s"] * to_notes(fit) if fit else 0.0)) + sac_updates(r.rl) * rates[sac]["update_s"] * \
            to_notes(sac)
        items["runs"][r.run_id] = rl_s + eval_s
    total = Cost()
    for c in cells.values():
        total.add(c)
    stage_wall = {k: makespan(v.values(), workers) for k, v in items.items()}
    return Estimate(p, cells, total, workers, sum(stage_wall.values()), stage_wall, rates, calibration, items=items)


# --- what is done already, and how long it took against its price --------------------------------------------


@dataclass
class StageSoFar:
    """One stage of a plan under ``--out``: items done, and the measured seconds of those that recorded theirs."""

    total: int
    done: int = 0
    measured: int = 0
    measured_s: float = 0.0
    """Seconds the measured done items recorded (fits: ``fit_s``; runs: RL and evaluation)."""
    priced_s: float = 0.0
    """This plan's price of the same items."""
    speeds: list[float] = field(default_factory=list)
    """The reference speed each measured item recorded while it ran."""
    left_s: list[float] = field(default_factory=list)
    """The price of each item not done yet."""

    @property
    def ratio(self) -> float | None:
        """Measured over priced seconds of the measured items (None: nothing measured yet)."""
        return self.measured_s / self.priced_s if self.measured and self.priced_s > 0 else None


@dataclass
class SoFar:
    """``so_far``: per stage (demos, fits, runs) what is done under ``out``, and what is left at the plan's
    prices and at the prices scaled by each stage's measured ratio (1 where nothing of it was measured)."""

    out: str
    stages: dict[str, StageSoFar]
    reusable: int
    """Runs not yet in this protocol's folder that another protocol's results hold (copied, not trained)."""
    workers: int

    def left(self, scaled: bool) -> tuple[float, float]:
        """Core-seconds and wall seconds (on ``workers``, stage after stage) of what is left."""
        core = wall = 0.0
        for st in self.stages.values():
            k = (st.ratio or 1.0) if scaled else 1.0
            core += k * sum(st.left_s)
            wall += k * makespan(st.left_s, self.workers)
        return core, wall

    def to_json(self) -> dict:
        stages = {name: {"total": st.total, "done": st.done, "measured": st.measured, "ratio": st.ratio,
                         "median_speed_ref": float(np.median(st.speeds)) if st.speeds else None,
                         "left_core_hours": sum(st.left_s) / 3600} for name, st in self.stages.items()}
        (core, wall), (core_k, wall_k) = self.left(False), self.left(True)
        return {"out": self.out, "stages": stages, "reusable_runs": self.reusable,
                "left_core_hours": core / 3600, "left_wall_hours": wall / 3600,
                "left_core_hours_scaled": core_k / 3600, "left_wall_hours_scaled": wall_k / 3600}


def _read_json(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def so_far(e: Estimate, out: Path) -> SoFar:
    """What of ``e``'s plan ``out`` holds already: demo sets and models in ``out/cache``, run records in the
    protocol's folder (or reusable from another protocol's), each with the seconds it recorded against its
    price here. Unreadable files count as not done (the runner redoes or reports them)."""
    from irlbench.methods.fitting import model_folder
    from irlbench.protocols.records import results_folder
    from irlbench.protocols.runner import find_shared_results

    p, cache = e.plan, Path(out) / "cache"
    stages = {name: StageSoFar(total=len(e.items.get(name, {}))) for name in ("demos", "fits", "runs")}

    def tally(st: StageSoFar, price: float, done: bool, seconds: Any = None, speed: Any = None) -> None:
        if not done:
            st.left_s.append(price)
            return
        st.done += 1
        if isinstance(seconds, (int, float)) and seconds > 0:
            st.measured += 1
            st.measured_s += float(seconds)
            st.priced_s += price
            if isinstance(speed, (int, float)) and speed > 0:
                st.speeds.append(float(speed))

    for recipe, price in e.items.get("demos", {}).items():
        tally(stages["demos"], price, (cache / "demos" / recipe / "manifest.json").exists())
    for key, price in e.items.get("fits", {}).items():
        folder = model_folder(p.fits[key], cache)
        model, fit = _read_json(folder / "model.json"), _read_json(folder / "fit.json") or {}
        meta = (model or {}).get("meta") or {}
        tally(stages["fits"], price, model is not None, fit.get("fit_s"), meta.get("fit_speed_ref"))
    folder = results_folder(out, p.protocol, p.profile)
    runs = {r.run_id: r for r in p.runs}
    here = {rid: _read_json(folder / "runs" / f"{rid}.json") for rid in runs}
    shared = find_shared_results(Path(out), [r for rid, r in runs.items() if here[rid] is None], exclude=folder)
    reusable = 0
    for rid, price in e.items.get("runs", {}).items():
        record = here[rid]
        if record is None and runs[rid].work_id in shared:
            record = _read_json(shared[runs[rid].work_id])
            reusable += record is not None
        timings = (record or {}).get("timings") or {}
        seconds = (timings.get("rl_s") or 0.0) + (timings.get("eval_s") or 0.0) if timings else None
        tally(stages["runs"], price, record is not None, seconds, timings.get("speed_ref"))
    return SoFar(str(out), stages, reusable, e.workers)


GPU_PREFIX = "gpu:"
"""Speeds-file keys of rates timed on a GPU (``irlbench.tools.device_check``): ``gpu:<bench key>``."""


def gpu_estimate(p: Plan, pricing: Pricing, rates: dict[str, dict], gpu_rates: dict[str, dict],
                 per_fit: float, per_run: float) -> tuple[float, float, str]:
    """GPU-hours of the fits and runs whose benches were timed on a GPU (``gpu_rates``, by bench key): a fit
    holds ``per_fit`` of a GPU for its iterations at the GPU's rate; a run holds ``per_run`` for its env steps
    (SAC's loop, rendering and reward calls as on the CPU) and its updates at the GPU's rate. Returns the
    fits' and runs' GPU-hours and a line saying what was priced."""
    fit_s = sum(fit_iterations(p.fits[k]) * gpu_rates[b]["fit_iter_s"] for k, b in pricing.fit_rates.items()
                if b in gpu_rates)
    fits_priced = sum(b in gpu_rates for b in pricing.fit_rates.values())
    run_s, runs_priced = 0.0, 0
    for r, sac, fit, render in pricing.run_rates:
        if sac not in gpu_rates:
            continue
        runs_priced += 1
        reward = (gpu_rates.get(fit) or rates[fit])["reward_s"] if fit else 0.0
        step = gpu_rates[sac]["step_s"] + (rates[render]["render_s"] if render else 0.0) + reward
        evals = evaluations(r.rl) * r.rl.eval_episodes * _episode_steps(r.task)
        run_s += (r.rl.total_steps + evals) * step + sac_updates(r.rl) * gpu_rates[sac]["update_s"]
    if not (fits_priced or runs_priced):
        return 0.0, 0.0, ("no GPU measured (on a GPU machine, `python -m irlbench.tools.device_check --protocol "
                          f"{p.protocol} --profile {p.profile} --out <this --out>` times it)")
    names = sorted({gpu_rates[k].get("gpu", "?") for k in gpu_rates})
    line = (f"{_hours(fit_s * per_fit + run_s * per_run)} (fits {_hours(fit_s * per_fit)} at {per_fit:g} GPU "
            f"each, {fits_priced} of {len(pricing.fit_rates)} timed on a GPU; runs {_hours(run_s * per_run)} at "
            f"{per_run:g} GPU each, {runs_priced} of {len(pricing.run_rates)}, their env steps on the CPU; "
            f"measured on {', '.join(names)})")
    return fit_s * per_fit, run_s * per_run, line


def _episode_steps(task: str) -> int:
    from irlbench.tasks import get_task

    return get_task(task).episode_steps


def plan_protocol(proto: Protocol, profile: str, out: Path, workers: int | None = None, remeasure: bool = False,
                  calibration: Path | None = None,
                  progress: Callable[[int, int, str], None] | None = None) -> Estimate:
    """``plan`` + ``needed_benches`` + ``load_or_measure`` (``out/cache/plan-speeds.json``) + ``estimate``."""
    from irlbench.protocols.speed import read_calibration

    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}; pass --workers 1 or more")
    p = plan(proto, profile)
    pricing = needed_benches(p)
    try:
        cal = read_calibration(calibration)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    rates, measured = load_or_measure(pricing, speeds_path(out), remeasure, progress)
    est = estimate(p, pricing, rates, workers or os.cpu_count() or 1, cal)
    est.measured = measured
    est.so_far = so_far(est, Path(out))
    from irlbench.protocols.device import DEFAULT_GPUS_PER_FIT, DEFAULT_GPUS_PER_RUN

    stored = read_speeds(speeds_path(out))
    gpu_rates = {k: stored[GPU_PREFIX + k] for k in pricing.benches if GPU_PREFIX + k in stored}
    est.gpu_fit_hours, est.gpu_run_hours, est.gpu = (
        h / 3600 if isinstance(h, float) else h
        for h in gpu_estimate(p, pricing, rates, gpu_rates, DEFAULT_GPUS_PER_FIT, DEFAULT_GPUS_PER_RUN))
    return est


# --- the printed plan -------------------------------------------------------------------------------------


def _hours(seconds: float) -> str:
    h = seconds / 3600
    return f"{h:.3g}" if h < 100 else f"{h:,.0f}"


def _count(n: int) -> str:
    return f"{n / 1e6:.3g}M" if n >= 10**6 else f"{n / 1e3:.3g}k" if n >= 10**4 else str(n)


def format_estimate(e: Estimate) -> str:
    """The table per (task, method), the totals, the rates it used and the model's assumptions."""
    p = e.plan
    head = ("task", "method", "runs", "fits", "env steps", "updates", "eval steps", "demo eps", "core-h",
            "(demos/fits/RL/eval)")
    rows = []
    for (task, method), c in p.cells.items():
        cost = e.cells[(task, method)]
        rows.append((task, method, str(c.runs), str(c.fits), _count(c.env_steps), _count(c.updates),
                     _count(c.eval_steps), _count(c.demo_episodes), _hours(cost.total),
                     "/".join(_hours(getattr(cost, k)) for k in ("demos", "fits", "rl", "eval"))))
    t, cost = p.total, e.total
    rows.append(("total", "", str(t.runs), str(t.fits), _count(t.env_steps), _count(t.updates), _count(t.eval_steps),
                 _count(t.demo_episodes), _hours(cost.total),
                 "/".join(_hours(getattr(cost, k)) for k in ("demos", "fits", "rl", "eval"))))
    widths = [max(len(r[i]) for r in (head, *rows)) for i in range(len(head))]
    fmt = "  ".join(f"{{:{'<' if i < 2 else '>'}{w}}}" for i, w in enumerate(widths))
    lines = [f"plan: {p.protocol} (version {p.version}) at profile {p.profile}", "", fmt.format(*head),
             *(fmt.format(*r) for r in rows), ""]
    lines.append(f"totals: {t.runs} runs, {t.fits} fits ({t.fit_iterations:,} fit iterations), {t.env_steps:,} env "
                 f"steps, {t.updates:,} SAC updates, {t.eval_episodes:,} evaluation episodes ({t.eval_steps:,} steps), "
                 f"{t.demo_sets} demo sets ({t.demo_episodes:,} episodes)")
    if p.measurements:
        lines.append("then measurements (counted, not priced): "
                     + ", ".join(f"{n} {k}" for k, n in sorted(p.measurements.items())))
    lines.append(f"core-hours on this machine: {_hours(cost.total)} (demos {_hours(cost.demos)}, fits "
                 f"{_hours(cost.fits)}, RL {_hours(cost.rl)}, evaluation {_hours(cost.eval)})")
    lines.append(f"wall hours on {e.workers} worker(s): {_hours(e.wall_s)} ("
                 + ", ".join(f"{k} {_hours(v)}" for k, v in e.stage_wall_s.items()) + ")")
    if e.calibration:
        lines.append(f"on the environment notes' machine ({float(e.calibration['notes_reference_speed']):.0f} "
                     f"reference updates/s): {_hours(cost.notes)} core-hours, {_hours(e.notes_wall_s)} wall hours on "
                     f"{e.workers} worker(s)")
    else:
        lines.append("on the environment notes' machine: no speed calibration found (irlbench speed --write)")
    lines.append(f"GPU-hours: {e.gpu}")
    if e.so_far and any(st.done for st in e.so_far.stages.values()):
        lines += ["", *format_so_far(e.so_far, e.rates)]
    speeds = sorted({round(float(r["speed_ref"])) for r in e.rates.values()})
    lines += ["", f"rates ({'measured now' if e.measured else 'from the speeds file'}"
              f"{f', {e.measured} benchmark(s) run' if e.measured else ''}; one thread, reference speed "
              f"{', '.join(map(str, speeds))} updates/s):"]
    for r in sorted(e.rates.values(), key=lambda r: (r["kind"], r["about"])):
        values = ", ".join(f"{k} {_seconds(r[k])}" for k in ("fit_iter_s", "reward_s", "update_s", "step_s",
                                                             "render_s", "env_step_s", "episode_s") if k in r)
        lines.append(f"  {r['about']}: {values}")
    lines += ["", "assumptions:", *(f"  - {a}" for a in e.assumptions)]
    return "\n".join(lines)


def format_so_far(f: SoFar, rates: dict[str, dict]) -> list[str]:
    """What is done under ``--out``, the measured-over-planned ratio of each stage, and what is left."""
    done = ", ".join(f"{st.done} of {st.total} {name if name != 'demos' else 'demo sets'}"
                     for name, st in f.stages.items() if st.total)
    reused = f" ({f.reusable} run(s) another protocol's, copied when it runs)" if f.reusable else ""
    lines = [f"done under {f.out}: {done}{reused}"]
    timed = sorted({round(float(r["speed_ref"])) for r in rates.values()})
    for name, st in f.stages.items():
        if st.ratio is None:
            continue
        speed = f", median reference speed {np.median(st.speeds):.0f} while they ran" if st.speeds else ""
        lines.append(f"  {name}: took {st.ratio:.2f}x this plan's estimate ({st.measured} measured{speed}; rates "
                     f"timed at {', '.join(map(str, timed))})")
    (core, wall), (core_k, wall_k) = f.left(False), f.left(True)
    if not any(st.left_s for st in f.stages.values()):
        return [*lines, "left: nothing, every item is done"]
    lines.append(f"left: {_hours(core)} core-hours, {_hours(wall)} wall hours on {f.workers} worker(s) as planned; "
                 f"{_hours(core_k)} core-hours, {_hours(wall_k)} wall hours at each stage's measured ratio "
                 "(1 where none was measured)")
    return lines


def _seconds(s: float) -> str:
    return f"{s * 1e3:.3g} ms" if s < 1 else f"{s:.3g} s"


def progress_printer(stream: Any) -> Callable[[int, int, str], None]:
    """``progress(done, total, what)`` for ``measure``: one line per benchmark, ``[done/total]``."""
    t0 = time.perf_counter()

    def report(done: int, total: int, what: str) -> None:
        if done < total:
            print(f"  measuring [{done + 1}/{total}] {what}", file=stream, flush=True)
        else:
            print(f"  measured {total} rate(s) in {time.perf_counter() - t0:.0f} s", file=stream, flush=True)

    return report


__all__ = ["ASSUMPTIONS", "Bench", "Cost", "Counts", "Estimate", "Plan", "Pricing", "SoFar", "StageSoFar", "estimate",
           "evaluations", "format_estimate", "format_so_far", "load_or_measure", "makespan", "measure",
           "needed_benches", "plan", "plan_protocol", "progress_printer", "read_speeds", "sac_updates", "so_far",
           "speeds_path", "write_speeds"]
