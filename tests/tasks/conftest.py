"""Shared setup for the task tests."""

import os

# MuJoCo reads MUJOCO_GL once, at its first import: set the offscreen backend before any test imports it.
os.environ.setdefault("MUJOCO_GL", "egl")
