"""The conformance kit: checks every reward-learning method must pass, whoever wrote it.

Use it in a method's tests (built-in or in an outside package; nothing of irlbench's own ``tests/`` is needed)::

    from irlbench.methods.testing import check_learner, tiny_demos

    def test_my_method_conforms():
        check_learner("my_method", tiny_demos("frames"), {"iterations": 3})

``tiny_demos(kind, n, seed)`` builds small synthetic demos from the public ``Trajectory`` / ``DemoSet`` API,
without a simulator: a point reaching a goal, with object boxes, states, env rewards and (``kind="frames"``)
16-px frames on which progress is visible.

``check_learner`` fits the learner on a tiny DemoSet and asserts the contract of ``irlbench.methods.base``:

1. the learner declares ``name``, ``consumes`` (a subset of ``frames``, ``boxes``, ``states``), a frozen
   dataclass ``config_cls`` whose defaults build, and a ``model_cls`` whose ``method`` is its name;
2. ``fit`` returns that model class, and the model's ``meta`` is JSON-able;
3. ``rewards(batch)`` is (B,) float32 and finite, ``embed(batch)`` (B, E) float32 and finite, and
   both give the same values twice over (inference is deterministic);
4. batch-size invariance: scoring the batch whole, one observation at a time, or in uneven chunks
   gives the same rewards;
5. the same demos, config and seed give the same model (the same tensors and rewards);
6. ``save`` then ``irlbench.methods.load_model`` gives a model of the same class with the same config,
   meta, tensors and rewards;
7. a checkpoint of another method is refused by ``model_cls.load`` with a ``CorruptFileError``;
8. a batch missing an input the method consumes is refused with a ``ShapeError`` (not a crash).

Every failed check raises ``ConformanceError`` naming the method, the check and what was seen.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from irlbench.methods.base import INPUTS, ObsBatch, RewardLearner, RewardModel
from irlbench.methods.registry import get_learner, load_model, names, registered
from irlbench.tasks.demos import DemoSet, Trajectory
from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError


class ConformanceError(AssertionError):
    """A method broke the contract; the message names the method and the check."""


# --- tiny synthetic demos (no simulator) ---------------------------------------------------------

TINY_KINDS = ("frames", "boxes", "states")
"""What ``tiny_demos`` can make: demos with frames (and boxes, states), boxes (and states), or states only."""
EFFECTOR_HALF = 0.04
GOAL_HALF = 0.08
FRAME_SIZE = 16


def square_boxes(centres: np.ndarray, half: float) -> np.ndarray:
    """(..., 2) centres → (..., 4) boxes (x1, y1, x2, y2)."""
    return np.concatenate([centres - half, centres + half], axis=-1)


def reach_trajectory(seed: int) -> Trajectory:
    """One synthetic reach episode, without frames; the same seed gives the same episode.

    Two objects in a fixed order, [effector, goal]: the effector's box moves along a noisy straight path
    from a random start to the static goal box over 40–120 steps; states are (effector xy, goal xy); the env
    reward of each step is minus the effector-to-goal distance after it.
    """
    rng = np.random.default_rng(seed)
    length = int(rng.integers(40, 121))
    goal = rng.uniform(0.2, 0.8, size=2)
    start = rng.uniform(0.1, 0.9, size=2)
    while np.linalg.norm(start - goal) < 0.3:
        start = rng.uniform(0.1, 0.9, size=2)
    s = np.linspace(0.0, 1.0, length)[:, None]
    wobble = rng.normal(0.0, 0.015, size=(length, 2)) * np.sin(np.pi * s)  # zero at both ends
    path = start + (goal - start) * s + wobble  # (T, 2)
    boxes = np.stack([square_boxes(path, EFFECTOR_HALF),
                      np.broadcast_to(square_boxes(goal, GOAL_HALF), (length, 4))], axis=1).astype(np.float32)
    dist = np.linalg.norm(path - goal, axis=-1)
    return Trajectory(
        frames=np.zeros((length, 0, 8, 8, 3), np.uint8),
        boxes=boxes,
        states=np.concatenate([path, np.broadcast_to(goal, (length, 2))], axis=1).astype(np.float32),
        actions=np.diff(path, axis=0).astype(np.float32),
        env_rewards=(-dist[1:]).astype(np.float32),
        scores=np.clip(1.0 - dist / dist[0], 0.0, 1.0).astype(np.float32),
        success=True, spec="synthetic/reach", demonstrator="scripted", seed=seed)


def draw_progress(boxes: np.ndarray, seed: int, size: int = FRAME_SIZE) -> np.ndarray:
    """(T, 2, 4) boxes [effector, goal] → (T, 1, size, size, 3) uint8 frames that show progress.

    A red bar grows from the left edge with the effector's progress 1 − d_t / d_0 toward the goal,
    in a band of rows and on a background grey drawn per episode: easy enough for a 16-px CNN to
    learn in a few hundred steps, so tests check the pipeline rather than the data.
    """
    rng = np.random.default_rng(seed)
    centres = (boxes[..., :2] + boxes[..., 2:]) / 2
    dist = np.linalg.norm(centres[:, 0] - centres[:, 1], axis=-1)
    progress = np.clip(1.0 - dist / dist[0], 0.0, 1.0)
    frames = np.full((len(boxes), 1, size, size, 3), int(rng.integers(20, 120)), np.uint8)
    top = int(rng.integers(0, size - 4))
    for t, p in enumerate(progress):
        frames[t, 0, top:top + 4, : int(round(p * size))] = (230, 30, 30)
    return frames


def tiny_demos(kind: str = "frames", n: int = 6, seed: int = 0, *, image_size: int = FRAME_SIZE) -> DemoSet:
    """``n`` synthetic reach episodes (``reach_trajectory``, seeds ``seed`` … ``seed + n − 1``), for tests.

    Args:
        kind: ``frames`` — one ``image_size``-px view drawing the progress, plus boxes and states (any
            method can fit on these); ``boxes`` — 2 object boxes and states, no frames; ``states`` — states
            only (no views, no objects), like a state-only task.
        n: episodes; seed: the first episode's seed (the same arguments give the same demos).
        image_size: side of the frames (``kind="frames"``).
    """
    if kind not in TINY_KINDS:
        raise ConfigError(f"tiny_demos kind must be one of {', '.join(TINY_KINDS)}, got {kind!r}")
    if n < 1:
        raise ConfigError(f"tiny_demos needs n >= 1, got {n}")
    trajs = []
    for i in range(n):
        t = reach_trajectory(seed + i)
        if kind == "frames":
            t = dataclasses.replace(t, frames=draw_progress(t.boxes, seed + i, image_size))
        elif kind == "states":
            t = dataclasses.replace(t, boxes=np.zeros((len(t), 0, 4), np.float32))
        trajs.append(t)
    return DemoSet(trajs)


def observation_batch(demos: DemoSet, max_items: int = 64) -> ObsBatch:
    """Up to ``max_items`` observations from the first demos, with every field a method may read."""
    parts = [ObsBatch.from_trajectory(t) for t in demos[: min(len(demos), 3)]]
    batch = ObsBatch(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])[:max_items]
                        for f in dataclasses.fields(ObsBatch)})
    return batch


def check_learner(name_or_learner: str | RewardLearner, demos: DemoSet,
                  config_overrides: Mapping[str, Any] | None = None, *, seed: int = 0,
                  workdir: Path | None = None, atol: float = 1e-5) -> RewardModel:
    """Fit a learner on tiny demos and assert the method contract (see the module docstring).

    Args:
        name_or_learner: a registered method name, or a learner instance (e.g. an unregistered one).
        demos: a tiny DemoSet with the inputs the learner consumes (frames, boxes, states).
        config_overrides: config fields for a fast fit (a few iterations, a tiny network).
        seed: the fit seed.
        workdir: where the save/load checks write; a temporary folder by default.
        atol: tolerance for "the same rewards" (float32 round-off of different batchings).

    Returns:
        The fitted model, for further method-specific checks.

    Raises:
        ConformanceError: a check failed.
    """
    learner = get_learner(name_or_learner) if isinstance(name_or_learner, str) else name_or_learner
    name = getattr(learner, "name", type(learner).__name__)
    # load_model() finds a checkpoint's learner by name: a learner not registered yet (one being
    # written, or the template) is registered for the duration of the checks.
    known = isinstance(name_or_learner, str) or (name in names() and type(get_learner(name)) is type(learner))
    with contextlib.nullcontext() if known else registered(name, type(learner)):
        return _check(learner, name, name_or_learner, demos, config_overrides, seed, workdir, atol)


def _check(learner: RewardLearner, name: str, name_or_learner: str | RewardLearner, demos: DemoSet,
           config_overrides: Mapping[str, Any] | None, seed: int, workdir: Path | None, atol: float) -> RewardModel:

    def fail(check: str, detail: str) -> None:
        raise ConformanceError(f"method {name!r} fails '{check}': {detail}")

    # 1. Declarations.
    if not isinstance(learner, RewardLearner):
        fail("is a RewardLearner", f"got {type(learner).__name__}")
    if isinstance(name_or_learner, str) and learner.name != name_or_learner:
        fail("registered under its name", f"registered as {name_or_learner!r}, but learner.name is {learner.name!r}")
    if not set(learner.consumes) <= set(INPUTS):
        fail("consumes known inputs", f"consumes {sorted(learner.consumes)}; known inputs: {', '.join(INPUTS)} "
             "(the ObsBatch fields)")
    cls = learner.config_cls
    if not (dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen):  # type: ignore[attr-defined]
        fail("config is a frozen dataclass", f"{cls!r} is not one (use @dataclass(frozen=True))")
    try:
        cls()
    except Exception as e:  # noqa: BLE001 - report whatever the defaults raise
        fail("config defaults build", f"{cls.__name__}() raised {type(e).__name__}: {e}")
    if getattr(learner.model_cls, "method", None) != learner.name:
        fail("model_cls.method is the learner's name",
             f"{learner.model_cls.__name__}.method is {getattr(learner.model_cls, 'method', None)!r}")
    config = learner.make_config(dict(config_overrides or {}))

    # 2. Fit.
    model = learner.fit(demos, config, seed=seed)
    if type(model) is not learner.model_cls:
        fail("fit returns model_cls", f"got {type(model).__name__}, expected {learner.model_cls.__name__}")
    try:
        json.dumps(model.meta)
    except TypeError as e:
        fail("meta is JSON-able", str(e))

    # 3. Shapes, dtypes, determinism.
    batch = observation_batch(demos)
    B = len(batch)
    r = model.rewards(batch)
    if not (isinstance(r, np.ndarray) and r.shape == (B,) and r.dtype == np.float32):
        fail("rewards are (B,) float32", f"got {type(r).__name__} {getattr(r, 'shape', None)} "
             f"{getattr(r, 'dtype', None)} for B={B}")
    if not np.isfinite(r).all():
        fail("rewards are finite", f"{int((~np.isfinite(r)).sum())} of {B} are not")
    e = model.embed(batch)
    if not (isinstance(e, np.ndarray) and e.ndim == 2 and len(e) == B and e.dtype == np.float32):
        fail("embed is (B, E) float32",
             f"got {type(e).__name__} {getattr(e, 'shape', None)} {getattr(e, 'dtype', None)}")
    if not np.isfinite(e).all():
        fail("embeddings are finite", "some are NaN or infinite")
    if not np.array_equal(model.rewards(batch), r):
        fail("rewards are deterministic", "scoring the same batch twice gave different rewards")

    # 4. Batch-size invariance.
    from irlbench.methods.nets.goal_reward import slice_batch

    singles = np.concatenate([model.rewards(slice_batch(batch, i, i + 1)) for i in range(B)])
    cuts = [0, 1, 4, max(B // 2, 5), B]
    chunks = np.concatenate([model.rewards(slice_batch(batch, a, b)) for a, b in zip(cuts, cuts[1:]) if b > a])
    e_singles = np.concatenate([model.embed(slice_batch(batch, i, i + 1)) for i in range(B)])
    if not np.allclose(e_singles, e, atol=atol * max(1.0, float(np.abs(e).max())), rtol=1e-4):
        fail("batch-size invariance", f"embeddings computed one at a time differ from the whole batch by up to "
             f"{np.abs(e_singles - e).max():.3g} (does a layer mix observations of a batch, e.g. BatchNorm in "
             "training mode?)")
    for label, other in (("one at a time", singles), ("in uneven chunks", chunks)):
        if not np.allclose(other, r, atol=atol, rtol=1e-5):
            fail("batch-size invariance", f"rewards scored {label} differ from the whole batch by up to "
                 f"{np.abs(other - r).max():.3g} (if the model is barely trained, a huge distance scale can "
                 "amplify float round-off: fit a few more iterations)")

    # 5. Same seed, same model.
    again = learner.fit(demos, config, seed=seed)
    _same_tensors(model, again, lambda k: fail("same seed gives the same model", k))
    if not np.allclose(again.rewards(batch), r, atol=atol, rtol=1e-5):
        fail("same seed gives the same model", "a second fit with the same seed scores differently")

    # 6-7. Save, load, refuse another method's checkpoint.
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        folder = model.save(Path(tmp) / "model")
        loaded = load_model(folder)
        if type(loaded) is not type(model):
            fail("save/load round trip", f"load_model gave {type(loaded).__name__}, not {type(model).__name__}")
        if loaded.config != model.config:
            fail("save/load round trip", f"config changed: {loaded.config} != {model.config}")
        if json.loads(json.dumps(loaded.meta)) != json.loads(json.dumps(model.meta)):
            fail("save/load round trip", f"meta changed: {loaded.meta} != {model.meta}")
        _same_tensors(model, loaded, lambda k: fail("save/load round trip", k))
        if not np.allclose(loaded.rewards(batch), r, atol=atol, rtol=1e-5):
            fail("save/load round trip", "the loaded model scores differently")

        other = Path(tmp) / "other"
        other.mkdir()
        doc = json.loads((folder / "model.json").read_text())
        doc["method"] = "env_reward" if learner.name != "env_reward" else "graphirl"
        (other / "model.json").write_text(json.dumps(doc))
        (other / "weights.pt").write_bytes((folder / "weights.pt").read_bytes())
        try:
            load_model(other, method=learner.name)
        except CorruptFileError as err:
            if doc["method"] not in str(err):
                fail("another method's checkpoint is refused", f"the error does not name the method: {err}")
        else:
            fail("another method's checkpoint is refused", f"load_model(method={learner.name!r}) accepted a "
                 f"{doc['method']!r} checkpoint")

    # 8. Missing inputs are a clear error (an input's name is the ObsBatch field it arrives in).
    for field in sorted(learner.consumes):
        empty = dataclasses.replace(batch, **{field: None})
        try:
            model.rewards(empty)
        except ShapeError:
            pass
        except Exception as err:  # noqa: BLE001
            fail("a batch without a consumed input is refused",
                 f"without '{field}' rewards() raised {type(err).__name__}: {err}, not a ShapeError")
        else:
            fail("a batch without a consumed input is refused", f"rewards() accepted a batch without '{field}'")
    return model


def _same_tensors(a: RewardModel, b: RewardModel, fail) -> None:
    ta, tb = a.tensors(), b.tensors()
    if set(ta) != set(tb):
        fail(f"tensor names differ: {sorted(set(ta) ^ set(tb))[:5]}")
    for k in ta:
        if ta[k].shape != tb[k].shape or not torch.equal(ta[k], tb[k]):
            fail(f"tensor {k!r} differs")
