"""TCN: paper defaults, the pair sampling and loss of spec §3.1, learning from frames, short-video errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from irlbench.methods import ObsBatch, get_learner
from irlbench.methods.tcn import MARGIN, TCNConfig, TCNLearner, sample_pairs, tcn_loss
from irlbench.tasks.errors import ConfigError, ShapeError
from tests.methods.test_conformance import TINY, short_video_demos, video_demos


def test_defaults_are_the_tcn_baseline_config():
    c = TCNConfig()
    assert (c.encoder, c.embedding_size, c.image_size, c.num_frames, c.batch_size) == ("resnet18", 32, 112, 40, 4)
    assert (c.learning_rate, c.weight_decay, c.iterations, c.temperature) == (1e-5, 1e-4, 4000, 0.1)
    assert (c.pos_radius, c.neg_radius, c.num_pairs) == (1, 4, 2) and MARGIN == 1.0
    assert not hasattr(c, "margin")  # hard-coded, as the reference ignores its margin key (§9 item 9)


def test_registered_and_consumes_frames():
    learner = get_learner("tcn")
    assert isinstance(learner, TCNLearner) and learner.consumes == frozenset({"frames"})


def test_pairs_follow_the_radii():
    rng = np.random.default_rng(0)
    for _ in range(50):
        pos, neg = sample_pairs(40, rng)
        t = np.arange(40)[:, None]
        assert pos.shape == neg.shape == (40, 2)
        gap = np.abs(pos - t)
        assert ((gap == 1) | ((gap == 0) & ((t == 0) | (t == 39)))).all()  # t ± 1, clamped at the ends
        assert (np.abs(neg - t) > 4).all() and (0 <= neg).all() and (neg < 40).all()
    pos, neg = sample_pairs(40, np.random.default_rng(1), num_pairs=4000)
    assert set(np.unique(neg[20])) == set(range(0, 16)) | set(range(25, 40))  # every candidate is drawn
    with pytest.raises(ShapeError, match="has anchors with no frame more than 4 away"):
        sample_pairs(9, rng)


def test_loss_is_the_squared_hinge_form():
    embs = torch.tensor([[[0.0], [0.1], [1.0]]])  # B=1, T=3, D=1
    pos = torch.tensor([[[1], [0], [1]]])
    neg = torch.tensor([[[2], [2], [0]]])
    d = lambda a, b: (a - b) ** 2 / 0.1  # noqa: E731
    expected = (d(0, 0.1) + d(0.1, 0) + d(1.0, 0.1)
                + max(0, 1 - d(0, 1.0)) ** 2 + max(0, 1 - d(0.1, 1.0)) ** 2 + max(0, 1 - d(1.0, 0)) ** 2) / 3
    assert tcn_loss(embs, pos, neg, 0.1).item() == pytest.approx(expected, rel=1e-5)
    same = torch.zeros(1, 3, 1)  # a collapsed embedding pays the full margin on every negative
    assert tcn_loss(same, pos, neg, 0.1).item() == pytest.approx(MARGIN**2)  # 3 anchors x 1 negative / (B·T)


def adjacent_and_distant(model, demos) -> tuple[float, float]:
    """Mean squared embedding distance of frames 1 apart, and of frames 10 apart (> neg_radius)."""
    near, far = [], []
    for t in demos:
        e = model.embed(ObsBatch.from_trajectory(t))
        near.append(((e[1:] - e[:-1]) ** 2).sum(-1).mean())
        far.append(((e[10:] - e[:-10]) ** 2).sum(-1).mean())
    return float(np.mean(near)), float(np.mean(far))


def test_learns_time_contrast_from_frames():
    """What TCN optimises: on held-out videos, distant frames embed far apart and adjacent ones close."""
    learner = TCNLearner()
    losses = []
    config = learner.make_config({**TINY["tcn"], "iterations": 150, "batch_size": 4, "num_frames": 16,
                                  "neg_radius": 4, "augmentations": (), "log_every": 10})
    model = learner.fit(video_demos(12), config, seed=0, log=lambda step, v: losses.append(v["fit/loss"]))
    near, far = adjacent_and_distant(model, video_demos(4, seed=500))
    assert far > 2.5 * near
    assert np.mean(losses[-5:]) < 0.6 * 2.0  # 2.0: the loss of a collapsed embedding (2 negatives at d = 0)


def test_short_windows_and_videos_are_clear_errors():
    with pytest.raises(ConfigError, match=re.escape("tcn num_frames=8 is too short a window for negatives more "
                                                    "than 4 frames away; use num_frames >= 10")):
        TCNLearner.make_config({"num_frames": 8})
    learner = TCNLearner()
    with pytest.raises(ShapeError, match=re.escape("tcn samples windows of 40 consecutive frames, but 2 of 3 demos "
                                                   "are shorter (shortest: 20 frames)")):
        learner.fit(short_video_demos([20, 30, 40]), learner.make_config({**TINY["tcn"], "num_frames": 40}))
