"""Detector boxes: the boxes an object detector run on a human demonstration video would give.

GraphIRL learns from boxes that, in the paper, come from a detector run on human videos: the whole hand (a
different size and shape from the robot's gripper) with the detector's errors. Its boxes at RL time come from
the simulator (the robot's tool centre, with hand-set sizes; appendix B). A hand demo therefore records two box
sets: ``boxes``, built like the robot's (a small cube around the palm centre: no domain gap, the ``oracle``),
and ``detector_boxes``, the projected bounding box of the whole hand's geometry (palm, fingers, thumb and wrist;
the objects' boxes as they are). :func:`detect` turns the latter into what a detector reports, with seeded noise:

* **Localisation**: the centre moves by a normal error of ``centre_jitter`` times the box's width (x) and height
  (y); width and height are scaled by ``exp`` of a normal error of ``scale_jitter``. The default 0.07 for both
  makes 70 % of detections that overlap their true box by IoU >= 0.5 also reach IoU >= 0.75, the AP75 / AP50
  ratio of a standard one-stage detector on COCO (RetinaNet ResNet-50-FPN: AP50 52.5, AP75 36.5; Lin et al.,
  *Focal Loss for Dense Object Detection*, 2017, table 1b). ``tests/tasks/test_detector.py`` measures it.
* **Missed and spurious detections**, per frame and box, at rates from a published hand-object detector's
  average precision at IoU 0.5 (Shan et al., *Understanding Human Hands in Contact at Internet Scale*, CVPR 2020;
  its released 100K+ego model on its 100K+ego test set: hand AP 90.4, object AP 66.3; github.com/ddshan/
  hand_object_detector). A box is wrong in 1 - AP of the frames (hands 9.6 %, objects 33.7 %), split 2 : 1
  between a miss and a spurious detection (our assumption: the paper reports AP, not the split). A missed box
  is filled as a tracker would, with the nearest earlier detection of that box (a miss at the start takes the
  first later one); a spurious one is a box of the true box's size at a uniform position in the image.
  UNCONFIRMED: which detector GraphIRL ran, and its error rates, are not in the reference.

Errors are independent across frames and boxes. The noise of an episode is drawn from its own seed, the
noise's ``seed`` and the settings, so nested demo subsets (the demo-count ablation) share their episodes' boxes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from irlbench.tasks.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Iterable

    from irlbench.tasks.demos import DemoSet, Trajectory

BOX_SOURCES = ("oracle", "detector")
"""Where demo boxes come from: ``oracle`` (built like the robot's at RL time) or ``detector`` (:func:`detect`)."""

HAND_GEOMS = ("palm_g", "finger0", "finger1", "finger2", "finger3", "thumb", "wrist")
"""The hand demonstrator's geoms a hand detector's box covers (:func:`irlbench.tasks.mujoco.hand.hand_body_xml`):
the hand up to the wrist, not the forearm."""

HAND_ROWS = ("effector",)
"""Names in a task's ``objects`` whose detector box is the demonstrator's hand (the others are objects)."""


@dataclass(frozen=True)
class DetectorNoise:
    """A detector's errors (module docstring: what each does and where its default comes from)."""

    centre_jitter: float = 0.07
    """Standard deviation of the centre's error, as a fraction of the box's width (x) and height (y)."""
    scale_jitter: float = 0.07
    """Standard deviation of log(width) and log(height)'s errors."""
    hand_miss: float = 0.064
    """Fraction of frames in which the hand is not detected (2/3 of 1 - 0.904)."""
    hand_spurious: float = 0.032
    """Fraction of frames in which the hand's box is a false detection elsewhere (1/3 of 1 - 0.904)."""
    object_miss: float = 0.225
    """The same for every other box (2/3 of 1 - 0.663)."""
    object_spurious: float = 0.112
    seed: int = 0
    """Mixed with each episode's seed: another value draws other errors for the same demos."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "seed":
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise ConfigError(f"detector noise field 'seed' must be an integer >= 0, got {v!r}")
                continue
            lo, hi = _RANGES[f.name]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
                raise ConfigError(f"detector noise field {f.name!r} must be a number in [{lo}, {hi}], got {v!r}")
        for kind in ("hand", "object"):
            miss, spurious = self.rates(kind)
            if miss + spurious > 0.9:
                raise ConfigError(f"detector noise: {kind}_miss + {kind}_spurious = {miss + spurious:g} leaves under "
                                  f"10 % of the frames detected; keep their sum <= 0.9")

    def rates(self, kind: str) -> tuple[float, float]:
        """(miss, spurious) rates of a ``hand`` or ``object`` box."""
        return (self.hand_miss, self.hand_spurious) if kind == "hand" else (self.object_miss, self.object_spurious)

    def overrides(self) -> tuple[tuple[str, Any], ...]:
        """The fields that differ from the defaults, sorted (what a demo selection stores and hashes)."""
        default = DetectorNoise()
        return tuple(sorted((k, v) for k, v in asdict(self).items() if v != getattr(default, k)))

    @classmethod
    def of(cls, overrides: dict[str, Any] | tuple[tuple[str, Any], ...] = ()) -> DetectorNoise:
        """The defaults with ``overrides``; an unknown field is an error naming the known ones."""
        items = dict(overrides)
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(items) - set(known))
        if unknown:
            raise ConfigError(f"unknown detector noise field(s) {', '.join(map(repr, unknown))}; "
                              f"known: {', '.join(known)}")
        return replace(cls(), **items)


_RANGES = {"centre_jitter": (0.0, 1.0), "scale_jitter": (0.0, 1.0), "hand_miss": (0.0, 0.9),
           "hand_spurious": (0.0, 0.9), "object_miss": (0.0, 0.9), "object_spurious": (0.0, 0.9)}


def box_kinds(objects: tuple[str, ...]) -> tuple[str, ...]:
    """``hand`` or ``object`` for each of a task's box rows."""
    return tuple("hand" if o in HAND_ROWS else "object" for o in objects)


def episode_rng(episode_seed: int, noise: DetectorNoise) -> np.random.Generator:
    """The generator of one episode's detector errors: its seed, the noise's seed and its settings."""
    settings = [int(round(getattr(noise, f) * 1e6)) for f in _RANGES]
    return np.random.default_rng([int(episode_seed), int(noise.seed), *settings, 0x6465746563])


def detect(clean: np.ndarray, kinds: tuple[str, ...], noise: DetectorNoise, rng: np.random.Generator
           ) -> tuple[np.ndarray, dict[str, int]]:
    """(T, N, 4) float32 detections of ``clean`` boxes (normalised x1, y1, x2, y2), and counts of what was drawn.

    ``kinds[n]`` is ``hand`` or ``object`` (:func:`box_kinds`). Boxes are clipped to the image.
    """
    clean = np.asarray(clean, dtype=np.float64)
    if clean.ndim != 3 or clean.shape[-1] != 4 or clean.shape[1] != len(kinds):
        raise ConfigError(f"detector: boxes of shape {clean.shape} do not match {len(kinds)} box kinds {kinds}")
    T, N, _ = clean.shape
    centre = (clean[..., :2] + clean[..., 2:]) / 2
    size = np.maximum(clean[..., 2:] - clean[..., :2], 1e-6)
    # Every draw is made for every box and frame, whatever the rates: a rate changes only its own errors.
    centre_err = rng.normal(0.0, 1.0, (T, N, 2))
    scale_err = rng.normal(0.0, 1.0, (T, N, 2))
    u = rng.random((T, N))
    spurious_at = rng.random((T, N, 2))
    centre = centre + noise.centre_jitter * centre_err * size
    size = size * np.exp(noise.scale_jitter * scale_err)
    miss_rate = np.array([noise.rates(k)[0] for k in kinds])
    spurious_rate = np.array([noise.rates(k)[1] for k in kinds])
    missed = u < miss_rate
    spurious = ~missed & (u < miss_rate + spurious_rate)
    centre = np.where(spurious[..., None], spurious_at, centre)
    out = np.concatenate([centre - size / 2, centre + size / 2], axis=-1)
    for n in range(N):  # a missed box holds the nearest earlier detection (the first later one at the start)
        seen = np.flatnonzero(~missed[:, n])
        if len(seen) == 0:  # never detected: the clean box (rates <= 0.9 make this vanishingly rare)
            out[:, n] = clean[:, n]
            continue
        src = np.maximum.accumulate(np.where(~missed[:, n], np.arange(T), -1))
        src[src < 0] = seen[0]
        out[:, n] = out[src, n]
    counts = {"frames": int(T * N), "missed": int(missed.sum()), "spurious": int(spurious.sum())}
    return np.clip(out, 0.0, 1.0).astype(np.float32), counts


def detected(traj: Trajectory, noise: DetectorNoise) -> Trajectory:
    """``traj`` with its boxes replaced by what the detector reports from its ``detector_boxes``.

    Its ``meta`` says so (``boxes``, the noise's non-default settings and how many boxes were missed or spurious).
    A demo without detector boxes (a robot demonstrator's: the simulator's boxes, as in the paper) is an error.
    """
    from irlbench.tasks import get_task

    if traj.detector_boxes is None:
        raise ConfigError(
            f"demos.boxes = 'detector': the {traj.demonstrator!r} demos of {traj.spec} have no detector boxes (a "
            f"robot demonstrator's boxes come from the simulator, as at RL time); use boxes = 'oracle' for them, "
            f"or a non-robot demonstrator (hand) where the task has one")
    kinds = box_kinds(get_task(traj.spec).objects)
    boxes, counts = detect(traj.detector_boxes, kinds, noise, episode_rng(traj.seed, noise))
    meta = {**traj.meta, "boxes": "detector", "detector": dict(noise.overrides()), "detector_counts": counts}
    return replace(traj, boxes=boxes, meta=meta)


def with_boxes(demos: Iterable[Trajectory], boxes: str, detector: Any = ()) -> DemoSet:
    """``demos`` with the boxes of source ``boxes`` (one of :data:`BOX_SOURCES`): ``oracle`` keeps the recorded
    ones, ``detector`` gives each episode :func:`detected` with the noise ``DetectorNoise.of(detector)``."""
    from irlbench.tasks.demos import DemoSet

    if boxes not in BOX_SOURCES:
        raise ConfigError(f"unknown box source {boxes!r}; known: {', '.join(BOX_SOURCES)}")
    if boxes == "oracle":
        return demos if isinstance(demos, DemoSet) else DemoSet(list(demos))
    noise = DetectorNoise.of(detector)
    return DemoSet([detected(t, noise) for t in demos])
