"""Frame preprocessing and the video-consistent augmentations (spec §2.4), torch only."""

from __future__ import annotations

import colorsys
import re

import numpy as np
import pytest
import torch

from irlbench.methods.nets import frames as fr
from irlbench.tasks.errors import ConfigError, ShapeError
from tests.methods.test_conformance import video_demos


def test_check_frames_accepts_the_contract_shape():
    fr.check_frames(np.zeros((2, 1, 8, 8, 3), np.uint8), "xirl", num_views=1, height_width=(8, 8))


@pytest.mark.parametrize("frames, message", [
    (np.zeros((2, 1, 3, 8, 8), np.uint8), "look channels-first (B, V, 3, H, W); frames must be channels-last"),
    (np.zeros((2, 8, 8, 3), np.uint8), "with a view axis, got (2, 8, 8, 3); for one view pass frames[:, None]"),
    (np.zeros((2, 1, 8, 8, 4), np.uint8), "drop the alpha channel"),
    (np.zeros((2, 1, 8, 8, 3), np.float32), "needs uint8 frames with values 0-255, got dtype float32"),
    (np.zeros((2, 1, 16, 16, 3), np.uint8), "was fitted on 8x8 frames, got 16x16"),
    (np.zeros((2, 2, 8, 8, 3), np.uint8), "was fitted on frames with 1 view(s), got 2"),
])
def test_check_frames_names_the_mismatch(frames, message):
    with pytest.raises(ShapeError, match=re.escape(message)):
        fr.check_frames(frames, "xirl", num_views=1, height_width=(8, 8))


def test_to_float_and_resize():
    frames = np.random.default_rng(0).integers(0, 256, (3, 2, 20, 20, 3), dtype=np.uint8)
    x = fr.frames_to_input(frames, view=1, size=8)
    assert x.shape == (3, 3, 8, 8) and x.dtype == torch.float32
    assert 0.0 <= x.min() and x.max() <= 1.0
    same = fr.frames_to_input(frames, view=1, size=20)  # at its own size: no resampling
    assert torch.equal(same, torch.from_numpy(frames[:, 1]).permute(0, 3, 1, 2).float() / 255)


def test_demo_videos_selects_a_view_and_rejects_a_missing_one():
    demos = video_demos(3)
    videos, meta = fr.demo_videos(demos, 0, "xirl")
    assert len(videos) == 3 and videos[0].shape == (len(demos[0]), 16, 16, 3)
    assert meta == {"num_views": 1, "input_hw": [16, 16]}
    with pytest.raises(ShapeError, match=re.escape("xirl reads view 1, but the demos have 1 view(s)")):
        fr.demo_videos(demos, 1, "xirl")


def test_the_same_draw_is_applied_to_every_frame():
    """Video consistency: augmenting a clip equals augmenting each of its frames with the same draw."""
    rng = np.random.default_rng(0)
    video = torch.rand(5, 3, 24, 24)
    for _ in range(20):
        aug = fr.sample_augmentation(rng, 24, 24)
        whole = fr.apply_augmentation(video, aug, 16)
        one_by_one = torch.cat([fr.apply_augmentation(video[t:t + 1], aug, 16) for t in range(5)])
        assert whole.shape == (5, 3, 16, 16)
        assert torch.allclose(whole, one_by_one, atol=1e-6)
        assert 0.0 <= whole.min() and whole.max() <= 1.0


