"""Trajectories and demo sets, and their on-disk format.

On disk a DemoSet is a folder::

    <root>/<recipe>/manifest.json      # request, per-episode sha256, the set's content key
    <root>/<recipe>/episode_00000.npz  # one compressed episode (numpy arrays only, no pickle)

``recipe`` is the hash of what produced the set (task spec, demonstrator, count, seed, views,
image size, code version), so a cache lookup needs no generation. ``key`` is the hash of the
content (the episodes' hashes in order), so the same demos give the same key however they were
made. Files are written with fixed zip timestamps: generating twice gives the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError, UnknownNameError

FORMAT_VERSION = 1
DEMO_CODE_VERSION = 3
"""Bump when a change to experts, demonstrators, cameras or boxes changes the demos they make. 3: hand demos
record ``detector_boxes``, and Push's and Peg in Box's egocentric camera follows the hand."""

_ARRAYS = ("frames", "boxes", "states", "actions", "env_rewards", "scores")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass
class Trajectory:
    """One episode as arrays. T observations, T - 1 actions.

    Attributes:
        frames: (T, V, H, W, 3) uint8 camera frames; V = 0 when no view was rendered.
        boxes: (T, N, 4) float32 object boxes, normalised (x1, y1, x2, y2) image coordinates.
        states: (T, S) float32 task states.
        actions: (T - 1, A) float32 actions (for non-robot demonstrators, their normalised motion).
        env_rewards: (T - 1,) float32 env reward of each step.
        scores: (T,) float32 the task's success measure at each observation.
        success: whether the episode succeeded (the task's latched test).
        spec: the task spec string; demonstrator: who acted; seed: the episode's seed.
        meta: small JSON-able facts (scene colours, goal shape, length in seconds ...).
        detector_boxes: (T, N, 4) float32 boxes a detector would outline, before its errors
            (:mod:`irlbench.tasks.detector`): for a non-robot demonstrator, its whole hand in place of the
            effector's box; None for robot demonstrators, whose boxes are the simulator's, as at RL time.
    """

    frames: np.ndarray
    boxes: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    env_rewards: np.ndarray
    scores: np.ndarray
    success: bool
    spec: str
    demonstrator: str
    seed: int
    meta: dict = field(default_factory=dict)
    detector_boxes: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = len(self.boxes)
        checks = {
            "frames": (self.frames.ndim == 5 and len(self.frames) == T and self.frames.dtype == np.uint8,
                       "(T, V, H, W, 3) uint8"),
            "boxes": (self.boxes.ndim == 3 and self.boxes.shape[-1] == 4, "(T, N, 4)"),
            "states": (self.states.ndim == 2 and len(self.states) == T, "(T, S)"),
            "actions": (self.actions.ndim == 2 and len(self.actions) == T - 1, "(T - 1, A)"),
            "env_rewards": (self.env_rewards.shape == (T - 1,), "(T - 1,)"),
            "scores": (self.scores.shape == (T,), "(T,)"),
        }
        if self.detector_boxes is not None:
            checks["detector_boxes"] = (self.detector_boxes.shape == self.boxes.shape, f"{self.boxes.shape} (as boxes)")
        for name, (ok, want) in checks.items():
            if not ok:
                arr = getattr(self, name)
                raise ShapeError(f"Trajectory.{name} has shape {arr.shape} {arr.dtype}; expected {want} with T={T}")
        if T < 2:
            raise ShapeError(f"a trajectory needs at least 2 observations, got {T}")

    def __len__(self) -> int:
        return len(self.boxes)

    @property
    def num_views(self) -> int:
        return self.frames.shape[1]

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays as stored (``detector_boxes`` only where there are some: robot demos keep their hashes)."""
        names = _ARRAYS + (("detector_boxes",) if self.detector_boxes is not None else ())
        return {k: np.ascontiguousarray(getattr(self, k)) for k in names}

    def info(self) -> dict:
        return {"success": bool(self.success), "spec": self.spec, "demonstrator": self.demonstrator,
                "seed": int(self.seed), "meta": self.meta}

    def content_hash(self) -> str:
        h = hashlib.sha256(json.dumps(self.info(), sort_keys=True).encode())
        for name, arr in self.arrays().items():
            h.update(f"{name}{arr.dtype.str}{arr.shape}".encode())
            h.update(arr.tobytes())
        return h.hexdigest()

    def save(self, path: Path) -> None:
        """Write one compressed ``.npz`` (deterministic bytes)."""
        tmp = path.with_suffix(".tmp")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in {**self.arrays(), "info": _json_array(self.info())}.items():
                zi = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
                zi.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(zi, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, arr, allow_pickle=False)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, *, regenerate_hint: str = "") -> Trajectory:
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS}
                if "detector_boxes" in z.files:
                    arrays["detector_boxes"] = z["detector_boxes"]
                info = json.loads(bytes(z["info"]).decode())
        except FileNotFoundError as e:
            raise CorruptFileError(f"demo file {path} is missing. {regenerate_hint}".strip()) from e
        except Exception as e:  # BadZipFile, EOFError, ValueError, KeyError: all mean a damaged file
            raise CorruptFileError(
                f"demo file {path} is corrupt or truncated ({type(e).__name__}: {e}). {regenerate_hint}".strip()
            ) from e
        return cls(**arrays, **info)


