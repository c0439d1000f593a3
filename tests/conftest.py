"""Shared fixtures: one-thread torch, offscreen MuJoCo, and the toy task registered for pipeline tests."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from tests.toy_task import register  # noqa: E402

torch.set_num_threads(1)
register()

collect_ignore = ["fixtures"]
"""Test data, not tests: the example plugin's own tests/ need the plugin installed, and are run from a copy
outside this repository by tests/methods/test_plugin.py."""


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
