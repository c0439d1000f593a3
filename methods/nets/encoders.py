"""Image encoders for the vision methods, and the distance-to-goal reward model over them.

* ``ResNet18`` — the ResNet-18 trunk (He et al. 2016, arXiv:1512.03385) written in torch:
  7×7/2 stem, 3×3/2 max-pool, four stages of two basic blocks (64, 128, 256, 512 channels), global
  average pooling → 512-d. Parameter names follow the common torchvision layout, so a local
  ImageNet state dict in that format loads with :func:`load_pretrained` (spec §2.1). Nothing is
  ever downloaded: without a weights file the trunk starts from random initialisation.
* ``SmallCNN`` — a cheap trunk for CPU profiles with the same interface: four stride-2 stages
  behind a stride-2 stem, so its feature maps sit at 1/4 … 1/32 of the input like ResNet's.
* ``Encoder`` — a trunk plus a Linear head to the embedding (``resnet18_linear``: 512 → 32, §2.1).
* ``UNetDecoder`` — LIFS's decoder (§3.2): four blocks of [bilinear upsampling, skip concatenation,
  two 3×3 conv-BN-ReLU], then a 1×1 conv to RGB at the resolution of the first stage (¼ of the input).
* ``FrameEmbeddingModel`` — ``EmbeddingRewardModel`` over frames: XIRL, TCN and LIFS subclass it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from irlbench.methods.base import ObsBatch, Preset, check_config_types
from irlbench.methods.nets.frames import (
    AUGMENTATIONS,
    apply_augmentation,
    check_augmentations,
    check_frames,
    frames_to_input,
    resize,
    sample_augmentation,
    to_float,
)
from irlbench.methods.nets.goal_reward import EmbeddingRewardModel, goal_and_scale
from irlbench.tasks.demos import Trajectory
from irlbench.tasks.errors import ConfigError, CorruptFileError, UnknownNameError

ENCODERS = ("resnet18", "small_cnn")


# --- ResNet-18 ----------------------------------------------------------------------------------


class BasicBlock(nn.Module):
    """Two 3×3 conv-BN layers with an identity (or 1×1 conv-BN) shortcut, ReLU after the sum."""

    def __init__(self, in_ch: int, out_ch: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return torch.relu(out + (x if self.downsample is None else self.downsample(x)))


class ResNet18(nn.Module):
    """The ResNet-18 trunk without its classifier: (N, 3, H, W) → (N, 512).

    Attributes:
        stage_channels: channels of the four stages' outputs (64, 128, 256, 512).
    """

    stage_channels = (64, 128, 256, 512)

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        ch = 64
        for i, out_ch in enumerate(self.stage_channels, start=1):
            stride = 1 if i == 1 else 2
            setattr(self, f"layer{i}", nn.Sequential(BasicBlock(ch, out_ch, stride), BasicBlock(out_ch, out_ch, 1)))
            ch = out_ch
        for m in self.modules():  # He init for convs, BN starting at the identity
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The four stages' feature maps, at 1/4, 1/8, 1/16 and 1/32 of the input."""
        x = self.maxpool(torch.relu(self.bn1(self.conv1(x))))
        out = []
        for i in range(1, 5):
            x = getattr(self, f"layer{i}")(x)
            out.append(x)
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)[-1].mean(dim=(-2, -1))


# --- the small CNN for CPU profiles -------------------------------------------------------------


def _conv_bn_relu(in_ch: int, out_ch: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False), nn.BatchNorm2d(out_ch), nn.ReLU())


class SmallCNN(nn.Module):
    """A cheap trunk: a 3×3/2 stem (16), then four stages of [3×3/2, 3×3/1] conv-BN-ReLU.

    About 5 M multiply-adds per 64×64 frame (ResNet-18 at 112×112: about 450 M). Its stage
    outputs sit at the same strides as ResNet-18's (1/4 … 1/32), so LIFS's decoder fits either.
    """

    stage_channels = (16, 32, 64, 128)

    def __init__(self) -> None:
        super().__init__()
        self.stem = _conv_bn_relu(3, 16, 2)
        ch = 16
        stages = []
        for out_ch in self.stage_channels:
            stages.append(nn.Sequential(_conv_bn_relu(ch, out_ch, 2), _conv_bn_relu(out_ch, out_ch, 1)))
            ch = out_ch
        self.stages = nn.ModuleList(stages)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        out = []
        for stage in self.stages:
            x = stage(x)
            out.append(x)
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)[-1].mean(dim=(-2, -1))


# --- trunk + head -------------------------------------------------------------------------------


