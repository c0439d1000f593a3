"""Frame samplers: which frame indices of a video a training step looks at (spec §2.3).

Each sampler is a small class with one method, ``sample(length, rng) -> (T,) int64``, that
returns **sorted** indices into a video of ``length`` frames. Randomness comes only from the
``np.random.Generator`` passed in (style guide "Applied to irlbench" 11): a sampler holds no RNG
state, so the same generator state always gives the same indices.

Samplers by name (``make_sampler``): ``uniform``, ``all``, ``window``, ``variable_strided``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from irlbench.tasks.errors import ConfigError, ShapeError, UnknownNameError


class FrameSampler(ABC):
    """Picks sorted frame indices from one video.

    Attributes:
        name: the sampler's registered name.
        num_frames: how many indices ``sample`` returns (``AllSampler``: as many as the video has).
    """

    name: ClassVar[str]
    min_frames: ClassVar[int] = 1
    """The fewest frames per video this sampler can be asked for."""

    def __init__(self, num_frames: int):
        if not isinstance(num_frames, int | np.integer) or num_frames < self.min_frames:
            raise ConfigError(f"the {self.name!r} frame sampler needs num_frames >= {self.min_frames}, "
                              f"got {num_frames!r}; raise the method's num_frames")
        self.num_frames = int(num_frames)

    def sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        """Sorted frame indices into a video of ``length`` frames.

        Args:
            length: the video's number of frames, L >= 1.
            rng: the only source of randomness.

        Returns:
            (T,) int64, sorted, each in [0, L).

        Raises:
            ShapeError: the video has no frames, or too few for this sampler.
        """
        if length < 1:
            raise ShapeError(f"cannot sample frames from a video of {length} frames")
        idxs = self._sample(int(length), rng)
        assert idxs.ndim == 1 and (idxs[:-1] <= idxs[1:]).all() and 0 <= idxs[0] and idxs[-1] < length
        return idxs

    @abstractmethod
    def _sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        """The sampler's rule; ``length`` is already checked to be >= 1."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_frames={self.num_frames})"


class UniformSampler(FrameSampler):
    """A random sorted subset of ``num_frames`` distinct frames from ``[offset, L)``.

    Short videos (a deliberate difference from the reference, which falls back to ``0 … T-1``
    and so indexes past the end of a video shorter than T):

    * if ``L - offset < T`` the offset is dropped and frames come from the whole video;
    * if ``L < T`` every frame is taken once and the ``T - L`` missing indices are extra copies
      of frames drawn uniformly with replacement, so the result still has length T, is sorted,
      and contains the first and the last frame. Repeated indices are adjacent.
    """

    name = "uniform"

    def __init__(self, num_frames: int, offset: int = 0):
        super().__init__(num_frames)
        if offset < 0:
            raise ConfigError(f"the uniform sampler's offset must be >= 0, got {offset}")
        self.offset = int(offset)

    def _sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        T = self.num_frames
        start = self.offset if length - self.offset >= T else 0
        if length - start >= T:
            idxs = rng.choice(np.arange(start, length), size=T, replace=False)
        else:  # L < T: all frames once, plus T - L repeats
            idxs = np.concatenate([np.arange(length), rng.integers(0, length, size=T - length)])
        return np.sort(idxs).astype(np.int64)


class AllSampler(FrameSampler):
    """Every ``stride``-th frame, from frame 0 (downstream: goal embedding and evaluation, §1.3)."""

    name = "all"

    def __init__(self, num_frames: int | None = None, stride: int = 1):
        # num_frames is accepted so every sampler builds from the same arguments; it is unused.
        if stride < 1:
            raise ConfigError(f"the 'all' sampler's stride must be >= 1, got {stride}")
        self.num_frames = 0
        self.stride = int(stride)

    def _sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        return np.arange(0, length, self.stride, dtype=np.int64)

    def __repr__(self) -> str:
        return f"AllSampler(stride={self.stride})"


class WindowSampler(FrameSampler):
    """A random contiguous window of ``num_frames`` frames.

    A video shorter than the window is an error (a window cannot repeat frames and stay a window).
    """

    name = "window"

    def _sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        T = self.num_frames
        if length < T:
            raise ShapeError(f"the window sampler needs videos of at least {T} frames, got one of {length}; "
                             "use fewer frames or the 'uniform' sampler, which repeats frames of short videos")
        start = int(rng.integers(0, length - T + 1))
        return np.arange(start, start + T, dtype=np.int64)


class VariableStridedSampler(FrameSampler):
    """``num_frames`` frames evenly spread over the video: index ``round(k·L/T)``, k = 0 … T-1.

    Deterministic (the generator is not used). For ``L < T`` indices repeat; they are clipped to
    ``L - 1`` since rounding can reach L when L/T < 1/2.
    """

    name = "variable_strided"

    def _sample(self, length: int, rng: np.random.Generator) -> np.ndarray:
        k = np.arange(self.num_frames)
        return np.minimum(np.round(k * length / self.num_frames), length - 1).astype(np.int64)


SAMPLERS: dict[str, type[FrameSampler]] = {
    cls.name: cls for cls in (UniformSampler, AllSampler, WindowSampler, VariableStridedSampler)
}


def make_sampler(name: str, num_frames: int, **kwargs: int) -> FrameSampler:
    """A sampler by name, e.g. ``make_sampler("uniform", 90)``.

    Raises:
        UnknownNameError: ``name`` is not one of ``SAMPLERS``.
        ConfigError: ``num_frames`` (or another argument) is out of range.
    """
    if name not in SAMPLERS:
        raise UnknownNameError("frame sampler", name, SAMPLERS)
    return SAMPLERS[name](num_frames, **kwargs)


def sample_videos(lengths: list[int], batch_size: int, sampler: FrameSampler,
                  rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    """A training batch: ``batch_size`` video indices (distinct when there are enough videos) and each one's
    sorted frame indices from ``sampler``."""
    picks = rng.choice(len(lengths), size=batch_size, replace=len(lengths) < batch_size)
    return picks, [sampler.sample(lengths[v], rng) for v in picks]
