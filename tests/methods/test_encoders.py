"""Encoders: ResNet-18 in torch (torchvision's layout), the small CNN, the U-Net decoder, local weights."""

from __future__ import annotations

import re

import pytest
import torch

from irlbench.methods.nets.encoders import (
    ResNet18,
    SmallCNN,
    UNetDecoder,
    build_encoder,
    init_encoder,
    load_pretrained,
)
from irlbench.tasks.errors import ConfigError, UnknownNameError


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_resnet18_has_the_standard_size_and_names():
    trunk = ResNet18()
    # torchvision's resnet18 has 11,689,512 parameters, 513,000 of them in its 1000-way classifier.
    assert n_params(trunk) == 11_689_512 - 513_000
    keys = trunk.state_dict().keys()
    for k in ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
              "layer2.0.downsample.1.running_var", "layer4.1.bn2.bias"):
        assert k in keys


def test_feature_maps_at_the_resnet_strides():
    for trunk in (ResNet18(), SmallCNN()):
        trunk.eval()
        feats = trunk.features(torch.rand(2, 3, 64, 64))
        assert [f.shape[-1] for f in feats] == [16, 8, 4, 2]
        assert [f.shape[1] for f in feats] == list(trunk.stage_channels)


@pytest.mark.parametrize("name, size", [("resnet18", 32), ("small_cnn", 16), ("small_cnn", 64)])
def test_encoder_embeds_to_the_head_width(name, size):
    enc = build_encoder(name, 32).eval()
    with torch.no_grad():
        z = enc(torch.rand(3, 3, size, size))
        emb, feats = enc.forward_with_features(torch.rand(3, 3, size, size))
    assert z.shape == (3, 32) and emb.shape == (3, 32) and len(feats) == 4


def test_unknown_encoder_lists_the_known_ones():
    with pytest.raises(UnknownNameError, match="unknown encoder 'resnet50'; known: resnet18, small_cnn"):
        build_encoder("resnet50", 32)


def test_unet_decoder_matches_the_spec_channels_and_resolution():
    dec = UNetDecoder(ResNet18.stage_channels)
    in_channels = [block.conv[0][0].in_channels for block in (dec.up1, dec.up2, dec.up3, dec.up4)]
    out_channels = [block.conv[1][0].out_channels for block in (dec.up1, dec.up2, dec.up3, dec.up4)]
    assert in_channels == [1024, 512, 256, 128] and out_channels == [256, 128, 64, 64]  # spec §3.2
    trunk = ResNet18().eval()
    for size in (112, 48):  # 112: the paper's; 48 is not divisible by 32
        with torch.no_grad():
            recon = dec.eval()(trunk.features(torch.rand(1, 3, size, size)))
        assert recon.shape == (1, 3, (size + 3) // 4, (size + 3) // 4)


def test_local_weights_load_in_torchvision_layout(tmp_path):
    source = ResNet18()
    state = {f"module.{k}": v for k, v in source.state_dict().items()}
    state["module.fc.weight"] = torch.zeros(1000, 512)  # a classifier is dropped
    state["module.fc.bias"] = torch.zeros(1000)
    path = tmp_path / "resnet18.pt"
    torch.save({"state_dict": state}, path)
    loaded, sha = load_pretrained(path)
    assert set(loaded) == set(source.state_dict()) and len(sha) == 64
    enc = build_encoder("resnet18", 32)
    meta = init_encoder(enc, "resnet18", str(path))
    assert meta["encoder_init"] == "pretrained" and meta["encoder_weights_sha256"] == sha
    assert torch.equal(enc.trunk.conv1.weight, source.conv1.weight)
    assert init_encoder(build_encoder("small_cnn", 8), "small_cnn", "") == {"encoder": "small_cnn",
                                                                            "encoder_init": "random"}


def test_bad_weights_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist; give the path of a local ResNet-18 state dict"):
        load_pretrained(tmp_path / "missing.pt")
    wrong = tmp_path / "wrong.pt"
    torch.save({"conv1.weight": torch.zeros(3)}, wrong)
    with pytest.raises(ConfigError, match=re.escape("is not a ResNet-18 state dict in torchvision's layout")):
        load_pretrained(wrong)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="cannot read pretrained weights"):
        load_pretrained(junk)
    with pytest.raises(ConfigError, match="only supported for the resnet18 encoder"):
        init_encoder(build_encoder("small_cnn", 8), "small_cnn", str(wrong))