def test_draws_cover_the_reference_probabilities_and_ranges():
    rng = np.random.default_rng(1)
    draws = [fr.sample_augmentation(rng, 100, 100, crop_scale=(0.8, 1.0)) for _ in range(2000)]
    jitter = np.mean([d.jitter is not None for d in draws])
    gray = np.mean([d.grayscale for d in draws])
    blur = np.mean([d.blur_sigma is not None for d in draws])
    assert abs(jitter - 0.8) < 0.04 and abs(gray - 0.2) < 0.04 and abs(blur - 0.2) < 0.04
    areas = np.array([d.crop[2] * d.crop[3] / 1e4 for d in draws])
    assert 0.78 <= areas.min() and areas.max() <= 1.0
    ratios = np.array([d.crop[3] / d.crop[2] for d in draws])
    assert 0.74 <= ratios.min() and ratios.max() <= 1.34
    b, c, s, h = np.array([d.jitter for d in draws if d.jitter]).T
    assert 0.6 <= b.min() and b.max() <= 1.4 and 0.9 <= s.min() and s.max() <= 1.1 and abs(h).max() <= 0.1
    sig = np.array([d.blur_sigma for d in draws if d.blur_sigma])
    assert 1.0 <= sig.min() and sig.max() <= 2.0
    assert fr.sample_augmentation(np.random.default_rng(5), 100, 100) == \
        fr.sample_augmentation(np.random.default_rng(5), 100, 100)  # the generator is the only randomness


def test_no_augmentation_names_means_a_plain_resize():
    aug = fr.sample_augmentation(np.random.default_rng(0), 10, 10, names=())
    assert aug == fr.VideoAugmentation()
    video = torch.rand(2, 3, 10, 10)
    assert torch.equal(fr.apply_augmentation(video, aug, 10), video)


def test_hue_rotation_matches_colorsys():
    x = torch.rand(1, 3, 4, 4)
    y = fr.adjust_hue(x, 0.3)
    for i in range(4):
        r, g, b = x[0, :, i, i].tolist()
        h, s, v = colorsys.rgb_to_hsv(r, g, b)
        assert np.allclose(colorsys.hsv_to_rgb((h + 0.3) % 1.0, s, v), y[0, :, i, i].tolist(), atol=1e-5)


def test_colour_operations():
    x = torch.rand(2, 3, 6, 6)
    assert torch.allclose(fr.adjust_brightness(x, 1.0), x)
    assert torch.allclose(fr.adjust_saturation(x, 1.0), x) and torch.allclose(fr.adjust_contrast(x, 1.0), x)
    gray = fr.adjust_saturation(x, 0.0)
    assert torch.allclose(gray[:, 0], gray[:, 1]) and torch.allclose(gray[:, 1], gray[:, 2])
    flat = fr.adjust_contrast(x, 0.0)
    assert torch.allclose(flat, flat.mean(dim=(-3, -2, -1), keepdim=True).expand_as(flat), atol=1e-6)


def test_blur_keeps_the_mean_and_smooths():
    x = torch.zeros(1, 3, 15, 15)
    x[..., 7, 7] = 1.0
    y = fr.gaussian_blur(x, 13, 1.5)
    assert y.shape == x.shape and y[..., 7, 7].max() < 0.2
    assert torch.allclose(y.sum(dim=(-2, -1)), x.sum(dim=(-2, -1)), atol=1e-4)
    tiny = fr.gaussian_blur(torch.rand(1, 3, 4, 4), 13, 1.5)  # the kernel shortens to fit
    assert tiny.shape == (1, 3, 4, 4)


def test_video_batch_shapes_and_determinism():
    videos, _ = fr.demo_videos(video_demos(2), 0, "xirl")
    idxs = [np.arange(0, 8), np.arange(2, 10)]
    a = fr.video_batch(videos, idxs, 12, np.random.default_rng(3))
    b = fr.video_batch(videos, idxs, 12, np.random.default_rng(3))
    plain = fr.video_batch(videos, idxs, 12, None)
    assert a.shape == (2, 8, 3, 12, 12) and torch.equal(a, b) and not torch.equal(a, plain)


def test_unknown_augmentation_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown xirl augmentation 'mixup'; known: random_resized_crop"):
        fr.check_augmentations(("mixup",), (0.8, 1.0), "xirl")
    with pytest.raises(ConfigError, match="crop_scale must be"):
        fr.check_augmentations((), (0.0, 1.0), "xirl")
