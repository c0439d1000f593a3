"""The conformance kit (``irlbench.methods.testing.check_learner``) over every built-in method, and the template.

Also the shared tiny data of the vision-method tests: ``video_demos`` (the shipped
``irlbench.methods.testing.tiny_demos("frames")``: synthetic reach episodes with 16-px frames on which
progress is visible) and ``TINY`` (per-method overrides for fits of well under a second).
"""

from __future__ import annotations

import dataclasses
import functools
import re

import numpy as np
import pytest

from irlbench.methods.base import ObsBatch
from irlbench.methods.registry import BUILTINS, get_learner, names
from irlbench.methods.template import TemplateLearner
from irlbench.methods.testing import ConformanceError, check_learner, tiny_demos
from irlbench.tasks.demos import DemoSet, Trajectory

SIZE = 16
_VISION = {"encoder": "small_cnn", "image_size": SIZE, "learning_rate": 1e-3, "weight_decay": 0.0,
           "batch_size": 2, "iterations": 30, "log_every": 10}
TINY: dict[str, dict] = {
    "env_reward": {},
    "graphirl": {"iterations": 30, "embedding_size": 8, "num_frames": 8, "learning_rate": 1e-3, "weight_decay": 0.0},
    "xirl": {**_VISION, "num_frames": 8},
    "tcn": {**_VISION, "num_frames": 8, "neg_radius": 2},
    "lifs": {**_VISION, "num_frames": 6},
}
"""Config overrides for a tiny fit of each built-in method (16-px frames, the small CNN, 30 steps)."""


@functools.cache
def video_demos(n: int, seed: int = 0) -> DemoSet:
    """``n`` synthetic reach episodes with 16-px frames of their progress (``tiny_demos("frames")``, shipped)."""
    return tiny_demos("frames", n, seed, image_size=SIZE)


def short_video_demos(lengths: list[int]) -> DemoSet:
    """Episodes cut to the given lengths (for the short-video errors)."""
    out = []
    for i, n in enumerate(lengths):
        t = video_demos(len(lengths))[i]
        out.append(Trajectory(frames=t.frames[:n], boxes=t.boxes[:n], states=t.states[:n], actions=t.actions[:n - 1],
                              env_rewards=t.env_rewards[:n - 1], scores=t.scores[:n], success=True, spec=t.spec,
                              demonstrator=t.demonstrator, seed=t.seed))
    return DemoSet(out)


# --- every built-in method passes the kit -------------------------------------------------------


def test_the_builtins_are_the_five_methods():
    assert BUILTINS == ("env_reward", "graphirl", "lifs", "tcn", "xirl")
    assert set(BUILTINS) <= set(names()) and set(TINY) == set(BUILTINS)


@pytest.mark.parametrize("method", BUILTINS)
def test_builtin_method_conforms(method):
    model = check_learner(method, video_demos(6), TINY[method])
    assert model.method == method


def test_template_conforms_without_being_registered():
    assert "template" not in names()
    model = check_learner(TemplateLearner(), video_demos(6), {"iterations": 50})
    assert "template" not in names()  # registered only for the duration of the checks
    assert model.rewards(ObsBatch.from_trajectory(video_demos(6)[0])).shape == (len(video_demos(6)[0]),)


# --- the kit catches broken methods -------------------------------------------------------------


class _BatchDependentModel(TemplateLearner.model_cls):
    """A broken model: its rewards depend on which other observations share the batch."""

    def rewards(self, batch):
        r = super().rewards(batch)
        return (r - r.mean()).astype(np.float32)


class _BatchDependent(TemplateLearner):
    model_cls = _BatchDependentModel

    def _fit(self, demos, config, rng, log):
        model = super()._fit(demos, config, rng, log)
        model.__class__ = _BatchDependentModel
        return model


class _Unseeded(TemplateLearner):
    """A broken method: it draws from an RNG that fit does not seed."""

    _calls = 0

    def _fit(self, demos, config, rng, log):
        _Unseeded._calls += 1
        return super()._fit(demos, config, np.random.default_rng(_Unseeded._calls), log)


def test_kit_catches_batch_dependent_rewards():
    learner = _BatchDependent()
    with pytest.raises(ConformanceError, match=re.escape("method 'template' fails 'batch-size invariance'")):
        check_learner(learner, video_demos(6), {"iterations": 5})


def test_kit_catches_a_fit_that_ignores_the_seed():
    with pytest.raises(ConformanceError, match="fails 'same seed gives the same model'"):
        check_learner(_Unseeded(), video_demos(6), {"iterations": 5})


def test_kit_names_the_method_when_the_learner_is_not_one():
    with pytest.raises(ConformanceError, match="fails 'is a RewardLearner'"):
        check_learner(object(), video_demos(6))  # type: ignore[arg-type]


def test_kit_needs_a_frozen_config():
    @dataclasses.dataclass
    class Loose:
        iterations: int = 5

    class LooseLearner(TemplateLearner):
        config_cls = Loose

    with pytest.raises(ConformanceError, match="config is a frozen dataclass"):
        check_learner(LooseLearner(), video_demos(6))


def test_get_learner_still_lists_the_methods_on_a_typo():
    with pytest.raises(KeyError, match=r"unknown method 'xirll'; known: env_reward, graphirl, lifs, tcn, xirl"):
        get_learner("xirll")
