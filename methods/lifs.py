"""LIFS: a reward from an image encoder trained to align time-matched frames, with a reconstruction aid.

Gupta et al., "Learning Invariant Feature Spaces to Transfer Skills with Reinforcement Learning",
ICLR 2017, arXiv:1703.02949 (https://arxiv.org/abs/1703.02949), in the form XIRL uses as a
baseline. Implemented from ``reference/methods_and_tasks_spec.md``:

* §3.2 — ``resnet18_linear_ae``: a ResNet-18 encoder with a Linear head to 32, plus a U-Net decoder
  (``irlbench.methods.nets.encoders.UNetDecoder``) that reconstructs the frame at ¼ resolution from the
  trunk's feature maps;
* §3.2 — 15 frames per video from the ``variable_strided`` sampler (frame k of every video sits at the
  same fraction k/15 of its length: time-normalised alignment), 4 videos per batch;
* embedding loss: D_ab = ‖e_a − e_b‖² / τ over all B·T frames of the batch, τ = 0.1, mask M_ab = 1 iff
  frames a and b have the same sampled position k (self-pairs included); loss = mean_a Σ_b M_ab D_ab,
  with no negative term;
* reconstruction loss: MSE between the reconstruction and the input frames bilinearly downsampled to
  its resolution, weight 1; total = embedding + reconstruction;
* §2.5 — goal embedding, distance scale and reward −scale·‖φ(I) − g‖₂ as XIRL and GraphIRL.

Defaults: Adam lr 1e-5, weight decay 1e-4, **8000** iterations, embedding 32 (§3.2).

Deviations from the reference, on purpose:

1. Random initialisation unless ``pretrained_weights`` names a local ResNet-18 file (as XIRL, deviation 1).
2. The saved reward model holds the encoder only: the decoder serves training and is dropped.
3. The decoder's channel counts are the spec's; how its first block's skip is wired is our reading of
   them (see ``UNetDecoder``). Upsampling goes to each skip's exact size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F

from irlbench.methods.base import LogFn, RewardLearner, fit_device
from irlbench.methods.nets.encoders import (
    VISION_BUDGETS,
    FrameEmbeddingModel,
    UNetDecoder,
    VisionConfig,
    cpu_preset,
    init_encoder,
    vision_presets,
)
from irlbench.methods.nets.frames import demo_videos, video_batch
from irlbench.methods.nets.optim import adam_step
from irlbench.methods.nets.samplers import make_sampler, sample_videos
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, ShapeError


@dataclass(frozen=True)
class LIFSConfig(VisionConfig):
    """LIFS hyperparameters; defaults are XIRL's LIFS baseline config (spec §3.2)."""

    method: ClassVar[str] = "lifs"

    num_frames: int = 15
    """Frames per video, evenly spread by the variable_strided sampler (§3.2: the base default)."""
    iterations: int = 8000
    """Optimizer steps (§3.2)."""
    temperature: float = 0.1
    """τ dividing the squared distances of the alignment loss (§3.2)."""
    reconstruction_weight: float = 1.0
    """Weight of the reconstruction MSE in the total loss (§3.2)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch_size < 2:
            raise ConfigError(f"lifs aligns frames across videos, so batch_size must be >= 2, got {self.batch_size}")
        if not self.temperature > 0:
            raise ConfigError(f"lifs temperature must be > 0, got {self.temperature}")
        if self.reconstruction_weight < 0:
            raise ConfigError(f"lifs reconstruction_weight must be >= 0, got {self.reconstruction_weight}")


# --- losses (§3.2) -------------------------------------------------------------------------------


def alignment_loss(embs: torch.Tensor, temperature: float = 0.1) -> torch.Tensor:
    """Pull together frames at the same sampled position across videos (§3.2).

    Args:
        embs: (B, T, D); frame t of every video was sampled at the same position t.

    Returns:
        mean over the B·T rows a of Σ_b M_ab ‖e_a − e_b‖² / τ, with M_ab = 1 iff a and b share t.
    """
    if embs.ndim != 3:
        raise ShapeError(f"alignment_loss needs embeddings (B, T, D), got {tuple(embs.shape)}")
    B, T, D = embs.shape
    flat = embs.reshape(B * T, D)
    dist = torch.cdist(flat, flat).pow(2) / temperature  # (BT, BT)
    position = torch.arange(T, device=embs.device).repeat(B)
    mask = (position[:, None] == position[None, :]).to(embs.dtype)
    return (dist * mask).sum(1).mean()


def reconstruction_loss(recon: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """MSE between the reconstruction and the frames bilinearly downsampled to its size (§3.2).

    Args:
        recon: (N, 3, h, w) decoder output.
        frames: (N, 3, H, W) the encoder's input.
    """
    target = F.interpolate(frames, size=recon.shape[-2:], mode="bilinear", align_corners=False)
    return F.mse_loss(recon, target)


# --- model and learner --------------------------------------------------------------------------


class LIFSModel(FrameEmbeddingModel):
    """LIFS's reward: −scale · ‖φ(frame) − g‖₂ (§3.2, §2.5); the encoder only (deviation 2).

    Reads ``batch.frames`` (B, V, H, W, 3) uint8.
    """

    method = "lifs"


class LIFSLearner(RewardLearner):
    """Fits a LIFSModel with the time-aligned embedding loss plus reconstruction, then sets its goal."""

    name = "lifs"
    consumes = frozenset({"frames"})
    config_cls = LIFSConfig
    presets = vision_presets(cpu_preset(1e-5, 1e-4, (
        "the reference's optimizer on the small CNN: no setting measured gives LIFS a reward that ranks the "
        "robot's progress (τ robot <= 0.09 in every cell), so the rule takes the one closest to the reference; "
        "its 1000 iterations at ``small`` are 1/8 of the reference's")))
    budget_fields = VISION_BUDGETS
    model_cls = LIFSModel

    def _fit(self, demos: DemoSet, config: LIFSConfig, rng: np.random.Generator, log: LogFn) -> LIFSModel:
        videos, meta = demo_videos(demos, config.view, self.name)  # each (L, H, W, 3) uint8
        model = LIFSModel(config, meta)
        model.meta.update(init_encoder(model.net, config.encoder, config.pretrained_weights))
        dev = fit_device()
        decoder = UNetDecoder(model.net.trunk.stage_channels).to(dev)
        model.to(dev).net.train()
        decoder.train()
        sampler = make_sampler("variable_strided", config.num_frames)
        params = [*model.net.parameters(), *decoder.parameters()]
        optimizer = torch.optim.Adam(params, lr=config.learning_rate, weight_decay=config.weight_decay)
        B, T = config.batch_size, config.num_frames

        for step in range(1, config.iterations + 1):
            # 1. T evenly spread frames of each of B videos: position t is the same fraction of every video.
            picks, idxs = sample_videos([len(v) for v in videos], B, sampler, rng)
            x = video_batch([videos[v] for v in picks], idxs, config.image_size, rng, config.augmentations,
                            config.crop_scale, device=dev).flatten(0, 1)  # (B·T, 3, S, S), one per video
            # 2. Embed and reconstruct from the same trunk features.
            embs, feats = model.net.forward_with_features(x)
            if config.normalize_embeddings:
                embs = F.normalize(embs, dim=-1)
            align = alignment_loss(embs.reshape(B, T, -1), config.temperature)
            recon = reconstruction_loss(decoder(feats), x)
            loss = align + config.reconstruction_weight * recon
            # 3. One Adam step on encoder and decoder together.
            adam_step(optimizer, loss, step, log, config.log_every, {"alignment": align, "reconstruction": recon})

        # 4. Goal embedding and distance scale from the training demos' first and last frames (§2.5).
        model.net.eval()
        model.set_goal(demos, rng if config.goal_augment else None, config.augmentations, config.crop_scale)
        return model
