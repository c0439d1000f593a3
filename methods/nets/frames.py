"""Frames for the vision methods: checks, view selection, resizing, and video-consistent augmentation.

Demo and RL frames arrive as ``(B, V, H, W, 3) uint8`` (``ObsBatch.frames``, ``Trajectory.frames``:
V camera views, channels last, rows top-down). A vision method reads one view at its own square
resolution (112 px in the paper profile, spec §2.1; smaller for CPU profiles), as floats in
[0, 1] with no mean/std normalisation (§2.1), channels first for torch.

Training augmentation follows spec §2.4: random resized crop, colour jitter, grayscale, Gaussian
blur, **sampled once per video and applied to every frame of it** (the reference replays one
albumentations transform over the clip). Written with torch alone (torchvision does not import
here). Evaluation and RL use a plain global resize.

Deviations from the reference, on purpose:

1. Resizing is antialiased bilinear (``F.interpolate(..., antialias=True)``); the reference resizes
   RL-time renders with cv2 bicubic. The same resize is used at training, evaluation and RL time.
2. The blur kernel (13 px, σ ∈ [1, 2]) is in pixels of the *output* resolution, and is shortened to
   ``2·size − 1`` on images smaller than 7 px, where a 13-px reflect padding does not fit.
3. The crop falls back to the largest centred crop of the allowed aspect ratio after 10 failed
   draws (the usual RandomResizedCrop rule, written from its description).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, ShapeError

AUGMENTATIONS = ("random_resized_crop", "color_jitter", "grayscale", "gaussian_blur")
"""The training augmentations of spec §2.4, in the order they are applied."""

# §2.4 parameters (XIRL's values; the crop scale is a method config field since GraphIRL's copy differs).
CROP_RATIO = (3 / 4, 4 / 3)
JITTER = (0.4, 0.4, 0.1, 0.1)
"""Colour jitter strengths: brightness, contrast, saturation, hue."""
JITTER_P = 0.8
GRAYSCALE_P = 0.2
BLUR_KERNEL = 13
BLUR_SIGMA = (1.0, 2.0)
BLUR_P = 0.2
_CROP_TRIES = 10

# ITU-R 601 luma weights, as every grayscale conversion of this kind uses.
_LUMA = (0.299, 0.587, 0.114)


# --- checks -------------------------------------------------------------------------------------


def check_frames(frames: np.ndarray | torch.Tensor, method: str, *, num_views: int | None = None,
                 height_width: Sequence[int] | None = None) -> None:
    """Raise ShapeError unless ``frames`` is ``(B, V, H, W, 3) uint8`` (with V and H×W as given).

    Args:
        frames: the observation frames.
        method: the method's name, for the message.
        num_views: the number of views the model was fitted on, if it must match.
        height_width: the frame size (H, W) the model was fitted on, if it must match.

    Raises:
        ShapeError: wrong rank, channels first, not RGB, not uint8, or another view count or size.
    """
    shape = tuple(frames.shape)
    if len(shape) == 4 and shape[-1] == 3:
        raise ShapeError(f"{method} needs frames (B, V, H, W, 3) with a view axis, got {shape}; "
                         "for one view pass frames[:, None]")
    if len(shape) != 5:
        raise ShapeError(f"{method} needs frames of shape (B, V, H, W, 3) uint8, got {shape}")
    if shape[-1] != 3:
        if shape[2] == 3:
            raise ShapeError(f"{method} got frames of shape {shape}, which look channels-first (B, V, 3, H, W); "
                             "frames must be channels-last (B, V, H, W, 3): use frames.transpose(0, 1, 3, 4, 2)")
        hint = "; drop the alpha channel: frames[..., :3]" if shape[-1] == 4 else ""
        raise ShapeError(f"{method} needs RGB frames (B, V, H, W, 3), got {shape[-1]} channels in {shape}{hint}")
    dtype = frames.dtype
    if dtype not in (np.uint8, torch.uint8):
        raise ShapeError(f"{method} needs uint8 frames with values 0-255, got dtype {dtype}; "
                         "convert with (frames * 255).round().astype(np.uint8) if they are floats in [0, 1]")
    if num_views is not None and shape[1] != num_views:
        raise ShapeError(f"{method} was fitted on frames with {num_views} view(s), got {shape[1]} in {shape}; "
                         "render the same views as the demos (the demo selection's views)")
    if height_width is not None and tuple(shape[2:4]) != tuple(height_width):
        h, w = height_width
        raise ShapeError(f"{method} was fitted on {h}x{w} frames, got {shape[2]}x{shape[3]} in {shape}; "
                         f"render at the demos' image size ({h}), which the model resizes to its own resolution")


def demo_videos(demos: DemoSet, view: int, method: str) -> tuple[list[np.ndarray], dict]:
    """One view of every demo, as a list of ``(L, H, W, 3) uint8`` videos, and facts for the model's meta.

    Args:
        demos: the demos; every one must have the same views at the same size.
        view: index into the demos' camera views.
        method: the method's name, for messages.

    Returns:
        ``(videos, meta)``: meta holds ``num_views``, ``input_hw`` and, when the demos know their
        request, ``view_name``.

    Raises:
        ShapeError: no frames, the view index out of range, or demos of different sizes.
    """
    first = demos[0].frames
    check_frames(first, method)
    num_views, hw = first.shape[1], first.shape[2:4]
    names = tuple(demos.request.views) if demos.request is not None else ()
    if not 0 <= view < num_views:
        known = f" ({', '.join(names)})" if names else ""
        raise ShapeError(f"{method} reads view {view}, but the demos have {num_views} view(s){known}; "
                         f"set view to 0..{num_views - 1} or add the camera to the demos' views")
    for traj in demos:
        check_frames(traj.frames, method, num_views=num_views, height_width=hw)
    meta = {"num_views": int(num_views), "input_hw": [int(hw[0]), int(hw[1])]}
    if len(names) == num_views:
        meta["view_name"] = names[view]
    return [traj.frames[:, view] for traj in demos], meta


# --- conversion and resizing --------------------------------------------------------------------


def to_float(frames: np.ndarray | torch.Tensor, device: torch.device | str = "cpu") -> torch.Tensor:
    """``(..., H, W, 3) uint8`` → ``(..., 3, H, W) float32`` in [0, 1]."""
    x = torch.as_tensor(np.ascontiguousarray(frames) if isinstance(frames, np.ndarray) else frames, device=device)
    return x.movedim(-1, -3).to(torch.float32).div_(255.0)


def resize(x: torch.Tensor, size: int) -> torch.Tensor:
    """``(N, 3, H, W)`` → ``(N, 3, size, size)``, antialiased bilinear; a no-op at that size already."""
    if tuple(x.shape[-2:]) == (size, size):
        return x
    return F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)


def frames_to_input(frames: np.ndarray, view: int, size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """Evaluation preprocessing: ``(B, V, H, W, 3) uint8`` → view ``view`` as ``(B, 3, size, size)`` float."""
    return resize(to_float(frames[:, view], device), size)


# --- video-consistent augmentation (§2.4) ------------------------------------------------------


@dataclass(frozen=True)
class VideoAugmentation:
    """One draw of the §2.4 augmentations, applied identically to every frame of one video.

    Attributes:
        crop: (top, left, height, width) in input pixels, or None for the whole frame.
        jitter: (brightness, contrast, saturation, hue) factors, or None for no colour jitter.
        jitter_order: the order the four jitter operations run in (indices into ``jitter``).
        grayscale: convert to gray (kept as 3 channels).
        blur_sigma: Gaussian blur σ in output pixels, or None for no blur.
    """

    crop: tuple[int, int, int, int] | None = None
    jitter: tuple[float, float, float, float] | None = None
    jitter_order: tuple[int, ...] = (0, 1, 2, 3)
    grayscale: bool = False
    blur_sigma: float | None = None


def check_augmentations(names: Sequence[str], crop_scale: Sequence[float], method: str) -> None:
    """Raise ConfigError for an unknown augmentation name or a crop scale outside (0, 1]."""
    unknown = [n for n in names if n not in AUGMENTATIONS]
    if unknown:
        raise ConfigError(f"unknown {method} augmentation {unknown[0]!r}; known: {', '.join(AUGMENTATIONS)}")
    if len(crop_scale) != 2 or not 0 < crop_scale[0] <= crop_scale[1] <= 1:
        raise ConfigError(f"{method} crop_scale must be (low, high) with 0 < low <= high <= 1, got {crop_scale}")


def sample_augmentation(rng: np.random.Generator, height: int, width: int,
                        names: Sequence[str] = AUGMENTATIONS,
                        crop_scale: Sequence[float] = (0.8, 1.0)) -> VideoAugmentation:
    """Draw one augmentation for a video of ``height`` × ``width`` frames (§2.4).

    Args:
        rng: the only source of randomness.
        height, width: the input frame size.
        names: which of ``AUGMENTATIONS`` are on.
        crop_scale: the crop's area as a fraction of the frame, (low, high).
    """
    crop = None
    if "random_resized_crop" in names:
        crop = _sample_crop(rng, height, width, crop_scale)
    jitter, order = None, (0, 1, 2, 3)
    if "color_jitter" in names and rng.random() < JITTER_P:
        b, c, s, h = JITTER
        jitter = (float(rng.uniform(1 - b, 1 + b)), float(rng.uniform(1 - c, 1 + c)),
                  float(rng.uniform(1 - s, 1 + s)), float(rng.uniform(-h, h)))
        order = tuple(int(i) for i in rng.permutation(4))
    gray = "grayscale" in names and bool(rng.random() < GRAYSCALE_P)
    sigma = None
    if "gaussian_blur" in names and rng.random() < BLUR_P:
        sigma = float(rng.uniform(*BLUR_SIGMA))
    return VideoAugmentation(crop=crop, jitter=jitter, jitter_order=order, grayscale=gray, blur_sigma=sigma)


def _sample_crop(rng: np.random.Generator, height: int, width: int,
                 scale: Sequence[float]) -> tuple[int, int, int, int]:
    """A crop box of area ``scale`` × the frame and aspect ratio in ``CROP_RATIO`` (log-uniform)."""
    area = height * width
    log_ratio = (math.log(CROP_RATIO[0]), math.log(CROP_RATIO[1]))
    for _ in range(_CROP_TRIES):
        target = area * rng.uniform(*scale)
        ratio = math.exp(rng.uniform(*log_ratio))
        w = int(round(math.sqrt(target * ratio)))
        h = int(round(math.sqrt(target / ratio)))
        if 0 < w <= width and 0 < h <= height:
            top = int(rng.integers(0, height - h + 1))
            left = int(rng.integers(0, width - w + 1))
            return top, left, h, w
    # Fallback: the largest centred crop whose aspect ratio is within the allowed range.
    in_ratio = width / height
    if in_ratio < CROP_RATIO[0]:
        w, h = width, int(round(width / CROP_RATIO[0]))
    elif in_ratio > CROP_RATIO[1]:
        h, w = height, int(round(height * CROP_RATIO[1]))
    else:
        w, h = width, height
    return (height - h) // 2, (width - w) // 2, h, w


def apply_augmentation(video: torch.Tensor, aug: VideoAugmentation, size: int) -> torch.Tensor:
    """Crop and resize, then jitter, gray and blur every frame of a video the same way.

    Args:
        video: (T, 3, H, W) float in [0, 1].
        aug: one draw of :func:`sample_augmentation`.
        size: output side in pixels.

    Returns:
        (T, 3, size, size) float in [0, 1].
    """
    x = video
    if aug.crop is not None:
        top, left, h, w = aug.crop
        x = x[..., top:top + h, left:left + w]
    x = resize(x, size)
    if aug.jitter is not None:
        ops = (adjust_brightness, adjust_contrast, adjust_saturation, adjust_hue)
        for i in aug.jitter_order:
            x = ops[i](x, aug.jitter[i])
    if aug.grayscale:
        x = grayscale(x).expand_as(x)
    if aug.blur_sigma is not None:
        x = gaussian_blur(x, BLUR_KERNEL, aug.blur_sigma)
    return x.contiguous()


def video_batch(videos: Sequence[np.ndarray], idxs: Sequence[np.ndarray], size: int,
                rng: np.random.Generator | None = None, names: Sequence[str] = AUGMENTATIONS,
                crop_scale: Sequence[float] = (0.8, 1.0), device: torch.device | str = "cpu") -> torch.Tensor:
    """A training batch: sampled frames of each video, augmented per video (or only resized).

    Args:
        videos: B videos, each (L_b, H, W, 3) uint8.
        idxs: B arrays of T frame indices (a sampler's output).
        size: the method's resolution.
        rng: source of the augmentations; None (or no ``names``) means resize only.
        names, crop_scale: see :func:`sample_augmentation`.

    Returns:
        (B, T, 3, size, size) float32 in [0, 1].
    """
    clips = []
    for video, idx in zip(videos, idxs):
        x = to_float(video[np.asarray(idx)], device)  # (T, 3, H, W)
        if rng is not None and names:
            x = apply_augmentation(x, sample_augmentation(rng, x.shape[-2], x.shape[-1], names, crop_scale), size)
        else:
            x = resize(x, size)
        clips.append(x)
    return torch.stack(clips)


# --- the colour operations (each on (..., 3, H, W) floats in [0, 1]) ----------------------------


def grayscale(x: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) → (..., 1, H, W) luma."""
    r, g, b = x.unbind(-3)
    return (_LUMA[0] * r + _LUMA[1] * g + _LUMA[2] * b).unsqueeze(-3)


def _blend(x: torch.Tensor, other: torch.Tensor, factor: float) -> torch.Tensor:
    return (factor * x + (1.0 - factor) * other).clamp(0.0, 1.0)


def adjust_brightness(x: torch.Tensor, factor: float) -> torch.Tensor:
    """Scale intensities by ``factor`` (blend with black)."""
    return (x * factor).clamp(0.0, 1.0)


def adjust_contrast(x: torch.Tensor, factor: float) -> torch.Tensor:
    """Blend each frame with its mean gray level."""
    mean = grayscale(x).mean(dim=(-3, -2, -1), keepdim=True)
    return _blend(x, mean, factor)


def adjust_saturation(x: torch.Tensor, factor: float) -> torch.Tensor:
    """Blend with the frame's own grayscale."""
    return _blend(x, grayscale(x), factor)


def adjust_hue(x: torch.Tensor, shift: float) -> torch.Tensor:
    """Rotate the hue by ``shift`` turns (in [-0.5, 0.5]) through HSV."""
    if shift == 0:
        return x
    h, s, v = _rgb_to_hsv(x)
    return _hsv_to_rgb(torch.remainder(h + shift, 1.0), s, v)


def _rgb_to_hsv(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r, g, b = x.unbind(-3)
    maxc, _ = x.max(dim=-3)
    minc, _ = x.min(dim=-3)
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp_min(1e-12), torch.zeros_like(maxc))
    d = delta.clamp_min(1e-12)
    rc, gc, bc = (maxc - r) / d, (maxc - g) / d, (maxc - b) / d
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, torch.remainder(h / 6.0, 1.0), torch.zeros_like(h))
    return h, s, maxc