class Encoder(nn.Module):
    """A trunk and a Linear head: (N, 3, S, S) floats in [0, 1] → (N, E) (``resnet18_linear``, §2.1)."""

    def __init__(self, trunk: nn.Module, embedding_size: int):
        super().__init__()
        self.trunk = trunk
        self.head = nn.Linear(trunk.stage_channels[-1], embedding_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x))

    def forward_with_features(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The embedding and the trunk's four feature maps (for LIFS's decoder)."""
        feats = self.trunk.features(x)
        return self.head(feats[-1].mean(dim=(-2, -1))), feats


def build_encoder(name: str, embedding_size: int) -> Encoder:
    """``resnet18`` or ``small_cnn`` with a Linear head to ``embedding_size``, randomly initialised."""
    if name == "resnet18":
        return Encoder(ResNet18(), embedding_size)
    if name == "small_cnn":
        return Encoder(SmallCNN(), embedding_size)
    raise UnknownNameError("encoder", name, ENCODERS)


# --- pretrained weights -------------------------------------------------------------------------


def load_pretrained(path: str | Path) -> tuple[dict[str, torch.Tensor], str]:
    """A local ResNet-18 state dict for :class:`ResNet18` (e.g. ImageNet weights in torchvision's layout).

    Accepts a plain state dict, or one nested under ``state_dict``/``model``, with or without a
    ``module.`` prefix; classifier entries (``fc.*``) are dropped. Read with ``weights_only=True``.

    Returns:
        ``(state_dict, sha256)``: the trunk's tensors and the file's hash (recorded in model meta).

    Raises:
        ConfigError: the file is missing, unreadable, or not a ResNet-18 trunk.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as e:
        raise ConfigError(f"pretrained weights file {path} does not exist; give the path of a local ResNet-18 "
                          "state dict, or leave pretrained_weights empty for random initialisation") from e
    except Exception as e:  # truncated zip, pickled objects refused by weights_only
        raise ConfigError(f"cannot read pretrained weights {path} ({type(e).__name__}: {e}); save them with "
                          "torch.save(model.state_dict(), path)") from e
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise ConfigError(f"{path} holds a {type(state).__name__}, not a state dict of tensors")
    state = {k.removeprefix("module."): v for k, v in state.items() if not k.removeprefix("module.").startswith("fc.")}
    expected = ResNet18().state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    bad = sorted(k for k in set(expected) & set(state) if tuple(state[k].shape) != tuple(expected[k].shape))
    if missing or extra or bad:
        detail = "; ".join(s for s in (f"missing {missing[:3]}" if missing else "",
                                       f"unexpected {extra[:3]}" if extra else "",
                                       f"wrong shape {bad[:3]}" if bad else "") if s)
        raise ConfigError(f"{path} is not a ResNet-18 state dict in torchvision's layout ({detail}); "
                          "expected keys like conv1.weight, bn1.running_mean, layer1.0.conv1.weight … "
                          "layer4.1.bn2.bias")
    return state, hashlib.sha256(data).hexdigest()


def init_encoder(encoder: Encoder, encoder_name: str, weights: str) -> dict[str, str]:
    """Load ``weights`` into the trunk if given; return the meta entries that record the init."""
    if not weights:
        return {"encoder": encoder_name, "encoder_init": "random"}
    if encoder_name != "resnet18":
        raise ConfigError(f"pretrained_weights is only supported for the resnet18 encoder, not {encoder_name!r}; "
                          "leave it empty")
    state, sha = load_pretrained(weights)
    encoder.trunk.load_state_dict(state, strict=True)
    return {"encoder": encoder_name, "encoder_init": "pretrained", "encoder_weights": str(weights),
            "encoder_weights_sha256": sha}


# --- LIFS's U-Net decoder -----------------------------------------------------------------------


class UpBlock(nn.Module):
    """Upsample to the skip's size (bilinear), concatenate the skip, then two 3×3 conv-BN-ReLU."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        self.conv = nn.Sequential(_conv_bn_relu(in_ch, out_ch, 1), _conv_bn_relu(out_ch, out_ch, 1))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv(torch.cat([skip, x], dim=1))


class UNetDecoder(nn.Module):
    """Reconstructs RGB at the first stage's resolution from a trunk's four feature maps (§3.2).

    With ResNet-18's stages (64, 128, 256, 512) the blocks are up1(1024 → 256), up2(512 → 128),
    up3(256 → 64), up4(128 → 64), as in the spec. The spec gives channel counts only: 1024 =
    512 + 512 means the first block's skip is the last feature map itself, so up1 concatenates
    stage 4 with itself; each later block upsamples to the next shallower stage and concatenates it.
    Upsampling goes to the skip's exact size (the reference doubles, then pads), which is the same
    at sizes divisible by 32 and also works at any other.
    """

    def __init__(self, stage_channels: Iterable[int]):
        super().__init__()
        c1, c2, c3, c4 = stage_channels
        self.up1 = UpBlock(c4 + c4, c3)
        self.up2 = UpBlock(c3 + c3, c2)
        self.up3 = UpBlock(c2 + c2, c1)
        self.up4 = UpBlock(c1 + c1, c1)
        self.out = nn.Conv2d(c1, 3, 1)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        f1, f2, f3, f4 = feats
        x = self.up1(f4, f4)
        x = self.up2(x, f3)
        x = self.up3(x, f2)
        x = self.up4(x, f1)
        return self.out(x)


# --- the reward model over frames ---------------------------------------------------------------


class FrameEmbeddingModel(EmbeddingRewardModel):
    """r = −scale · ‖φ(frame) − g‖₂ with φ an image encoder (XIRL, TCN, LIFS; spec §2.5).

    Reads ``batch.frames`` (B, V, H, W, 3) uint8, the views and size of the demos it was fitted
    on (``meta["num_views"]``, ``meta["input_hw"]``), takes view ``config.view`` and resizes it to
    ``config.image_size``. The config must carry ``encoder``, ``embedding_size``, ``image_size``,
    ``view`` and ``normalize_embeddings``.
    """

    chunk_size = 256  # frames per forward pass at inference (a 2048-frame ResNet batch needs GBs)

    @property
    def embedding_size(self) -> int:
        return self.config.embedding_size

    def build_net(self) -> Encoder:
        return build_encoder(self.config.encoder, self.config.embedding_size)

    def _input_meta(self) -> tuple[int, tuple[int, int]]:
        try:
            return int(self.meta["num_views"]), tuple(int(v) for v in self.meta["input_hw"])  # type: ignore[return-value]
        except (KeyError, TypeError, ValueError) as e:
            raise CorruptFileError(f"a {self.method} model needs meta num_views and input_hw (fit writes them to "
                                   f"model.json), got meta {self.meta}; fit the model again") from e

    def preprocess(self, batch: ObsBatch) -> torch.Tensor:
        """``batch.frames`` (B, V, H, W, 3) uint8 → (B, 3, S, S) float in [0, 1], S = ``config.image_size``."""
        frames = batch.require("frames", self.method)
        num_views, hw = self._input_meta()
        check_frames(frames, self.method, num_views=num_views, height_width=hw)
        return frames_to_input(frames, self.config.view, self.config.image_size, self.device)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) → (N, E), L2-normalised when the config says so."""
        z = self.net(x)
        if self.config.normalize_embeddings:
            z = F.normalize(z, dim=-1)
        return z

    def set_goal(self, demos: Iterable[Trajectory], rng: np.random.Generator | None = None,  # type: ignore[override]
                 augment: tuple[str, ...] = (), crop_scale: tuple[float, float] = (0.8, 1.0)) -> None:
        """g and the scale from each demo's first and last frame (§1.4, §2.5).

        The encoder sees one frame at a time, so only the two frames a demo contributes are
        embedded (the same numbers as embedding it whole). With ``rng`` and ``augment`` each demo's
        two frames get one training augmentation, as newer XIRL computes its goal (§9 item 3).
        """
        num_views, hw = self._input_meta()
        was_training = self.net.training
        self.net.eval()
        first, last = [], []
        try:
            with torch.no_grad():
                for traj in demos:
                    check_frames(traj.frames, self.method, num_views=num_views, height_width=hw)
                    x = to_float(traj.frames[[0, -1], self.config.view], self.device)  # (2, 3, H, W)
                    if rng is not None and augment:
                        aug = sample_augmentation(rng, x.shape[-2], x.shape[-1], augment, crop_scale)
                        x = apply_augmentation(x, aug, self.config.image_size)
                    else:
                        x = resize(x, self.config.image_size)
                    z = self.encode(x).float().cpu()
                    first.append(z[0])
                    last.append(z[1])
        finally:
            self.net.train(was_training)
        if not first:
            raise ConfigError("cannot set a goal embedding from zero demos")
        goal, self.scale = goal_and_scale(torch.stack(first), torch.stack(last))
        self.goal = goal.to(self.device)


@dataclass(frozen=True)
class VisionConfig:
    """The fields every vision method's config shares (XIRL, TCN, LIFS), with the reference's values.

    Subclasses add their own fields and declare ``num_frames``, ``iterations`` and ``temperature`` with
    their own defaults; ``method`` names the method in error messages.
    """

    method: ClassVar[str] = "vision"

    encoder: str = "resnet18"
    """Image encoder: ``resnet18`` (the paper's, §2.1) or ``small_cnn`` (the ``cpu`` preset)."""
    pretrained_weights: str = ""
    """Path of a local ResNet-18 state dict (the paper uses ImageNet weights); empty: random initialisation."""
    embedding_size: int = 32
    """Width E of the Linear head, the embedding (§2.1; TCN §3.1 and LIFS §3.2 keep the base value)."""
    image_size: int = 112
    """Side in pixels the frames are resized to (§2.1)."""
    view: int = 0
    """Which camera view of the demos the encoder reads (an index into the demos' views)."""
    batch_size: int = 4
    """Videos per step (§2.2 table, §3.1, §3.2)."""
    learning_rate: float = 1e-5
    """Adam learning rate (§2.2 table, §3.1, §3.2)."""
    weight_decay: float = 1e-4
    """Adam weight decay (§2.2 table, §3.1, §3.2)."""
    normalize_embeddings: bool = False
    """L2-normalise the embedding; off in the reference for X-MAGICAL (§2.1)."""
    augmentations: tuple[str, ...] = AUGMENTATIONS
    """Training augmentations, one draw per video (§2.4); empty: resize only."""
    crop_scale: tuple[float, float] = (0.8, 1.0)
    """Area range of the random resized crop: (0.8, 1) in XIRL, (0.6, 1) in GraphIRL's copy (§9 item 4)."""
    goal_augment: bool = False
    """Augment the frames the goal and scale are computed on, as newer XIRL does (§9 item 3)."""
    log_every: int = 100
    """Report ``fit/loss`` through the log callback every this many steps."""

    def __post_init__(self) -> None:
        check_config_types(self, self.method)  # types first (every field, the subclass's too), then ranges
        check_vision_config(self, self.method)


PAPER_PRESET = Preset("paper", {}, (
    "the reference's settings (ResNet-18, lr 1e-5, weight decay 1e-4), randomly initialised: no ImageNet "
    "weights are downloaded here (a local file can be given as pretrained_weights)"))
ABLATION = "reports/ablations/vision-presets.md"
"""The measured ablation the ``cpu`` presets are chosen from (``irlbench.tools.vision_ablation``, issue 20)."""


def cpu_preset(learning_rate: float, weight_decay: float, why: str) -> Preset:
    """A vision method's ``cpu`` preset: the small CNN from scratch (ResNet-18 fits take 4x or more the time a
    ``small`` fit may on these cores) at the learning rate and weight decay its row of the ablation chose."""
    return Preset("cpu", {"encoder": "small_cnn", "learning_rate": learning_rate, "weight_decay": weight_decay},
                  f"the small CNN from scratch at lr {learning_rate:g}, weight decay {weight_decay:g}: chosen by the "
                  f"measured ablation ({ABLATION}) as the setting closest to the reference's that fits in its time "
                  f"bound, does not collapse and measures no worse than lr 3e-4 without weight decay on the robot; "
                  f"{why}")


def vision_presets(cpu: Preset) -> dict[str, Preset]:
    """A vision method's presets: the reference's (``paper``) and its ``cpu`` one."""
    return {"paper": PAPER_PRESET, "cpu": cpu}


VISION_BUDGETS = frozenset({"iterations", "log_every", "image_size"})
"""A vision method's budgets: optimizer steps, logging, and the resolution (cost grows with its square)."""


def check_vision_config(config: Any, method: str) -> None:
    """The checks every vision method's config shares; errors name the field and the valid values."""
    if config.encoder not in ENCODERS:
        raise ConfigError(f"unknown {method} encoder {config.encoder!r}; known: {', '.join(ENCODERS)}")
    for name, low in (("image_size", 8), ("embedding_size", 1), ("batch_size", 1), ("num_frames", 1),
                      ("iterations", 0), ("view", 0), ("log_every", 1)):
        if getattr(config, name) < low:
            raise ConfigError(f"{method} {name} must be >= {low}, got {getattr(config, name)}")
    for name in ("learning_rate",):
        if not getattr(config, name) > 0:
            raise ConfigError(f"{method} {name} must be > 0, got {getattr(config, name)}")
    if config.weight_decay < 0:
        raise ConfigError(f"{method} weight_decay must be >= 0, got {config.weight_decay}")
    if config.pretrained_weights and config.encoder != "resnet18":
        raise ConfigError(f"{method} pretrained_weights is only supported for encoder 'resnet18', "
                          f"not {config.encoder!r}; leave it empty")
    check_augmentations(config.augmentations, config.crop_scale, method)
