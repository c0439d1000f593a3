"""LIFS: paper defaults, the alignment and reconstruction losses of spec §3.2, and learning from frames."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from irlbench.methods import ObsBatch, get_learner
from irlbench.methods.lifs import LIFSConfig, LIFSLearner, alignment_loss, reconstruction_loss
from irlbench.tasks.errors import ConfigError
from tests.methods.test_conformance import TINY, video_demos


def test_defaults_are_the_lifs_baseline_config():
    c = LIFSConfig()
    assert (c.encoder, c.embedding_size, c.image_size, c.num_frames, c.batch_size) == ("resnet18", 32, 112, 15, 4)
    assert (c.learning_rate, c.weight_decay, c.iterations, c.temperature, c.reconstruction_weight) == (
        1e-5, 1e-4, 8000, 0.1, 1.0)


def test_registered_and_consumes_frames():
    learner = get_learner("lifs")
    assert isinstance(learner, LIFSLearner) and learner.consumes == frozenset({"frames"})


def test_alignment_loss_pulls_only_same_position_frames():
    embs = torch.tensor([[[0.0], [5.0]], [[1.0], [5.0]]])  # B=2 videos, T=2 positions, D=1
    # Rows: (v0,t0) pairs with (v1,t0) at distance 1; (v0,t1) with (v1,t1) at 0; self-pairs are 0.
    assert alignment_loss(embs, 0.1).item() == pytest.approx((1 / 0.1 + 0 + 1 / 0.1 + 0) / 4)
    apart = torch.tensor([[[0.0], [100.0]], [[0.0], [-100.0]]])  # no negative term: distant positions are free
    assert alignment_loss(apart[:, :1], 0.1).item() == 0.0


def test_reconstruction_target_is_the_downsampled_input():
    frames = torch.rand(2, 3, 16, 16)
    target = torch.nn.functional.interpolate(frames, size=(4, 4), mode="bilinear", align_corners=False)
    assert reconstruction_loss(target, frames).item() == pytest.approx(0.0, abs=1e-12)
    assert reconstruction_loss(torch.zeros(2, 3, 4, 4), frames) > 0


def test_learns_to_reconstruct_and_sets_a_goal():
    learner = LIFSLearner()
    logs = []
    config = learner.make_config({**TINY["lifs"], "iterations": 120, "batch_size": 4, "num_frames": 8,
                                  "augmentations": (), "log_every": 10})
    model = learner.fit(video_demos(12), config, seed=0, log=lambda step, v: logs.append(v))
    assert np.mean([v["fit/reconstruction"] for v in logs[-3:]]) < 0.5 * logs[0]["fit/reconstruction"]
    # Without a negative term nothing stops the head from shrinking the embedding (§3.2): it still
    # has to keep a usable goal distance.
    assert np.isfinite(model.scale) and model.scale > 0
    r = model.rewards(ObsBatch.from_trajectory(video_demos(4, seed=500)[0]))
    assert np.isfinite(r).all() and r.std() > 0
    assert "decoder" not in " ".join(model.tensors())  # the saved reward model is the encoder only


@pytest.mark.parametrize("field, value, message", [
    ("batch_size", 1, "lifs aligns frames across videos, so batch_size must be >= 2"),
    ("reconstruction_weight", -1.0, "lifs reconstruction_weight must be >= 0"),
    ("temperature", 0.0, "lifs temperature must be > 0"),
])
def test_bad_config_values_name_the_field(field, value, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        LIFSLearner.make_config({field: value})
