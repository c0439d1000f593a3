"""XIRL: paper defaults, the shared TCC loss, learning progress from frames, bad input, and RL on its reward."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.stats import kendalltau

import irlbench.methods.graphirl
import irlbench.methods.nets.tcc
import irlbench.methods.xirl
from irlbench.methods import ObsBatch, get_learner
from irlbench.methods.xirl import XIRLConfig, XIRLLearner, XIRLModel
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.protocols.spec import RunResult
from irlbench.tasks.errors import ConfigError, ShapeError
from tests.methods.conftest import make_reach_demos
from tests.methods.test_conformance import TINY, video_demos
from tests.toy_task import toy_protocol


def heldout_tau(model, demos) -> float:
    return float(np.mean([kendalltau(np.arange(len(t)), model.rewards(ObsBatch.from_trajectory(t))).statistic
                          for t in demos]))


def test_defaults_are_xirls_xmagical_config():
    c = XIRLConfig()
    assert (c.encoder, c.embedding_size, c.image_size, c.num_frames, c.batch_size) == ("resnet18", 32, 112, 40, 4)
    assert (c.learning_rate, c.weight_decay, c.iterations, c.temperature) == (1e-5, 1e-4, 4000, 1.0)
    assert (c.loss, c.similarity, c.normalize_embeddings, c.frame_sampler) == ("regression_mse", "l2", False, "uniform")
    assert c.augmentations == ("random_resized_crop", "color_jitter", "grayscale", "gaussian_blur")
    assert c.crop_scale == (0.8, 1.0) and c.goal_augment is False and c.pretrained_weights == ""


def test_registered_consumes_frames_and_shares_the_one_tcc_loss():
    learner = get_learner("xirl")
    assert isinstance(learner, XIRLLearner) and learner.consumes == frozenset({"frames"})
    assert irlbench.methods.xirl.tcc_loss is irlbench.methods.nets.tcc.tcc_loss is irlbench.methods.graphirl.tcc_loss


def test_fit_calls_the_shared_tcc_loss_with_the_config(monkeypatch):
    seen = []

    def spy(embs, idxs, lens, **kw):
        seen.append((tuple(embs.shape), kw))
        return irlbench.methods.nets.tcc.tcc_loss(embs, idxs, lens, **kw)

    monkeypatch.setattr(irlbench.methods.xirl, "tcc_loss", spy)
    learner = XIRLLearner()
    learner.fit(video_demos(6), learner.make_config({**TINY["xirl"], "iterations": 2}))
    assert seen[0] == ((2, 8, 32), {"loss_type": "regression_mse", "similarity": "l2", "temperature": 1.0,
                                    "normalize_embeddings": False})


def test_learns_progress_from_frames():
    learner = XIRLLearner()
    config = learner.make_config({**TINY["xirl"], "iterations": 150, "batch_size": 4, "num_frames": 16,
                                  "augmentations": ("random_resized_crop",)})
    model = learner.fit(video_demos(12), config, seed=0)
    heldout = video_demos(4, seed=500)
    assert heldout_tau(model, heldout) > 0.6
    assert model.meta["encoder_init"] == "random" and model.meta["input_hw"] == [16, 16]
    r = model.rewards(ObsBatch.from_trajectory(heldout[0]))
    assert r[-5:].mean() > r[:5].mean()  # about -1 at the start, near 0 at the goal (§2.5)


@pytest.mark.parametrize("field, value, message", [
    ("batch_size", 1, "xirl needs batch_size >= 2 and num_frames >= 2 for TCC"),
    ("loss", "mse", "unknown xirl loss 'mse'; known: regression_mse"),
    ("encoder", "vit", "unknown xirl encoder 'vit'; known: resnet18, small_cnn"),
    ("frame_sampler", "all", "unknown xirl frame_sampler 'all'; known: uniform, variable_strided, window"),
    ("augmentations", ("cutout",), "unknown xirl augmentation 'cutout'"),
    ("image_size", 4, "xirl image_size must be >= 8, got 4"),
])
def test_bad_config_values_name_the_field(field, value, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        XIRLLearner.make_config({field: value})


def test_bad_input_names_the_mismatch(tmp_path):
    learner = XIRLLearner()
    with pytest.raises(ShapeError, match="consumes frames, but these demos were recorded without camera views"):
        learner.fit(make_reach_demos(4), learner.make_config(TINY["xirl"]))
    with pytest.raises(ShapeError, match=re.escape("xirl reads view 2, but the demos have 1 view(s)")):
        learner.fit(video_demos(4), learner.make_config({**TINY["xirl"], "view": 2}))
    with pytest.raises(ConfigError, match="pretrained_weights is only supported for encoder 'resnet18'"):
        learner.make_config({**TINY["xirl"], "pretrained_weights": str(tmp_path / "w.pt")})
    model = learner.fit(video_demos(4), learner.make_config({**TINY["xirl"], "iterations": 1}))
    frames = video_demos(4)[0].frames
    with pytest.raises(ShapeError, match="channels-first"):
        model.rewards(ObsBatch(frames=frames.transpose(0, 1, 4, 2, 3)))
    with pytest.raises(ShapeError, match="was fitted on 16x16 frames, got 8x8"):
        model.rewards(ObsBatch(frames=frames[:, :, ::2, ::2]))
    with pytest.raises(ShapeError, match="needs 'frames' in its observation batch"):
        model.rewards(ObsBatch(boxes=video_demos(4)[0].boxes))


def test_goal_augment_changes_only_the_goal():
    learner = XIRLLearner()
    plain = learner.fit(video_demos(6), learner.make_config(TINY["xirl"]), seed=0)
    aug = learner.fit(video_demos(6), learner.make_config({**TINY["xirl"], "goal_augment": True}), seed=0)
    assert all(np.array_equal(a, b) for a, b in zip(plain.tensors().values(), aug.tensors().values())
               if a.shape == b.shape and a.ndim > 1)
    assert not np.allclose(plain.goal, aug.goal)


def test_xirl_model_is_the_learners_class():
    assert XIRLLearner.model_cls is XIRLModel and XIRLModel.method == "xirl"


VISION_TOY = toy_protocol("toy-vision", ["xirl"], head='views = ["top"]\nimage_size = 16\n', tail="""
[profiles.smoke.presets]
xirl = "cpu"
[method_config.xirl]
num_frames = 6
batch_size = 2
[profiles.smoke.fit.xirl]
image_size = 16
iterations = 5
""")


def test_a_vision_reward_drives_rl_in_a_protocol(tmp_path):
    """The env renders the demos' view at their size; the model scores every step's frames in one batch."""
    path = tmp_path / "toy-vision.toml"
    path.write_text(VISION_TOY)
    summary = run_protocol(load_protocol(path), "smoke", tmp_path / "out", SerialExecutor())
    assert summary.finished == 1 and not summary.failures, summary.failures
    result = RunResult.load(next((summary.folder / "runs").glob("*.json")))
    assert result.reward_model["method"] == "xirl" and result.reward_model["encoder_init"] == "random"
    assert np.isfinite(result.final["learned_return"]) and result.final["learned_return"] < 0
