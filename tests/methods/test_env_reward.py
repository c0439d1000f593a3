"""The env-reward "method": passes the env reward through, trains nothing, saves like any model."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from irlbench.methods import ObsBatch, get_learner, load_model
from irlbench.methods.env_reward import EnvRewardConfig, EnvRewardLearner, EnvRewardModel
from irlbench.tasks.demos import DemoSet
from irlbench.tasks.errors import ConfigError, CorruptFileError, ShapeError


def test_registered_and_consumes_nothing() -> None:
    learner = get_learner("env_reward")
    assert isinstance(learner, EnvRewardLearner) and learner.consumes == frozenset()


def test_rewards_are_the_env_rewards(train_demos: DemoSet) -> None:
    model = EnvRewardLearner().fit(train_demos)
    traj = train_demos[0]
    r = model.rewards(ObsBatch.from_trajectory(traj))
    assert r.shape == (len(traj),) and r.dtype == np.float32
    np.testing.assert_array_equal(r[1:], traj.env_rewards)
    assert model.embed(ObsBatch(env_rewards=r)).shape == (len(traj), 1)


def test_fits_on_demos_without_boxes_or_frames(train_demos: DemoSet) -> None:
    t = train_demos[0]
    bare = dataclasses.replace(t, boxes=np.zeros((len(t), 0, 4), np.float32))
    assert isinstance(EnvRewardLearner().fit(DemoSet([bare])), EnvRewardModel)


def test_missing_or_malformed_env_rewards_are_shape_errors() -> None:
    model = EnvRewardModel(EnvRewardConfig())
    with pytest.raises(ShapeError, match=re.escape("method 'env_reward' needs 'env_rewards'")):
        model.rewards(ObsBatch(boxes=np.zeros((3, 2, 4), np.float32)))
    with pytest.raises(ShapeError, match=re.escape("shape (B,), got (3, 1)")):
        model.rewards(ObsBatch(env_rewards=np.zeros((3, 1), np.float32)))


def test_has_no_config_fields() -> None:
    with pytest.raises(ConfigError, match="env_reward config has no field 'lr'"):
        EnvRewardLearner.make_config({"lr": 1.0})


def test_save_load_round_trip(tmp_path: Path) -> None:
    EnvRewardModel(EnvRewardConfig()).save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert isinstance(loaded, EnvRewardModel)
    r = np.array([0.5, -1.0], np.float32)
    np.testing.assert_array_equal(loaded.rewards(ObsBatch(env_rewards=r)), r)


def test_loading_as_graphirl_names_both_methods(tmp_path: Path) -> None:
    EnvRewardModel(EnvRewardConfig()).save(tmp_path / "m")
    with pytest.raises(CorruptFileError, match="holds a 'env_reward' model, not 'graphirl'"):
        load_model(tmp_path / "m", method="graphirl")