def _hsv_to_rgb(h: torch.Tensor, s: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    # Channel c = v − v·s·clamp(min(k, 4 − k), 0, 1) with k = (n + 6h) mod 6 and n = 5, 3, 1 for r, g, b:
    # the usual six-sector HSV formula in closed form (one expression instead of six cases).
    n = torch.tensor([5.0, 3.0, 1.0], dtype=h.dtype, device=h.device).view(3, 1, 1)
    k = torch.remainder(n + 6.0 * h.unsqueeze(-3), 6.0)
    ramp = torch.minimum(k, 4.0 - k).clamp(0.0, 1.0)
    return v.unsqueeze(-3) * (1.0 - s.unsqueeze(-3) * ramp)


def gaussian_blur(x: torch.Tensor, kernel: int, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur with reflect padding; ``kernel`` is shortened on tiny images."""
    size = min(x.shape[-2:])
    kernel = min(kernel, 2 * size - 1)
    if kernel % 2 == 0:
        kernel -= 1
    if kernel < 3:
        return x
    half = kernel // 2
    t = torch.arange(kernel, dtype=x.dtype, device=x.device) - half
    w = torch.exp(-0.5 * (t / sigma) ** 2)
    w = w / w.sum()
    lead = x.shape[:-3]
    y = x.reshape(-1, 3, *x.shape[-2:])
    y = F.pad(y, (half, half, half, half), mode="reflect")
    y = F.conv2d(y, w.view(1, 1, 1, -1).expand(3, 1, 1, kernel), groups=3)
    y = F.conv2d(y, w.view(1, 1, -1, 1).expand(3, 1, kernel, 1), groups=3)
    return y.reshape(*lead, 3, *x.shape[-2:])
