"""Frame samplers: shapes, sortedness, reproducibility from a seeded Generator, clear errors."""

from __future__ import annotations

import re

import numpy as np
import pytest

from irlbench.methods.nets.samplers import (
    SAMPLERS,
    AllSampler,
    UniformSampler,
    VariableStridedSampler,
    WindowSampler,
    make_sampler,
)
from irlbench.tasks.errors import ConfigError, ShapeError, UnknownNameError


def draws(sampler, length: int, seed: int, n: int = 5) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [sampler.sample(length, rng) for _ in range(n)]


@pytest.mark.parametrize("name", sorted(set(SAMPLERS) - {"all"}))
@pytest.mark.parametrize("length", [100, 12])
def test_sorted_indices_of_requested_length_within_video(name: str, length: int) -> None:
    sampler = make_sampler(name, 12)
    for idxs in draws(sampler, length, seed=1):
        assert idxs.shape == (12,) and idxs.dtype == np.int64
        assert (np.diff(idxs) >= 0).all()
        assert idxs.min() >= 0 and idxs.max() < length


@pytest.mark.parametrize("name", sorted(SAMPLERS))
def test_same_seed_same_indices(name: str) -> None:
    sampler = make_sampler(name, 10)
    a, b = draws(sampler, 80, seed=7), draws(sampler, 80, seed=7)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("name", ["uniform", "window"])
def test_different_seeds_different_indices(name: str) -> None:
    sampler = make_sampler(name, 10)
    assert not all(np.array_equal(x, y) for x, y in zip(draws(sampler, 200, 1), draws(sampler, 200, 2)))


def test_uniform_draws_distinct_frames_from_offset_and_covers_the_video() -> None:
    sampler = UniformSampler(10, offset=20)
    seen = np.zeros(100, bool)
    for idxs in draws(sampler, 100, seed=0, n=200):
        assert len(np.unique(idxs)) == 10 and idxs.min() >= 20
        seen[idxs] = True
    assert seen[20:].all() and not seen[:20].any()


def test_uniform_on_a_short_video_repeats_frames_and_keeps_every_frame() -> None:
    for idxs in draws(UniformSampler(12), 5, seed=0):
        assert idxs.shape == (12,) and (np.diff(idxs) >= 0).all()
        assert set(idxs.tolist()) == {0, 1, 2, 3, 4}
    # A video exactly as long as the request gives every frame once.
    assert np.array_equal(UniformSampler(8).sample(8, np.random.default_rng(0)), np.arange(8))
    # Too short for the offset: the offset is dropped rather than indexing past the end.
    assert UniformSampler(8, offset=5).sample(10, np.random.default_rng(0)).min() < 5


def test_all_sampler_every_stride_th_frame() -> None:
    rng = np.random.default_rng(0)
    assert np.array_equal(AllSampler().sample(7, rng), np.arange(7))
    assert np.array_equal(AllSampler(stride=3).sample(10, rng), [0, 3, 6, 9])


def test_window_is_contiguous_and_moves() -> None:
    starts = set()
    for idxs in draws(WindowSampler(6), 30, seed=0, n=50):
        assert np.array_equal(np.diff(idxs), np.ones(5))
        starts.add(int(idxs[0]))
    assert len(starts) > 5 and max(starts) <= 24


def test_variable_strided_spreads_evenly() -> None:
    rng = np.random.default_rng(0)
    assert np.array_equal(VariableStridedSampler(10).sample(100, rng), np.arange(0, 100, 10))
    short = VariableStridedSampler(10).sample(3, rng)
    assert short.shape == (10,) and short.max() == 2 and (np.diff(short) >= 0).all()


@pytest.mark.parametrize("cls", [UniformSampler, WindowSampler, VariableStridedSampler])
def test_frame_count_below_minimum_is_a_config_error(cls) -> None:
    with pytest.raises(ConfigError, match=re.escape(f"the {cls.name!r} frame sampler needs num_frames >= 1, got 0")):
        cls(0)


def test_bad_arguments_and_videos_are_clear_errors() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ShapeError, match="needs videos of at least 10 frames, got one of 4"):
        WindowSampler(10).sample(4, rng)
    with pytest.raises(ShapeError, match="video of 0 frames"):
        UniformSampler(3).sample(0, rng)
    with pytest.raises(ConfigError, match="offset must be >= 0"):
        UniformSampler(3, offset=-1)
    with pytest.raises(ConfigError, match="stride must be >= 1"):
        AllSampler(stride=0)
    with pytest.raises(UnknownNameError, match=re.escape("unknown frame sampler 'unifrom'; known: all, uniform, "
                                                         "variable_strided, window (did you mean 'uniform'?)")):
        make_sampler("unifrom", 10)