def _json_array(obj: object) -> np.ndarray:
    return np.frombuffer(json.dumps(obj, sort_keys=True).encode(), dtype=np.uint8)


def content_hash(obj: object, n: int = 16) -> str:
    """The first ``n`` hex digits of the sha256 of ``obj`` as sorted JSON: every key in irlbench is one."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


@dataclass(frozen=True)
class DemoRequest:
    """What to generate: ``n`` episodes of ``demonstrator`` on ``spec``, episode i from seed ``seed + i``."""

    spec: str
    n: int
    seed: int = 0
    demonstrator: str = ""
    views: tuple[str, ...] = ()
    image_size: int = 84
    successful_only: bool = True

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ConfigError(f"a demo request needs n >= 1, got n={self.n}")
        object.__setattr__(self, "views", tuple(self.views))

    def recipe(self) -> str:
        from irlbench.tasks import demonstrator_code, task_code

        d = {**asdict(self), "code": DEMO_CODE_VERSION, "format": FORMAT_VERSION}
        if task_code(self.spec) != 1:
            d["task_code"] = task_code(self.spec)
        if demonstrator_code(self.spec, self.demonstrator) != 1:
            d["demonstrator_code"] = demonstrator_code(self.spec, self.demonstrator)
        return content_hash(d)

    def command(self) -> str:
        return f"irlbench demos {self.spec} --n {self.n} --seed {self.seed}" + (
            f" --demonstrator {self.demonstrator}" if self.demonstrator else "")


@dataclass(frozen=True)
class DemoSelection:
    """Which demos a reward is learned from: the first ``n`` of a cached set of ``pool`` demos per spec.

    Demo-count ablations share one generated pool per spec and take nested prefixes of it.
    """

    specs: tuple[str, ...]
    demonstrator: str
    n: int
    seed: int = 0
    views: tuple[str, ...] = ()
    image_size: int = 84
    pool: int = 0
    """Size of the generated set per spec (0: ``n``)."""
    boxes: str = "oracle"
    """``BOX_SOURCES``: ``oracle`` (the demos' boxes as recorded: built like the robot's) or ``detector``
    (:mod:`irlbench.tasks.detector`: the whole hand, with a detector's errors; non-robot demonstrators only)."""
    detector: tuple[tuple[str, Any], ...] = ()
    """The detector noise's fields that differ from :class:`~irlbench.tasks.detector.DetectorNoise`'s defaults."""
    subset_seed: int | None = None
    """None: the first ``n`` of each pool (nested prefixes, one subset for every RL seed). An integer: the first
    ``n`` of the pool in an order drawn from it (:meth:`order`), so each seed's fit has its own subset (nested
    across demo counts for the same seed)."""

    def __post_init__(self) -> None:
        from irlbench.tasks.detector import BOX_SOURCES, DetectorNoise

        if self.boxes not in BOX_SOURCES:
            raise UnknownNameError("demo box source (demos.boxes)", self.boxes, BOX_SOURCES)
        if self.detector and self.boxes != "detector":
            raise ConfigError(f"detector noise settings {dict(self.detector)} are for boxes = 'detector', "
                              f"not {self.boxes!r}")
        object.__setattr__(self, "detector", DetectorNoise.of(self.detector).overrides())
        s = self.subset_seed
        if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 0):
            raise ConfigError(f"a demo selection's subset_seed must be None or an integer >= 0, got {s!r}")

    def content(self) -> dict:
        """What identifies the selection in run ids and fit keys (oracle boxes as before box sources existed)."""
        d = asdict(self)
        if self.boxes == "oracle":
            del d["boxes"], d["detector"]
        else:
            d["detector"] = [list(kv) for kv in self.detector]
        if self.subset_seed is None:
            del d["subset_seed"]
        from irlbench.tasks import demonstrator_code, task_code

        codes = {spec: task_code(spec) for spec in self.specs if task_code(spec) != 1}
        if codes:  # a family's new code is another selection (its fits are refitted); version 1: as before
            d["task_code"] = codes
        made_by = {spec: demonstrator_code(spec, self.demonstrator) for spec in self.specs}
        made_by = {spec: c for spec, c in made_by.items() if c != 1}
        if made_by:  # so is a demonstrator's new code
            d["demonstrator_code"] = made_by
        return d

    def order(self, pool: int) -> np.ndarray:
        """The order the selection takes a pool of ``pool`` demos in: 0, 1, ... or a permutation by ``subset_seed``."""
        if self.subset_seed is None:
            return np.arange(pool)
        return np.random.default_rng([int(self.subset_seed), 0x737562]).permutation(pool)

    def requests(self) -> list[DemoRequest]:
        """One request per spec: the pool each spec's demos are the first ``n`` of."""
        return [DemoRequest(spec=s, n=self.pool or self.n, seed=self.seed, demonstrator=self.demonstrator,
                            views=self.views, image_size=self.image_size) for s in self.specs]

    def load(self, root: Path) -> DemoSet:
        """The selected demos, each spec's pool generated once into ``root`` (a demo cache folder); with
        ``detector`` boxes, each episode's boxes are its detector boxes with their seeded errors."""
        pools = [load_or_collect(req, root) for req in self.requests()]
        if self.subset_seed is None:
            demos = DemoSet.concat([pool.take(self.n) for pool in pools])
        else:
            if self.n > min(len(p) for p in pools):
                raise ConfigError(f"cannot take {self.n} demos from a pool of {min(len(p) for p in pools)}")
            demos = DemoSet.concat([pool.subset(self.order(len(pool))[:self.n]) for pool in pools])
        from irlbench.tasks.detector import with_boxes

        return with_boxes(demos, self.boxes, self.detector)

    @classmethod
    def from_json(cls, d: dict) -> DemoSelection:
        d = {**d, "specs": tuple(d["specs"]), "views": tuple(d["views"])}
        if "detector" in d:
            d["detector"] = tuple((k, v) for k, v in d["detector"])
        return cls(**d)


