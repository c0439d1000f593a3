"""Offscreen rendering of named camera views, one cached MuJoCo renderer per image size.

``mujoco.Renderer.render`` already returns rows top-down (it flips OpenGL's bottom-up buffer),
which is what the reference gets by reversing mujoco-py's rows; the tests check it against the
camera projection. Shadows, reflections and the skybox are switched off per scene (and
multisampling in the MJCF) because software GL is ~10x faster without them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import mujoco
import numpy as np

_OFF_FLAGS = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX)


class ViewRenderer:
    """Renders camera views of one model at square sizes, keeping a renderer per size."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self._renderers: dict[int, mujoco.Renderer] = {}
        self._cam_ids: dict[str, int] = {}

    def _renderer(self, size: int) -> mujoco.Renderer:
        r = self._renderers.get(size)
        if r is None:
            try:
                r = mujoco.Renderer(self.model, height=size, width=size)
            except Exception as e:  # no GL context: MuJoCo read MUJOCO_GL when it was first imported
                raise RuntimeError(
                    f"offscreen rendering failed ({type(e).__name__}: {e}); set MUJOCO_GL=egl (or osmesa) in the "
                    f"environment before mujoco is first imported (now MUJOCO_GL={os.environ.get('MUJOCO_GL')!r})"
                ) from e
            for flag in _OFF_FLAGS:
                r.scene.flags[flag] = 0
            self._renderers[size] = r
        return r

    def render(self, data: mujoco.MjData, views: Sequence[str], size: int,
               out: np.ndarray | None = None) -> np.ndarray:
        """(V, size, size, 3) uint8 frames of ``views``, rows top-down."""
        if out is None:
            out = np.empty((len(views), size, size, 3), dtype=np.uint8)
        if not views:
            return out
        r = self._renderer(size)
        for i, view in enumerate(views):
            cam = self._cam_ids.get(view)
            if cam is None:
                cam = self._cam_ids[view] = self.model.camera(view).id
            r.update_scene(data, camera=cam)
            r.render(out=out[i])
        return out

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __del__(self) -> None:  # renderers hold GL contexts; free them with the owner
        try:
            self.close()
        except Exception:
            pass
