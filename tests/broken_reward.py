"""A deliberately broken GraphIRL reward, for showing that the regression gate fails on it.

``install`` is given to Ray as a ``worker_process_setup_hook``, so every worker scores all
observations with the same constant.
"""

from __future__ import annotations

import numpy as np


def install() -> None:
    from irlbench.methods.graphirl import GraphIRLModel

    GraphIRLModel.rewards = lambda self, batch: np.full(len(batch), -1.0, dtype=np.float32)