class DemoSet(Sequence[Trajectory]):
    """An ordered, content-addressed collection of trajectories."""

    def __init__(self, trajectories: Sequence[Trajectory], request: DemoRequest | None = None,
                 attempts: int | None = None):
        if not trajectories:
            raise ConfigError("a DemoSet needs at least one trajectory")
        self.trajectories = list(trajectories)
        self.request = request
        self.attempts = attempts if attempts is not None else len(self.trajectories)
        self._hashes: list[str] | None = None

    def __len__(self) -> int:
        return len(self.trajectories)

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return DemoSet(self.trajectories[i], self.request)
        return self.trajectories[i]

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self.trajectories)

    def hashes(self) -> list[str]:
        if self._hashes is None:
            self._hashes = [t.content_hash() for t in self.trajectories]
        return self._hashes

    @property
    def key(self) -> str:
        """Content key: the same episodes in the same order give the same key."""
        return content_hash(self.hashes())

    @property
    def success_rate(self) -> float:
        """Fraction of attempted episodes that succeeded (attempts include discarded failures)."""
        return sum(t.success for t in self.trajectories) / max(self.attempts, 1)

    def subset(self, indices: Sequence[int] | np.ndarray) -> DemoSet:
        """The episodes at ``indices``, in that order (``take(n)`` is ``subset(range(n))``)."""
        idx = [int(i) for i in indices]
        if not idx or min(idx) < 0 or max(idx) >= len(self):
            raise ConfigError(f"cannot select demos {idx[:5]}... from a set of {len(self)}")
        return DemoSet([self.trajectories[i] for i in idx], self.request, attempts=None)

    def take(self, n: int) -> DemoSet:
        """The first ``n`` episodes (demo-count ablations use nested subsets)."""
        if not 1 <= n <= len(self):
            raise ConfigError(f"cannot take {n} demos from a set of {len(self)}")
        return DemoSet(self.trajectories[:n], self.request, attempts=None)

    def split(self, holdout: int) -> tuple[DemoSet, DemoSet]:
        """(train, held-out): the last ``holdout`` episodes are held out."""
        if not 0 < holdout < len(self):
            raise ConfigError(f"holdout must be in (0, {len(self)}), got {holdout}")
        return DemoSet(self.trajectories[:-holdout], self.request), DemoSet(self.trajectories[-holdout:], self.request)

    @staticmethod
    def concat(sets: Sequence[DemoSet]) -> DemoSet:
        return DemoSet([t for s in sets for t in s])

    # --- storage -------------------------------------------------------------------------------

    def save(self, folder: Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        files = []
        for i, traj in enumerate(self.trajectories):
            name = f"episode_{i:05d}.npz"
            traj.save(folder / name)
            files.append(name)
        manifest = {
            "format": FORMAT_VERSION,
            "key": self.key,
            "request": asdict(self.request) if self.request else None,
            "attempts": self.attempts,
            "episodes": [{"file": f, "sha256": h, "length": len(t), "success": t.success}
                         for f, h, t in zip(files, self.hashes(), self.trajectories)],
        }
        tmp = folder / "manifest.json.tmp"
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, folder / "manifest.json")  # the manifest last: a set without one is incomplete
        return folder

    @classmethod
    def load(cls, folder: Path, *, verify: bool = True) -> DemoSet:
        folder = Path(folder)
        mpath = folder / "manifest.json"
        try:
            manifest = json.loads(mpath.read_text())
            request = DemoRequest(**manifest["request"]) if manifest.get("request") else None
            episodes = manifest["episodes"]
        except FileNotFoundError as e:
            raise CorruptFileError(f"no demo set at {folder} (manifest.json missing)") from e
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise CorruptFileError(f"demo manifest {mpath} is corrupt ({e}); delete {folder} and regenerate") from e
        hint = f"Delete {folder} and regenerate it" + (f" with `{request.command()}`." if request else ".")
        trajs = [Trajectory.load(folder / ep["file"], regenerate_hint=hint) for ep in episodes]
        out = cls(trajs, request, attempts=manifest.get("attempts"))
        if verify:
            for ep, h in zip(episodes, out.hashes()):
                if ep["sha256"] != h:
                    raise CorruptFileError(f"demo file {folder / ep['file']} does not match its manifest hash. {hint}")
        return out


def collect_demos(request: DemoRequest, *, progress: Callable[[int, int], None] | None = None,
                  max_attempts_factor: int = 3) -> DemoSet:
    """Roll out the request's demonstrator; keep successful episodes if ``successful_only``.

    Episode seeds are ``seed, seed + 1, ...``; failures are skipped (and counted in ``attempts``),
    as the paper keeps only successful demonstrations.
    """
    from irlbench.tasks import get_task

    task = get_task(request.spec)
    spec = task.resolve(request.spec)
    demonstrator = task.check_demonstrator(request.demonstrator)
    views = task.check_views(request.views)
    trajs: list[Trajectory] = []
    attempts = 0
    while len(trajs) < request.n:
        if attempts >= max_attempts_factor * request.n:
            raise ConfigError(
                f"{demonstrator} demonstrator on {spec} succeeded in only {len(trajs)} of {attempts} episodes; "
                f"cannot collect {request.n} successful demos")
        traj = task.record_demo(spec, demonstrator, request.seed + attempts, views=views, image_size=request.image_size)
        attempts += 1
        if traj.success or not request.successful_only:
            trajs.append(traj)
            if progress:
                progress(len(trajs), request.n)
    return DemoSet(trajs, request, attempts=attempts)


def load_or_collect(request: DemoRequest, root: Path, **kwargs) -> DemoSet:
    """The cached demo set for ``request`` under ``root``, generating it if absent."""
    folder = Path(root) / request.recipe()
    if (folder / "manifest.json").exists():
        return DemoSet.load(folder)
    demos = collect_demos(request, **kwargs)
    tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    demos.save(tmp)
    try:
        os.replace(tmp, folder)  # atomic: a concurrent writer of the same recipe made the same bytes
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return demos
